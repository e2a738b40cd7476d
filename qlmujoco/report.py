"""Reports: result tables as text, CSV and JSON, and the figures (training curve, paths on the map).

Every file is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from typing import Sequence

import numpy as np

from .files import atomic_output, write_text
from .grid import GridMap
from .path import Path

# Published values (mean, sd) of dissertation Tables 1 to 3, as printed.
PUBLISHED = {
    "lars_map1": {
        "ql": {"path_length_m": (13.65, 1.32), "turns": (5.65, 0.99), "planning_time_ms": (0.15, 0.02), "success_rate": 1.0},
        "dijkstra": {"path_length_m": (14.19, 1.15), "turns": (9.65, 1.89), "planning_time_ms": (0.41, 0.07), "success_rate": 1.0},
        "astar": {"path_length_m": (14.90, 1.15), "turns": (9.63, 2.46), "planning_time_ms": (1.16, 0.59), "success_rate": 1.0},
        "bfs": {"path_length_m": (14.90, 1.15), "turns": (9.28, 1.58), "planning_time_ms": (0.17, 0.02), "success_rate": 1.0},
    },
    "lars_map2": {
        "ql": {"path_length_m": (15.04, 1.36), "turns": (6.09, 1.28), "planning_time_ms": (0.17, 0.02), "success_rate": 1.0},
        "dijkstra": {"path_length_m": (15.44, 1.35), "turns": (9.19, 1.58), "planning_time_ms": (0.43, 0.04), "success_rate": 1.0},
        "astar": {"path_length_m": (15.44, 1.35), "turns": (8.65, 1.75), "planning_time_ms": (1.16, 0.21), "success_rate": 1.0},
        "bfs": {"path_length_m": (15.44, 1.35), "turns": (8.80, 1.85), "planning_time_ms": (0.19, 0.03), "success_rate": 1.0},
    },
    "cba_library": {
        "ql": {"path_length_m": (15.18, 1.54), "turns": (7.67, 1.00), "planning_time_ms": (0.86, 0.07), "success_rate": 1.0},
        "dijkstra": {"path_length_m": (13.63, 1.08), "turns": (9.25, 1.47), "planning_time_ms": (2.08, 0.04), "success_rate": 1.0},
    },
}


def write_csv(path: str | os.PathLike, rows: Sequence[dict], fields: Sequence[str] | None = None,
              significant: int | None = 6) -> os.PathLike:
    """Write ``rows`` (dicts) as CSV with a header; columns ``fields`` (default: the first row's keys).

    Floats are written with ``significant`` significant digits (6: ``121.79999999996171`` is
    written ``121.8``), enough for every figure the package measures; None writes full precision.
    """
    fields = list(fields or (rows[0].keys() if rows else []))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row if significant is None else {k: _round(v, significant) for k, v in row.items()})
    return write_text(path, buf.getvalue())


def _round(value, significant: int):
    if isinstance(value, (float, np.floating)) and math.isfinite(value):
        return float(f"{float(value):.{significant}g}")
    return value


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def write_json(path: str | os.PathLike, data) -> os.PathLike:
    """Write ``data`` as indented JSON (NaN and inf become null), at full precision."""
    return write_text(path, json.dumps(_json_safe(data), indent=2) + "\n")


def _pm(mean, sd, digits=2) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}"


LENGTH_AS_PUBLISHED = {"ql": "moves"}
"""How the published rows count length: forward moves for QL, the cells of the path including
the start (one more) for the greedy baselines (their default)."""


def length_as_published(record: dict) -> float:
    """Our mean length of ``record`` counted the way its published row counts it (m)."""
    if LENGTH_AS_PUBLISHED.get(record["planner"], "cells") == "moves":
        return record["path_length_m"]
    return record["path_length_cells_m"]


def format_table(records: Sequence[dict], map_name: str, display: dict[str, str], note: str = "") -> str:
    """A text table laid out like the dissertation's Tables 1 to 3, each published column right
    after the column of ours it compares with.

    Length (m) counts forward moves for every planner; "as pub." counts each row the way its
    published row does (QL: moves; baselines: cells incl. the start, ``path_length_cells_m``).
    "Turns>1st" (turns after the first move) is what the published "# of Turns" counts; "Turns"
    counts from the start heading as well. ``records`` are summary records of ``summary.json``.
    """
    published = PUBLISHED.get(map_name, {})
    head = (
        f"{'Path':<9} {'Length (m)':>13} {'as pub.':>13} {'pub. Length':>13} | {'Turns>1st':>13} {'pub. Turns':>13}"
        f" | {'Turns':>13} | {'Time (ms)':>15} {'pub. Time':>13} | {'Success %':>9} {'pub. %':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        p = published.get(r["planner"], {})
        sd = r["path_length_m_sd"]
        pub = lambda key: _pm(*p[key]) if p else "-"  # noqa: E731
        pub_rate = f"{100 * p['success_rate']:.2f}" if p else "-"
        lines.append(
            f"{display.get(r['planner'], r['planner']):<9} {_pm(r['path_length_m'], sd):>13} "
            f"{(_pm(length_as_published(r), sd) if p else '-'):>13} {pub('path_length_m'):>13} | "
            f"{_pm(r['turns_after_first_move'], r['turns_after_first_move_sd']):>13} {pub('turns'):>13} | "
            f"{_pm(r['turns'], r['turns_sd']):>13} | "
            f"{_pm(r['planning_time_ms'], r['planning_time_ms_sd'], 4):>15} {pub('planning_time_ms'):>13} | "
            f"{100 * r['success_rate']:>9.2f} {pub_rate:>7}"
        )
    if note:
        lines.append(note)
    return "\n".join(lines)


def study_note(summary: dict) -> str:
    """The lines printed under the table of a grid study, from its ``summary.json`` content:
    what is averaged, the counting conventions, the gap to the optimum, the training time."""
    meta = summary["meta"]
    ql = next(r for r in summary["planners"] if r["planner"] == "ql")
    vi = meta["discounted_optimum_gap"]
    cell = meta["cell_size"]
    train = meta["training_time_s"]
    return (
        f"Ours: mean ± sd over {meta['start_poses']} start poses (every free cell x 4 headings); QL also over "
        f"{len(meta['seeds'])} seeds.\n"
        f"Length (m) counts forward moves x {cell:g} m for every planner. 'as pub.' counts like the published row: "
        f"forward moves for QL, the cells of the path incl. the start (+{cell:g} m) for the baselines.\n"
        "Turns>1st leaves out the rotation before the first move, as the published '# of Turns' does (QL rows: "
        "turns after the first move; baseline rows: start heading ignored); Turns counts it too.\n"
        f"QL gap to the optimum of the same cost (moves x {meta['forward_cost']:g} + turns x {meta['turn_cost']:g}): "
        f"{ql['cost_gap']:.2f} ({ql['cost_gap_pct']:.2f} %), optimal on {100 * ql['share_optimal']:.1f} % of paths; "
        f"the greedy policy of the exact gamma={meta['config']['gamma']} Q* has gap {vi['cost_gap']:.2f} "
        f"({vi['cost_gap_pct']:.2f} %): that part is the discount, not learning.\n"
        f"Training: {train['mean']:.2f} ± {train['sd']:.2f} s per table ({meta['config']['episodes']} episodes), "
        f"kernel compilation left out (kernels prepared beforehand in {meta['kernel_preparation_s']:.1f} s)."
    )


def plot_training_curve(path: str | os.PathLike, returns: np.ndarray, checks: Sequence[int] = (), window: int = 500, title: str = "") -> None:
    """Mean episode return over seeds (moving average over ``window`` episodes), with two bands:
    mean ± one standard deviation over seeds, and the range from the lowest to the highest seed;
    dashed lines at the convergence checks (like dissertation Figures 4 and 10).

    ``returns`` is float (seeds, episodes).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    returns = np.atleast_2d(returns)
    window = max(1, min(window, returns.shape[1]))
    kernel = np.ones(window) / window
    smooth = np.array([np.convolve(r, kernel, mode="valid") for r in returns])
    x = np.arange(smooth.shape[1]) + window
    mean, sd = smooth.mean(axis=0), smooth.std(axis=0)
    n = len(returns)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    ax.fill_between(x, smooth.min(axis=0), smooth.max(axis=0), color="tab:blue", alpha=0.15, lw=0,
                    label=f"range: lowest to highest of {n} seeds")
    ax.fill_between(x, mean - sd, mean + sd, color="tab:blue", alpha=0.35, lw=0, label="mean ± 1 sd over seeds")
    ax.plot(x, mean, color="tab:blue", lw=1.5, label=f"mean over {n} seeds ({window}-episode moving average)")
    for i, c in enumerate(checks):
        ax.axvline(c, color="grey", ls="--", lw=0.6, label="convergence check" if i == 0 else None)
    ax.set_xlabel("episode")
    ax.set_ylabel("episode return (sum of rewards)")
    ax.set_title(title)
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _legs(path: Path, grid_map: GridMap) -> tuple[list[np.ndarray], list[int]]:
    """The path's cells split into legs, each ending where a new target is first reached
    (the last leg may end elsewhere if the path does); and the targets (1-based) in visiting order."""
    cells = path.cells()
    target_of = {tuple(t): k + 1 for k, t in enumerate(grid_map.targets)}
    legs, order, begin = [], [], 0
    for i, cell in enumerate(cells):
        k = target_of.get(cell)
        if k is not None and k not in order:
            order.append(k)
            if i > begin:
                legs.append(np.array(cells[begin : i + 1], dtype=float))
            begin = i
    if begin < len(cells) - 1 or not legs:
        legs.append(np.array(cells[begin:], dtype=float))
    return legs, order


LEG_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f")
"""Colours of the legs in visiting order (leg 1 ends at the first target reached)."""


def _draw_path(ax, path: Path, grid_map: GridMap) -> list[int]:
    """Draw ``path`` on ``ax``: legs coloured in visiting order and offset from one another so
    that overlapping legs stay apart, arrows along each straight run, the start pose and the end.
    Returns the targets in visiting order."""
    legs, order = _legs(path, grid_map)
    n = len(legs)
    for i, leg in enumerate(legs):
        colour = LEG_COLOURS[i % len(LEG_COLOURS)]
        shift = 0.24 * (i - (n - 1) / 2) / max(1, n - 1)  # cells, the same for x and y: legs stay parallel
        pts = leg + shift
        ax.plot(pts[:, 1], pts[:, 0], "-", color=colour, lw=2.0, solid_capstyle="round", zorder=3)
        # One arrow in the middle of each straight run of the leg: the direction of travel.
        turn = np.flatnonzero(np.any(np.diff(np.sign(np.diff(pts, axis=0)), axis=0) != 0, axis=1)) + 1
        bounds = np.concatenate([[0], turn, [len(pts) - 1]])
        for a, b in zip(bounds[:-1], bounds[1:]):
            if b - a < 1:
                continue
            mid = (pts[a] + pts[b]) / 2
            d = (pts[b] - pts[a]) / np.linalg.norm(pts[b] - pts[a])
            ax.annotate("", xy=(mid[1] + 0.3 * d[1], mid[0] + 0.3 * d[0]), xytext=(mid[1] - 0.3 * d[1], mid[0] - 0.3 * d[0]),
                        arrowprops=dict(arrowstyle="-|>,head_length=0.5,head_width=0.3", color=colour, lw=1.2), zorder=4)
    s = path.start
    dr, dc = [(1, 0), (0, 1), (-1, 0), (0, -1)][s.heading] if s.n_headings == 4 else \
        np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)][s.heading]) / np.hypot(1, s.heading % 2)
    ax.annotate("", xy=(s.col + 0.7 * dc, s.row + 0.7 * dr), xytext=(s.col, s.row),
                arrowprops=dict(arrowstyle="-|>,head_length=0.6,head_width=0.35", color="black", lw=2.0), zorder=6)
    ax.plot([s.col], [s.row], "o", color="black", ms=7, zorder=6)
    end = path.poses[-1]
    ax.plot([end[1]], [end[0]], "s", mfc="white", mec="black", mew=2, ms=8, zorder=6)
    return order


