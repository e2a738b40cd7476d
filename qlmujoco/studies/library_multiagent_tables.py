"""The fleet study's printed tables: Table 8 per seed, the seeds' spread, the runs every method
finished, Tables 6 and 7, plain Q-learning's curve and the arrival check's counts
(`library_multiagent`)."""

from __future__ import annotations

import math

from .library_multiagent_methods import ESCAPED, METHODS, PLAIN_CURVE, STAGE4_HOURS, TABLE_6, TABLE_8, TABLE_8_QL
from .library_multiagent_records import published_efficiency


def _f(v, digits=2, width=8) -> str:
    return f"{'-':>{width}}" if v is None or not math.isfinite(v) else f"{v:{width}.{digits}f}"


def _pct(v, width=7) -> str:
    return f"{'-':>{width}}" if v is None or not math.isfinite(v) else f"{100 * v:{width - 1}.0f}%"


def _order(method: str) -> tuple:
    """Table rows: `METHODS` in their order, the others (``cbs_<budget>``, ...) after them."""
    return (METHODS.index(method) if method in METHODS else len(METHODS), method)


def _ci(r: dict, low: str = "success_ci_low", high: str = "success_ci_high") -> str:
    """A rate's 95 % interval in points, ``lo-hi``."""
    a, b = r.get(low), r.get(high)
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
        return "-"
    return f"{100 * a:.0f}-{100 * b:.0f}"


def table_8(records: list[dict], seed: int) -> str:
    """Table 8 of one seed: every method by its label (what ran), success with its 95 % Wilson
    interval, published values beside ours."""
    pub_e = published_efficiency()
    rows = sorted((r for r in records if r.get("seed") == seed and r["method"] not in _CURVE_ONLY),
                  key=lambda r: (r["robots"], _order(r["method"])))
    width = max([16] + [len(r.get("label", r["method"])) for r in rows])
    lines = [f"{'robots':>6} {'method':{width}s} {'success':>7} {'95 % CI':>7} {'steps/robot':>11} {'all runs':>8}"
             f" {'total':>8} {'E norm':>6}   {'published: success':>18} {'steps':>7} {'total':>7} {'E norm':>6}"]
    for r in rows:
        pub = TABLE_8.get(r["robots"]) if r["method"] == "ql_cl_tl" else (
            TABLE_8_QL.get(r["method"]) if r["robots"] == 1 else None)
        right = f"   {pub[2]:17.0f}% {pub[0]:7.2f} {pub[1]:7.2f}" if pub else ""
        if pub and r["method"] == "ql_cl_tl":
            right += f" {pub_e[r['robots']]:6.2f}"
        lines.append(f"{r['robots']:6d} {r.get('label', r['method']):{width}s} {_pct(r['success_rate'])} {_ci(r):>7}"
                     f" {_f(r['steps_per_robot'], 2, 11)}"
                     f" {_f(r['steps_per_robot_all_runs'], 2, 8)} {_f(r['total_steps'], 2, 8)}"
                     f" {_f(r['efficiency_normalized'], 2, 6)}{right}")
    return "\n".join(lines)


_CURVE_ONLY = tuple(f"ql_plain_{b}" for b in PLAIN_CURVE if f"ql_plain_{b}" not in METHODS)
"""Plain Q-learning budgets shown in its curve only (`table_plain_curve`)."""


def table_livelocks(records: list[dict]) -> str:
    """Per seed and fleet size: runs of ours that livelocked, and success without and with the
    escape rule (when it ran) on the same streams."""
    by = {(r["method"], r["robots"], r.get("seed")): r for r in records if "seed" in r}
    keys = sorted({(n, s) for m, n, s in by if m == "ql_cl_tl"}, key=lambda k: (k[1], k[0]))
    lines = [f"{'seed':>4} {'robots':>6} {'runs':>5} {'livelocked':>10} {'success':>8} {'95 % CI':>8}"
             f" | {'escape rule: success':>20} {'95 % CI':>8} {'livelocked':>10} {'escape steps':>12}"]
    for n, s in keys:
        r, e = by[("ql_cl_tl", n, s)], by.get((ESCAPED, n, s))
        right = (f" | {_pct(e['success_rate'], 20)} {_ci(e):>8} {e['livelocks']:10d} {e.get('escapes', 0):12d}"
                 if e else " | (not run: --livelock-rule escape)")
        lines.append(f"{s:4d} {n:6d} {r['runs']:5d} {r['livelocks'] if r['livelocks'] is not None else '-':>10}"
                     f" {_pct(r['success_rate'], 8)} {_ci(r):>8}{right}")
    return "\n".join(lines)


