"""What the resumable studies (energy, speed, scaling, the fleet) share: their option checks,
the opening of a run (backend joined, output folder claimed, Ctrl-C caught, in that order), the
record of the machine, and their figures' and tables' plumbing.

The order in `study_run` is the point: a Ray cluster that does not answer, or an output folder
that cannot be written, is refused in one line before anything on disk is touched; once the run
has begun, Ctrl-C ends it with one line, exit 130, and the run store kept for ``--resume``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
from pathlib import Path as FilePath
from typing import Iterator, Sequence

from qlmujoco.cli import OneLineParser, OutputError, RunFiles, interruptible, refuse  # noqa: F401 (OneLineParser: here before)
from qlmujoco.store import BACKENDS, BackendError, StoreError, backend_session


def count(option: str, low: int = 1, allow_all: bool = False):
    """An argparse ``type``: an integer >= ``low`` (or the word ``all`` where ``allow_all``)."""
    kind = "an integer" + (" or 'all'" if allow_all else "")

    def parse(text: str):
        if allow_all and text == "all":
            return "all"
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be {kind}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{option} must be at least {low}, got {value}")
        return value

    return parse


def finite(option: str, low: float, high: float = math.inf, low_open: bool = True):
    """An argparse ``type``: a finite float above ``low`` (or at it, unless ``low_open``), at most ``high``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be a number, got {text!r}") from None
        if not math.isfinite(value) or not (value > low if low_open else value >= low) or value > high:
            bound = f"{'>' if low_open else '>='} {low:g}" + (f" and <= {high:g}" if math.isfinite(high) else "")
            raise argparse.ArgumentTypeError(f"{option} must be a finite number {bound}, got {text!r}")
        return value

    return parse


def add_run_options(ap: argparse.ArgumentParser, resume_help: str) -> None:
    """``--jobs``, ``--resume``, ``--backend`` and ``--address``: how a study's jobs are run and resumed."""
    ap.add_argument("--jobs", type=count("--jobs"), default=None, help="worker processes (default: every core)")
    ap.add_argument("--resume", action="store_true", help=resume_help)
    ap.add_argument("--backend", choices=BACKENDS, default="process", help="process pool (default) or Ray")
    ap.add_argument("--address", default=None, help="Ray cluster to join (ray start --head); default: a local one")


