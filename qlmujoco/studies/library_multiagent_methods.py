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
PLANNED = ("prioritized", "cbs")
METHODS = LEARNED + PLANNED + ("lower_bound",)
COMMON = ("ql_cl_tl",) + PLANNED
"""The methods whose jointly finished runs `table_common` compares on."""
DISPLAY = {
    "ql_cl_tl": "ours: Q-learning, curriculum + transfer",
    "ql_plain_13950": "plain Q-learning, 13,950 episodes",
    "ql_plain_27900": "plain Q-learning, 27,900 episodes",
    f"ql_plain_{EXTRA_PLAIN}": "plain Q-learning, 139,500 episodes",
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
