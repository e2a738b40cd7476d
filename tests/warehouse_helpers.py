"""Helpers of the warehouse tests: a planner for one robot alone (a shortest step by the distance
tables), and the check that the warehouse study refuses an input in one line."""

import pytest

from qlmujoco.mapf.graph import distances_to, rotation_distances_to
from qlmujoco.studies import commands


def study_refused(capsys, argv, says):
    """``warehouse_study argv`` exits 2 with one stderr line, an argparse error containing ``says``."""
    with pytest.raises(SystemExit) as exit_:
        commands.run("warehouse_study", argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error:" in err[0] and says in err[0], err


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