def check_run_options(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """What `add_run_options` cannot check alone: ``--address`` only with Ray."""
    if args.address and args.backend != "ray":
        ap.error("--address needs --backend ray")


def check_maps(ap: argparse.ArgumentParser, names: Sequence[str], option: str = "--maps") -> None:
    """Refuse an unknown, unreadable or over-budget map in one line, before any work."""
    from qlmujoco import load_map
    from qlmujoco.mdp import check_mdp_size

    for name in names:
        try:
            check_mdp_size(load_map(name))
        except ValueError as exc:  # MapError included
            ap.error(f"{option}: {exc}")


@contextlib.contextmanager
def study_run(args: argparse.Namespace, stores: Sequence[str]) -> Iterator[RunFiles]:
    """Join the backend, then claim ``args.out`` (keeping ``stores`` when ``args.resume``), then
    run the body with Ctrl-C turned into one line and exit 130.

    Args:
        args: the study's options; ``out``, ``resume``, ``backend``, ``jobs`` and ``address`` are read.
        stores: paths under ``args.out`` that a resumed run builds on (run stores, saved tables).

    Yields:
        The run's `RunFiles`: what the body writes is added to it, and ``finish`` lists it.
    """
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(backend_session(args.backend, args.jobs, args.address))
            files = RunFiles.start(args.out, keep=list(stores) if args.resume else [])
        except (BackendError, OutputError) as exc:
            refuse(str(exc))
        resume_from = args.out / stores[0] if len(stores) == 1 else f"{args.out}/"

        def kept() -> str:
            return f"{files.describe()}; the same command with --resume goes on from {resume_from}"

        with interruptible(kept):
            try:
                yield files
            except StoreError as exc:  # the check at completion (`store.keep_only`)
                raise SystemExit(f"error: {exc}") from None


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages, rounded ([] where the system has none)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def describe_load() -> str:
    """``load average 1.2 0.9 0.8``, for the lines that print a time."""
    load = load_average()
    return "load average " + (" ".join(f"{v:.1f}" for v in load) if load else "unknown")


def machine() -> dict:
    """The machine and the versions a study's numbers were measured with."""
    import mujoco
    import numba
    import numpy as np

    from qlmujoco import __version__

    return {"platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "qlmujoco": __version__,
            "numpy": np.__version__, "mujoco": mujoco.__version__, "numba": numba.__version__}


def pyplot():
    """matplotlib's pyplot on the off-screen Agg backend (imported only when a figure is drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: FilePath, files: RunFiles | None = None, dpi: float | None = None) -> None:
    """Write ``fig`` to ``path`` as PNG, whole or not at all, close it, and add it to ``files``."""
    from qlmujoco.files import atomic_output

    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", **({} if dpi is None else {"dpi": dpi}))
    pyplot().close(fig)
    if files is not None:
        files.add(path)


def draw_figures(out: FilePath, files: RunFiles, figures, say) -> list[str]:
    """Draw each ``(file name, draw)`` of ``figures`` (``draw(path)`` writes the figure) into
    ``out`` and add it to ``files``. A figure that fails is said in one line (``say``) and left out,
    never fatal: a figure must not cost the results written before it. Returns the names that failed."""
    failed = []
    for name, draw in figures:
        try:
            draw(out / name)
            files.add(out / name)
        except Exception as exc:
            say(f"error: could not draw {out / name}: {type(exc).__name__}: {exc}")
            failed.append(name)
    return failed


def check_video_path(out: FilePath, suffix: str = ".mp4", option: str = "--out") -> str | None:
    """Why ``out`` (given as ``option``) cannot take the video (``suffix`` ``.mp4``) or the still
    (``.png``), or None if it can: it must end in ``suffix``, not be a folder, and its folder must
    exist or be creatable, and be writable."""
    from qlmujoco.cli import check_output_dir

    what = "the video is an MP4" if suffix == ".mp4" else "--still writes a PNG"
    if out.is_dir():
        return f"{option} {out}: is a folder; give a file path ending in {suffix}"
    if out.suffix.lower() != suffix:
        return f"{option} {out}: {what}; give a path ending in {suffix}"
    try:
        check_output_dir(out.parent, f"{option} {out}: folder")
    except OutputError as exc:
        return str(exc)
    return None


def markdown_table(header: list[str], rows: list[list]) -> str:
    """A Markdown table: a header row, the separator, one line per row of cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def moves_type(option: str = "--moves", allowed: Sequence[int] = (4, 8), why: str = ""):
    """An argparse ``type``: the action model, one of ``allowed`` (4: orthogonal, 8: with diagonals,
    `qlmujoco.diagonal`); ``why`` says why a value is not allowed where only 4 is."""
    choice = " or ".join(str(a) for a in allowed)

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be {choice}, got {text!r}") from None
        if value not in allowed:
            raise argparse.ArgumentTypeError(f"{option} must be {choice}{why}, got {value}")
        return value

    return parse


def add_moves_options(ap: argparse.ArgumentParser) -> None:
    """``--moves`` (4, the dissertation's orthogonal model and the default, or 8 with diagonals) and
    ``--diagonal-penalty W`` (>= 0, the reward term of a diagonal next to an obstacle; 8 moves only)."""
    g = ap.add_argument_group("diagonal moves (qlmujoco.diagonal)")
    g.add_argument("--moves", type=moves_type(), default=4,
                   help="action model: 4 (orthogonal moves and 90-degree turns, the default) or 8 (diagonal moves "
                   "and 45-degree turns, no corner cutting)")
    g.add_argument("--diagonal-penalty", type=finite("--diagonal-penalty", 0, low_open=False), default=0.0,
                   metavar="W", help="reward -W on a diagonal move next to an obstacle (needs --moves 8; default 0)")


def check_moves_options(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """What `add_moves_options` cannot check alone: a diagonal penalty needs ``--moves 8``."""
    if args.diagonal_penalty and args.moves != 8:
        ap.error(f"--diagonal-penalty {args.diagonal_penalty:g} needs --moves 8 (the orthogonal model has no diagonals)")


def study_weights(preset: str, args: argparse.Namespace):
    """The reward weights of ``preset`` with the diagonal penalty of ``args`` (`add_moves_options`)."""
    from dataclasses import replace

    from qlmujoco.mdp import RewardWeights

    return replace(RewardWeights.preset(preset), diagonal=-args.diagonal_penalty) if args.diagonal_penalty \
        else RewardWeights.preset(preset)


def add_lift_options(ap: argparse.ArgumentParser, covers: str) -> None:
    """``--lifts teleport|resource`` and the lift times and capacity (`qlmujoco.fleet.lifts.LiftTimes`);
    ``covers`` says in the help which methods the lift cars serve."""
    from qlmujoco.fleet import lifts

    group = ap.add_argument_group("lifts (section 4.3; qlmujoco.fleet.lifts)")
    group.add_argument("--lifts", choices=lifts.LIFT_MODES, default="teleport",
                       help="teleport: a channel ride is one move (Table 8, default); resource: each channel a lift "
                            f"car with call, door and travel times, a capacity, a queue at each landing and no contact "
                            f"inside the car ({covers})")
    defaults = lifts.LiftTimes()
    group.add_argument("--lift-capacity", type=count("--lift-capacity"), default=None,
                       help=f"robots per car (--lifts resource; default {defaults.capacity})")
    for name, what in (("call", "from dispatch to doors open"), ("door", "for a robot to enter or leave"),
                       ("travel", "for one storey")):
        group.add_argument(f"--lift-{name}-s", type=finite(f"--lift-{name}-s", 0, low_open=False), default=None,
                           help=f"seconds {what} (--lifts resource; default {getattr(defaults, name + '_s'):g}, an "
                                f"assumption: docs/open_questions.md; grid step {lifts.STEP_S:g} s)")


def lift_times(ap: argparse.ArgumentParser, args: argparse.Namespace):
    """The `qlmujoco.fleet.lifts.LiftTimes` of ``--lifts resource`` (None for teleport); a lift
    option given with ``--lifts teleport`` is refused in one line."""
    from qlmujoco.fleet import lifts

    given = [f"--lift-{k.replace('_', '-')}" for k in ("capacity", "call_s", "door_s", "travel_s")
             if getattr(args, f"lift_{k}") is not None]
    if args.lifts == "teleport":
        if given:
            ap.error(f"{given[0]} applies to --lifts resource only (with --lifts teleport a ride is one move)")
        return None
    d = lifts.LiftTimes()
    return lifts.LiftTimes(call_s=d.call_s if args.lift_call_s is None else args.lift_call_s,
                           door_s=d.door_s if args.lift_door_s is None else args.lift_door_s,
                           travel_s=d.travel_s if args.lift_travel_s is None else args.lift_travel_s,
                           capacity=d.capacity if args.lift_capacity is None else args.lift_capacity)
