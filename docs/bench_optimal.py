"""Exact optimum from every start: a Dijkstra per start (before) against one backward pass and a walk per start (after)."""
import os, time
import numpy as np
from qlmujoco import build_mdp
from qlmujoco.grid import parse_map
from qlmujoco.exact import optimal_actions, optimal_actions_from_costs, optimal_costs
from qlmujoco.evaluate import all_start_poses

rows = [list("#" * 20)] + [list("#" + "." * 18 + "#") for _ in range(10)] + [list("#" * 20)]
for r in (3, 4, 5, 6):
    rows[r][7] = "#"
targets = [(1, 1), (1, 9), (1, 18), (3, 4), (3, 14), (5, 2), (5, 10), (5, 17), (8, 6), (8, 13), (10, 1), (10, 18)]
text = "name: room12\ntargets: " + " ".join(f"{r},{c}" for r, c in targets) + "\n" + "\n".join("".join(r) for r in rows) + "\n"
m = parse_map(text, name="room12")
mdp = build_mdp(m, "lars2023")
starts = all_start_poses(m)
s0s = [mdp.start_state(p.row, p.col, p.heading) for p in starts]
print(f"{m.rows} x {m.cols}, {m.n_targets} targets, {mdp.n_states:,} states, {len(starts)} start poses; load {os.getloadavg()}")
optimal_actions(mdp, s0s[0]); c = optimal_costs(mdp); optimal_actions_from_costs(mdp, c, s0s[0])  # compile/load
k = int(os.environ.get("SAMPLE", "6"))
sample = s0s[:: max(1, len(s0s) // k)][:k]
t0 = time.perf_counter()
per = [optimal_actions(mdp, s)[1] for s in sample]
dij = (time.perf_counter() - t0) / len(sample)
t0 = time.perf_counter(); c = optimal_costs(mdp); back = time.perf_counter() - t0
t0 = time.perf_counter(); got = [optimal_actions_from_costs(mdp, c, s)[1] for s in s0s]; walk = time.perf_counter() - t0
assert np.allclose([c[s] for s in sample], per)
before, after = dij * len(s0s), back + walk
print(f"before: Dijkstra per start {dij:.2f} s x {len(s0s)} starts = {before:.0f} s (from {len(sample)} sampled starts)")
print(f"after: one backward pass {back:.2f} s + {len(s0s)} walks {walk:.3f} s = {after:.2f} s; ratio {before / after:.0f}x; load {os.getloadavg()}")
