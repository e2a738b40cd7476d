"""A planner for one robot alone, for the simulator's tests: a shortest step by the distance tables."""


from qlmujoco.mapf.graph import distances_to, rotation_distances_to


class AlonePlanner:
    """Each robot takes a shortest step to its goal, ignoring the others (valid only alone)."""

    name = "alone"

    def reset(self, graph, action_model, n_robots, seed):
        self.graph, self.model = graph, action_model

    def step(self, positions, headings, goals, time_limit_s):
        nxt = positions.copy()
        nh = None if headings is None else headings.copy()
        for i, (p, g) in enumerate(zip(positions, goals)):
            if p == g:
                continue
            if self.model == "grid4":
                d = distances_to(self.graph, int(g))
                options = [int(u) for u in self.graph.neighbors[p] if u >= 0]
                nxt[i] = min(options, key=lambda u: d[u])
            else:
                d = rotation_distances_to(self.graph, int(g))
                h = int(headings[i])
                fwd = int(self.graph.neighbors[p, h])
                moves = [(d[p, (h + 1) % 4], p, (h + 1) % 4), (d[p, (h + 3) % 4], p, (h + 3) % 4)]
                if fwd >= 0:
                    moves.insert(0, (d[fwd, h], fwd, h))
                _, nxt[i], nh[i] = min(moves)
        return nxt, nh