def table_cbs_budgets(records: list[dict]) -> str:
    """Per seed and fleet size, each CBS budget: success, total steps over the successful runs and
    over every run, the share of assignment events that fell back to prioritized planning."""
    rows = sorted((r for r in records if "seed" in r and r.get("cbs_budget") is not None),
                  key=lambda r: (r["seed"], r["robots"], r["cbs_budget"]))
    lines = [f"{'seed':>4} {'robots':>6} {'budget':>7} {'success':>8} {'total':>8} {'all runs':>8} {'fallbacks':>9}"]
    for r in rows:
        fb = r.get("cbs_fallback_share")
        lines.append(f"{r['seed']:4d} {r['robots']:6d} {r['cbs_budget']:7,d} {_pct(r['success_rate'], 8)}"
                     f" {_f(r['total_steps'], 1, 8)} {_f(r['total_steps_all_runs'], 1, 8)}"
                     f" {_pct(fb, 9) if fb is not None else '-':>9}")
    return "\n".join(lines)


def table_seeds(records: list[dict], method: str = "ql_cl_tl") -> str:
    """Mean, min and max over the seeds of success and steps per robot (``method``)."""
    rows = [r for r in records if "seeds" in r and r["method"] == method]
    lines = [f"{'robots':>6} {'success mean':>12} {'min':>5} {'max':>5} {'published':>9} | {'steps/robot mean':>16}"
             f" {'min':>7} {'max':>7} | {'all runs mean':>13} {'min':>7} {'max':>7}"]
    for r in rows:
        pub = TABLE_8.get(r["robots"])
        lines.append(f"{r['robots']:6d} {_pct(r['success_rate_mean'], 12)} {_pct(r['success_rate_min'], 5)}"
                     f" {_pct(r['success_rate_max'], 5)} {(f'{pub[2]:8.0f}%' if pub else '        -')} |"
                     f" {_f(r['steps_per_robot_mean'], 2, 16)} {_f(r['steps_per_robot_min'], 2, 7)}"
                     f" {_f(r['steps_per_robot_max'], 2, 7)} | {_f(r['steps_per_robot_all_runs_mean'], 2, 13)}"
                     f" {_f(r['steps_per_robot_all_runs_min'], 2, 7)} {_f(r['steps_per_robot_all_runs_max'], 2, 7)}")
    return "\n".join(lines)


def table_pooled(records: list[dict]) -> str:
    """Every method over the seeds, by fleet size: success over every run of every seed with its
    Wilson 95 % interval (the runs pooled), steps per robot over the successful runs and over every
    run (the means of the seeds' means)."""
    rows = sorted((r for r in records if "seeds" in r and r["method"] not in _CURVE_ONLY),
                  key=lambda r: (r["robots"], _order(r["method"])))
    width = max([16] + [len(r.get("label", r["method"])) for r in rows])
    lines = [f"{'robots':>6} {'method':{width}s} {'runs':>5} {'success':>7} {'95 % CI':>7} {'steps/robot':>11}"
             f" {'all runs':>8}"]
    for r in rows:
        lines.append(f"{r['robots']:6d} {r.get('label', r['method']):{width}s} {r['runs']:5d}"
                     f" {_pct(r['success_rate_mean'])} {_ci(r, 'success_pooled_ci_low', 'success_pooled_ci_high'):>7}"
                     f" {_f(r['steps_per_robot_mean'], 2, 11)} {_f(r['steps_per_robot_all_runs_mean'], 2, 8)}")
    return "\n".join(lines)


def table_common(records: list[dict], seed: int) -> str:
    """Total steps on the runs that ours and both planners all finished: the fair comparison of
    motion (averages over each method's own successes favour the method that fails the hard runs)."""
    by = {(r["method"], r["robots"]): r for r in records if r.get("seed") == seed}
    sizes = sorted({n for _, n in by})
    cols = [m for m in ("ql_cl_tl", "prioritized", "cbs", "lower_bound") if (m, sizes[0]) in by]
    if "ql_cl_tl" not in cols or not all("common_runs" in by[(m, sizes[0])] for m in cols):
        return "(needs ours and the centralized planners)"
    lines = [f"{'robots':>6} {'runs':>5} " + " ".join(f"{m:>12}" for m in cols) + f" {'ours / cbs':>10}"]
    for n in sizes:
        vals = [by[(m, n)]["total_steps_common"] for m in cols]
        ratio = (by[("ql_cl_tl", n)]["total_steps_common"] / by[("cbs", n)]["total_steps_common"]
                 if ("cbs", n) in by else float("nan"))
        lines.append(f"{n:6d} {by[(cols[0], n)]['common_runs']:5d} " + " ".join(_f(v, 2, 12) for v in vals)
                     + f" {_f(ratio, 3, 10)}")
    return "\n".join(lines)


