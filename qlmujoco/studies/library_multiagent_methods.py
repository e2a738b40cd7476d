"""The fleet study's methods, fleet sizes and the published values it is compared with
(dissertation chapter 3, Tables 6 and 8), shared by its jobs, records, tables and figures
(`library_multiagent`)."""

from __future__ import annotations

FLEET_SIZES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 16)
PUBLISHED_SIZES = tuple(range(1, 10))
"""Table 8's fleet sizes; eq. 3.7 is normalised over them (Figure 19)."""
PLAIN_CURVE = (13_950, 27_900, 55_800, 83_700, 111_600, 139_500)
"""Plain Q-learning budgets: Table 6's two, then multiples of the first up to one that reaches 100 %."""
EXTRA_PLAIN = 139_500
LEARNED = ("ql_cl_tl", "ql_plain_13950", "ql_plain_27900", f"ql_plain_{EXTRA_PLAIN}")
"""The learned methods of Table 8 (the other budgets of `PLAIN_CURVE` appear in the curve only)."""
ESCAPED = "ql_cl_tl_escape"
"""Ours with the livelock escape rule (``--livelock-rule escape``): the same table on the same streams."""
PLANNED = ("prioritized", "cbs")
METHODS = LEARNED + (ESCAPED,) + PLANNED + ("lower_bound",)
COMMON = ("ql_cl_tl",) + PLANNED
"""The methods whose jointly finished runs `table_common` compares on."""
DISPLAY = {
    "ql_cl_tl": "ours: Q-learning, curriculum + transfer",
    "ql_plain_13950": "plain Q-learning, 13,950 episodes",
    "ql_plain_27900": "plain Q-learning, 27,900 episodes",
    f"ql_plain_{EXTRA_PLAIN}": "plain Q-learning, 139,500 episodes",
    ESCAPED: "ours + livelock escape rule",
    "prioritized": "prioritized planning (centralized)",
    "cbs": "CBS (centralized)",
    "lower_bound": "lower bound (one robot, shortest legs)",
}
MIN_SUCCESSFUL_RUNS = 10
"""A mean over the successful runs is shown (table, figure) only when at least this many runs succeeded."""
STORE = "runs.jsonl"
CHUNK_RUNS = 10
"""Runs per centralized job (CBS dominates the run time; small jobs spread over the workers and resume finely)."""

TABLE_8 = {  # robots: (steps per robot, total steps, success %), "Ours"
    1: (236.08, 236.08, 100.0), 2: (129.15, 258.30, 100.0), 3: (92.73, 278.19, 99.0),
    4: (74.74, 298.96, 99.0), 5: (63.34, 316.70, 99.0), 6: (58.33, 349.98, 96.0),
    7: (58.22, 407.54, 95.0), 8: (49.26, 394.08, 97.0), 9: (48.72, 438.48, 94.0),
}
TABLE_8_QL = {"ql_plain_13950": (246.0, 246.0, 85.0), "ql_plain_27900": (238.0, 238.0, 85.0)}
TABLE_6 = {  # method: (episodes, hours, success %)
    "ql_plain_13950": (13_950, 12.38, 85.0), "ql_plain_27900": (27_900, 23.98, 93.0), "ql_cl_tl": (13_950, 1.16, 100.0),
}
STAGE4_HOURS = 11.67

DEFAULT_CBS_BUDGET = 50
"""CBS's budget per assignment event (high-level expansions) whose records are named ``cbs``."""


def cbs_name(budget: int | None) -> str:
    """The method name of CBS with ``budget`` expansions per event: ``cbs`` at the default
    budget, ``cbs_<budget>`` at the others (``--cbs-budgets``)."""
    return "cbs" if budget in (None, DEFAULT_CBS_BUDGET) else f"cbs_{budget}"


def curriculum_label(config: dict) -> str:
    """What ran, for ours: ``ql_cl_tl (Tables 4-5)`` with the dissertation's budgets alone, else
    ``ql_cl_tl`` plus every departure of ``config`` (`train.TrainConfig.to_dict`): the arrival
    check, stage 4's multiple, the episode scale and the authors' options."""
    parts = []
    if config.get("certify"):
        parts.append("arrival check")
    if config.get("fleet_scale", 1.0) != 1.0:
        parts.append(f"stage 4 x{config['fleet_scale']:g}")
    if config.get("episode_scale", 1.0) != 1.0:
        parts.append(f"episodes x{config['episode_scale']:g}")
    if [list(v) for v in config.get("fleet_levels", [])] == [[2, 4, 5000], [3, 6, 3000], [4, 8, 2000]]:
        parts.append("authors' stage-4 books")
    if config.get("delivery_bootstrap", "next_book") != "next_book":
        parts.append("authors' delivery bootstrap")
    if config.get("distance", "channel") != "channel":
        parts.append("stacked D_M")
    if config.get("gamma", 0.9) != 0.9:
        parts.append(f"gamma {config['gamma']:g}")
    if config.get("rewards", {}).get("n_cells", 27.0) != 27.0:
        parts.append(f"N_cells {config['rewards']['n_cells']:g}")
    return "ql_cl_tl + " + " + ".join(parts) if parts else "ql_cl_tl (Tables 4-5)"


def method_label(method: str, config: dict | None = None, episodes: int | None = None,
                 cbs_budget: int | None = None) -> str:
    """The label a record, table and figure show for ``method``: its configuration spelled out
    (`curriculum_label` for ours; the episodes trained for plain Q-learning; CBS's budget)."""
    if method in ("ql_cl_tl", ESCAPED):
        label = curriculum_label(config or {})
        return label + " + livelock escape" if method == ESCAPED else label
    if method.startswith("ql_plain_fleet_"):
        return f"plain QL with fleet episodes, {episodes or int(method.rsplit('_', 1)[1]):,} episodes"
    if method.startswith("ql_plain_"):
        return f"plain QL, {episodes or int(method.rsplit('_', 1)[1]):,} episodes"
    if method == "cbs" or method.startswith("cbs_"):
        return f"CBS, {cbs_budget or DEFAULT_CBS_BUDGET:,} expansions per event"
    return {"prioritized": "prioritized planning", "lower_bound": "lower bound", "pibt": "PIBT (lifelong)",
            "lacam": "LaCAM (lifelong, PIBT fallback)", "ql_shared": "ql_shared (floor state, no stage 4)",
            "ql_shared_escape": "ql_shared + back-off", "ql_fleet": "ql_fleet (floor state + stage 4)",
            "ql_fleet_escape": "ql_fleet + back-off"}.get(method, method)