PATHS_EXTRA_H = 1.5
"""Inches of `plot_paths`'s figure above and below its panels (title, legend)."""
SCREEN_ASPECT = 1.6
"""Width over height of the screen a figure is fitted to (16:10)."""


def panel_grid(n: int, panel_w: float, panel_h: float, extra_h: float = 0.0,
               aspect: float = SCREEN_ASPECT) -> tuple[int, int]:
    """(rows, columns) for ``n`` panels of ``panel_w`` x ``panel_h`` inches, filled row by row,
    whose figure (``extra_h`` inches taller for its title and legend) is closest in shape to
    ``aspect`` (width / height; by the ratio's logarithm, so twice too wide weighs as twice too
    tall); of two equally close, the one with fewer empty panels, then the one with fewer columns."""
    def cost(c: int) -> tuple[float, int]:
        r = math.ceil(n / c)
        return abs(math.log(panel_w * c / (panel_h * r + extra_h) / aspect)), r * c - n

    c = min(range(1, max(1, n) + 1), key=cost)
    return math.ceil(max(1, n) / c), c


def plot_paths(path: str | os.PathLike, grid_map: GridMap, paths: dict[str, Path], display: dict[str, str], title: str = "") -> None:
    """Draw each planner's path on the map, one panel per planner (like dissertation Figures 11
    and 12): obstacles dark, targets green with their numbers, the legs between targets in the
    order visited (each its own colour, offset so that overlapping legs can be told apart), an
    arrow along each straight run, the start pose (dot and heading arrow) and the end (square).

    Rows run down the page and columns to the right, as in the map file and in the video's top
    camera; the axes are labelled in cells with their size in metres. The panels fill rows
    (`panel_grid`), so that the figure has about a screen's shape on a tall or a wide map.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from .metrics import count_turns

    n = len(paths)
    rows, cols = grid_map.shape
    panel_h = 4.6
    panel_w = max(2.4, panel_h * (cols + 1) / (rows + 1)) + 0.4
    grid_rows, grid_cols = panel_grid(n, panel_w, panel_h, PATHS_EXTRA_H)
    fig_h = panel_h * grid_rows + PATHS_EXTRA_H
    fig, axes = plt.subplots(grid_rows, grid_cols, figsize=(panel_w * grid_cols, fig_h), dpi=120, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    s = grid_map.cell_size
    n_legs = 0
    for ax, (name, p) in zip(axes.flat, paths.items()):
        ax.imshow(grid_map.obstacles, cmap="Greys", vmin=0, vmax=1.4, origin="upper",
                  extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))
        for i, (r, c) in enumerate(grid_map.targets):
            ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, color="tab:green", alpha=0.55, lw=0, zorder=2))
            ax.text(c - 0.62, r - 0.62, str(i + 1), ha="center", va="center", fontsize=8, color="white",
                    weight="bold", zorder=7, bbox=dict(boxstyle="circle,pad=0.15", fc="darkgreen", ec="none"))
        order = _draw_path(ax, p, grid_map)
        n_legs = max(n_legs, len(order))
        turns, _ = count_turns(p.start.heading, p.move_headings(), p.start.n_headings)
        status = "" if p.success else f"\nfailed: {p.failure}"
        visit = " → ".join(str(k) for k in order) or "none"
        length = float(np.hypot(*np.diff(p.poses[:, :2], axis=0).T).sum())
        ax.set_title(f"{display.get(name, name)}: {length * s:.1f} m, {turns:g} turns\n"
                     f"targets in order {visit}{status}", fontsize=9)
        step = 1 if max(rows, cols) <= 12 else 2
        ax.set_xticks(range(0, cols, step))
        ax.set_yticks(range(0, rows, step))
        ax.tick_params(labelsize=7)
        ax.set_xlabel(f"column ({s:g} m cells, +y)", fontsize=8)
        ax.set_xlim(-0.5, cols - 0.5)
        ax.set_ylim(rows - 0.5, -0.5)
    for row in axes:
        row[0].set_ylabel(f"row ({s:g} m cells, +x)", fontsize=8)
    handles = [
        Line2D([], [], marker="o", color="black", ls="-", lw=2, ms=6, label="start and heading"),
        Line2D([], [], marker="s", mfc="white", mec="black", mew=2, ls="", ms=7, label="end"),
        Patch(color="tab:green", alpha=0.55, label="target (number)"),
        Patch(color="#595959", label="obstacle"),
    ] + [Line2D([], [], color=LEG_COLOURS[i % len(LEG_COLOURS)], lw=2.5, marker=">", ms=5,
                label=f"leg {i + 1}: to the {_ordinal(i + 1)} target") for i in range(max(1, n_legs))]
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.75 / fig_h, 1, 1 - 0.05 if not title else 1 - 0.3 / fig_h))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=8, frameon=False)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _ordinal(k: int) -> str:
    return f"{k}{'th' if 10 <= k % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')}"