def table_6(training: dict, records: list[dict], seed: int) -> str:
    tr = training[seed]
    one = {r["method"]: r["success_rate"] for r in records if r["robots"] == 1 and r.get("seed") == seed}
    lines = [f"{'method':16s} {'episodes':>9} {'ours (s)':>9} {'published (h)':>13} {'speed-up':>9}"
             f" {'success 1 robot':>15} {'published':>9}"]
    ours = tr["ql_cl_tl"]
    times = {"ql_cl_tl": ours["stages_1_3_seconds"], **{m: v["total_seconds"] for m, v in tr.items() if m != "ql_cl_tl"}}
    episodes_of = {"ql_cl_tl": sum(lv["episodes"] for lv in ours["levels"] if lv["stage"] in (1, 2, 3)),
                   **{m: v["episodes"] for m, v in tr.items() if m != "ql_cl_tl"}}
    for m, (_, hours, success) in TABLE_6.items():
        if m not in times:
            continue
        lines.append(f"{m:16s} {episodes_of[m]:9,d} {times[m]:9.2f} {hours:13.2f}"
                     f" {hours * 3600 / max(times[m], 1e-9):9.0f}x {_pct(one.get(m, float('nan')), 15)} {success:8.1f}%")
    s4_eps = sum(lv["episodes"] for lv in ours["levels"] if lv["stage"] == 4)
    lines.append(f"{'ours stage 4':16s} {s4_eps:9,d} {ours['stage_4_seconds']:9.2f} {STAGE4_HOURS:13.2f}"
                 f" {STAGE4_HOURS * 3600 / max(ours['stage_4_seconds'], 1e-9):9.0f}x   (Table 5: 10,000 episodes)")
    if ours.get("not_arriving"):
        eps = sum(r["episodes"] for r in ours["repairs"])
        lines.append(f"{'arrival check':16s} {eps:9,d} {ours['certificate_seconds']:9.2f} {'-':>13}"
                     f" {'':9s}   (checks {ours['check_seconds']:.1f} s; beyond Tables 4 and 5)")
    return "\n".join(lines)


def table_plain_curve(training: dict, records: list[dict]) -> str:
    """Plain Q-learning: one-robot success against the episode budget, per seed."""
    lines = [f"{'episodes':>9} " + " ".join(f"{'seed ' + str(s):>14}" for s in sorted(training)) + "   published"]
    first = min(training)
    for b in PLAIN_CURVE:
        m = f"ql_plain_{b}"
        b = training[first].get(m, {}).get("episodes", b)  # the budget as run (--episode-scale)
        cells = []
        for s in sorted(training):
            rec = next((r for r in records if r.get("seed") == s and r["method"] == m and r["robots"] == 1), None)
            secs = training[s].get(m, {}).get("total_seconds", float("nan"))
            cells.append(f"{_pct(rec['success_rate'] if rec else float('nan'), 5)} ({secs:5.1f} s)")
        pub = {13_950: "85 % (12.38 h)", 27_900: "93 % (23.98 h)"}.get(b, "")
        lines.append(f"{b:9,d} " + " ".join(f"{c:>14}" for c in cells) + f"   {pub}")
    return "\n".join(lines)


def table_7(training: dict, seed: int, n_states_: int) -> str:
    v = training[seed]["ql_cl_tl"]["phase_states_visited"]
    rows = [("Delivery (stage 1)", "stage 1 recognition", "stage 1 augmentation"),
            ("Pick-up (stage 2)", "stage 2 recognition", "stage 2 augmentation"),
            ("Return (stage 3)", None, "stage 3 augmentation"),
            ("Multi-agent (stage 4)", None, "stage 4 fleet")]
    out = [f"{'':24s} {'Recognition':>11} {'Augmentation':>12}"]
    for name, rec, aug in rows:
        out.append(f"{name:24s} {v.get(rec, '-') if rec else '-':>11} {v.get(aug, '-'):>12}")
    out.append(f"state space: {n_states_:,} (published: Delivery 530 / Pick-up 1,590 in the text's"
               " reading, Table 7 swaps the rows; 212 / 106 / 106 Recognition; 7,950 and 381,600 in all)")
    return "\n".join(out)


def table_certificate(training: dict) -> str:
    """The arrival check's counts per seed: single-robot states and two-robot encounters that never
    arrive, after each stage's training (before its repair) and at the end."""
    lines = [f"{'seed':>4} {'after stage':>11}  {'single robot: to bay / carry / return (before repair -> after)':62s}"
             f" {'encounters (before -> after)':>28}"]
    for s in sorted(training):
        tr = training[s]["ql_cl_tl"]
        for stage, v in (tr.get("not_arriving") or {}).items():
            b, a = v["before_repair"], v["after_repair"]
            single = (f"{b['to_bay']:5d} / {b['carry']:5d} / {b['return']:5d} -> "
                      f"{a['to_bay']:3d} / {a['carry']:3d} / {a['return']:3d}")
            pairs = f"{b['encounters']:>9} -> {a['encounters']:<9}" if b["encounters"] is not None else "-"
            lines.append(f"{s:4d} {stage:>11}  {single:62s} {pairs:>28}   ({v['repair_episodes']:,} episodes,"
                         f" {v['seconds']:.1f} s)")
        if tr.get("not_arriving"):
            f = tr["not_arriving_final"]
            lines.append(f"{s:4d} {'final':>11}  {f['total']} of {tr['single_robot_states']:,} single-robot states and"
                         f" {f['encounters']} of {tr['encounters']:,} encounters never arrive")
    return "\n".join(lines) if len(lines) > 1 else "(no arrival check: --no-certify)"
