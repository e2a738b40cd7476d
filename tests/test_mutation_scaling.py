"""The scaling study's convergence record (qlmujoco.studies.scaling_study; issue 26, the mutation
run): training goes on for the settling budget after the first check that finds every state
converged, the episodes to converge are those of that first check, and the final gap is measured
on the settled table, the gap at convergence on the table of that check.

The training is watched through `qlmujoco.qlearning.train` (wrapped, not replaced): every check
it makes, a copy of the table at the first converged one, and the table it returns; the gaps are
then recomputed here from those tables."""

from dataclasses import asdict

import numpy as np
import pytest

from qlmujoco import qlearning
from qlmujoco.exact import optimal_costs
from qlmujoco.layouts import WarehouseParams, warehouse_layout
from qlmujoco.mdp import build_mdp
from qlmujoco.studies import scaling_study


def gap_and_success(mdp, q, max_steps):
    """100 (cost - optimum) / optimum over the starts the greedy policy finishes within the cap,
    and the share of starts it finishes."""
    starts = mdp.evaluation_starts()
    optimal = optimal_costs(mdp)[starts]
    steps, cost = qlearning.greedy_outcomes(mdp, q, with_cost=True)
    ok = (steps[starts] >= 0) & (steps[starts] <= max_steps)
    keep = ok & np.isfinite(optimal) & (optimal > 0)
    return float(np.mean(100 * (cost[starts][keep] - optimal[keep]) / optimal[keep])), float(ok.mean())


@pytest.fixture(scope="module")
def watched():
    """An 8 x 8 warehouse with 4 targets, seed 0: first converged check after 2,000 episodes."""
    task = {"sweep": "size", "rows": 8, "cols": 8, "targets": 4, "seed": 0, "max_episodes": 200_000,
            "params": asdict(WarehouseParams())}
    grid_map = warehouse_layout(8, 8, 4, 0, WarehouseParams())
    mdp = build_mdp(grid_map)
    seen = {"checks": []}
    real = qlearning.train

    def spy(mdp_, config, seed=0, on_check=None, **kw):
        def wrapped(episodes, count, q):
            seen["checks"].append((episodes, count))
            if count == 0 and "first_q" not in seen:
                seen["first_q"] = q.copy()
            return on_check(episodes, count, q)

        seen["result"] = real(mdp_, config, seed=seed, on_check=wrapped, **kw)
        seen["config"] = config
        return seen["result"]

    mp = pytest.MonkeyPatch()
    mp.setattr(qlearning, "train", spy)
    try:
        rec = scaling_study._nan_record(task)
        rec["states"] = mdp.n_states
        scaling_study._measure_ql(grid_map, mdp, task, rec)
    finally:
        mp.undo()
    return mdp, rec, seen


def test_training_goes_on_to_the_settling_budget_after_the_first_converged_check(watched):
    _, rec, seen = watched
    checks = seen["checks"]
    first = min(e for e, count in checks if count == 0)
    assert first > checks[0][0]  # this instance is not converged at its first check
    assert rec["converged"] and rec["episodes"] == first
    settle = min(e for e, _ in checks if e >= scaling_study.SETTLE_FACTOR * first)
    assert checks[-1][0] == settle == seen["result"].episodes_run == rec["settled_episodes"]
    assert settle == 2 * first  # checks every 1,000 episodes here: exactly twice the episodes
    assert rec["steps"] == int(seen["result"].lengths[:first].sum())


def test_the_gap_is_measured_on_the_settled_table_and_at_convergence_on_the_first(watched):
    mdp, rec, seen = watched
    max_steps = seen["config"].max_steps
    final_gap, final_success = gap_and_success(mdp, seen["result"].q, max_steps)
    first_gap, first_success = gap_and_success(mdp, seen["first_q"], max_steps)
    assert rec["gap_pct"] == pytest.approx(final_gap, rel=1e-12)
    assert rec["success_rate"] == pytest.approx(final_success)
    assert rec["gap_pct_at_convergence"] == pytest.approx(first_gap, rel=1e-12)
    assert rec["success_rate_at_convergence"] == pytest.approx(first_success)
    assert abs(final_gap - first_gap) > 1.0  # the two tables differ enough to tell them apart


def test_the_step_cap_is_twice_the_largest_optimal_cost_in_moves(watched):
    mdp, rec, seen = watched
    optimal = optimal_costs(mdp)[mdp.evaluation_starts()]
    worst = optimal[np.isfinite(optimal)].max() / mdp.weights.forward_cost
    assert rec["max_steps"] == seen["config"].max_steps == max(200, int(np.ceil(2 * worst)))


def test_a_run_out_of_budget_records_no_convergence_and_a_cap_above_200(monkeypatch):
    """20 x 20, 4 targets, seed 0: the largest optimal tour costs 101.95 forward moves, so the
    step cap is ceil(2 x 101.95) = 204, above the dissertation's floor of 200 (a cap of one
    optimum, or the floor alone, gives 200); 1,000 episodes do not converge it."""
    monkeypatch.setattr(scaling_study, "VI_MAX_STATES", 0)  # value iteration is not what is tested
    task = {"sweep": "size", "rows": 20, "cols": 20, "targets": 4, "seed": 0, "max_episodes": 1000,
            "params": asdict(WarehouseParams())}
    grid_map = warehouse_layout(20, 20, 4, 0, WarehouseParams())
    mdp = build_mdp(grid_map)
    optimal = optimal_costs(mdp)[mdp.evaluation_starts()]
    worst = optimal[np.isfinite(optimal)].max() / mdp.weights.forward_cost
    assert 100 < worst < 101.99
    rec = scaling_study._nan_record(task)
    rec["states"] = mdp.n_states
    scaling_study._measure_ql(grid_map, mdp, task, rec)
    assert rec["max_steps"] == int(np.ceil(2 * worst)) == 204
    assert not rec["converged"] and rec["episodes"] == 1000 and rec["not_converged_at_end"] > 0
    assert rec["settled_episodes"] is None and rec["gap_pct_at_convergence"] is None
