"""Fill the generated blocks of README.md and docs/*.md from the runs' ``results/<map>/summary.json``.

    python -m experiments.update_readme [--readme FILE ...] [--results results] [--check]

Run in the root of a checkout: by default it fills ``README.md`` and every ``docs/*.md`` page
(the grid studies' tables are in ``docs/grid_studies.md``); ``--readme FILE`` (repeatable) names
the files instead. Every file is read and filled before any is written, so an error leaves all
of them as they were.

A block is the text between ``<!-- generated:KIND:MAP -->`` and ``<!-- /generated -->``; the
markers stay, the text between them is replaced. Kinds:

* ``table``: the printed table of the grid study on MAP, with the note under it, exactly as
  ``python -m experiments.MAP`` prints it (`qlmujoco.report.format_table`, `study_note`).
* ``convergence``: how many of the Q-tables had every start state converged at the first
  convergence check, and how many states the others forced starts from.
* ``setup``: seeds, start poses and episodes of the run.

Run the studies first (``python -m experiments.lars_map1`` and so on), then this command; with
``--check`` it changes nothing and exits 1 if the README is not what the results say.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path as FilePath

from . import commands
from qlmujoco.files import write_text
from qlmujoco.planners import DISPLAY_NAMES
from qlmujoco.report import format_table, study_note

BLOCK = re.compile(r"(<!-- generated:(?P<kind>[a-z]+):(?P<map>[A-Za-z0-9_]+) -->\n)(?P<body>.*?)(<!-- /generated -->)",
                   re.S)


def table_block(summary: dict) -> str:
    meta = summary["meta"]
    return "```\n" + format_table(summary["planners"], meta["map"], DISPLAY_NAMES, study_note(summary)) + "\n```\n"


def convergence_block(summary: dict) -> str:
    checks = summary["meta"]["ql_not_converged_at_checks"]
    n = len(checks)
    first = [c[0] for c in checks.values() if c]
    if not first:
        return f"None of the {n} Q-tables had a convergence check (this schedule has none).\n"
    episode = first[0][0]
    converged = sum(1 for c in first if c[1] == 0)
    others = [c[1] for c in first if c[1] > 0]
    text = f"{converged} of the {n} seeds have every start state converged at the first check (episode {episode:,})"
    if others:
        rounds = [sum(1 for c in v if c[1] > 0) for v in checks.values() if v and v[0][1] > 0]
        text += (f"; the other {len(others)} force starts from {min(others)} to {max(others)} states for "
                 f"{min(rounds)} to {max(rounds)} checks")
    return text + ".\n"


def setup_block(summary: dict) -> str:
    meta = summary["meta"]
    return (f"{len(meta['seeds'])} seeds, {meta['start_poses']} start poses, {meta['config']['episodes']:,} "
            f"episodes a table ({meta['schedule']} schedule)\n")


KINDS = {"table": table_block, "convergence": convergence_block, "setup": setup_block}


def fill(text: str, results: FilePath, source: str = "README.md") -> str:
    """``text`` with every generated block filled from ``results/<map>/summary.json``.

    Raises:
        ValueError: an unknown block kind, or a missing or unreadable summary, naming the line.
    """
    summaries: dict[str, dict] = {}

    def replace(match: re.Match) -> str:
        line = text.count("\n", 0, match.start()) + 1
        kind, name = match["kind"], match["map"]
        if kind not in KINDS:
            raise ValueError(f"{source}:{line}: unknown generated block kind {kind!r} (known: {', '.join(KINDS)})")
        if name not in summaries:
            path = results / name / "summary.json"
            try:
                summaries[name] = json.loads(path.read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise ValueError(f"{source}:{line}: {path} does not exist: run python -m experiments.{name} "
                                 f"first") from None
            except (ValueError, UnicodeDecodeError) as exc:
                raise ValueError(f"{source}:{line}: {path}: not a summary ({exc})") from None
        return match[1] + KINDS[kind](summaries[name]) + match[5]

    return BLOCK.sub(replace, text)


def default_files(root: FilePath = FilePath(".")) -> list[FilePath]:
    """``README.md`` and every ``docs/*.md`` page under ``root`` (a checkout's root).

    Raises:
        ValueError: ``root`` holds no README.md (not a checkout's root), in one line.
    """
    readme = root / "README.md"
    if not readme.is_file():
        where = "here" if root == FilePath(".") else str(root)
        raise ValueError(f"{readme}: no such file {where}: run update_readme in the root of a checkout, "
                         "or name the files with --readme FILE")
    return [readme] + sorted((root / "docs").glob("*.md"))


def main(argv=None) -> int:
    from ..cli import OneLineParser

    ap = OneLineParser(prog=commands.prog("update_readme"), description=__doc__.splitlines()[0])
    ap.add_argument("--readme", type=FilePath, action="append", metavar="FILE",
                    help="a file to fill (repeatable; default README.md and docs/*.md of the current folder)")
    ap.add_argument("--results", type=FilePath, default=FilePath("results"), help="results folder (default results)")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is out of date")
    args = ap.parse_args(argv)
    try:
        files = args.readme or default_files()
        texts = {f: f.read_text(encoding="utf-8") for f in files}
        filled = {f: fill(old, args.results, str(f)) for f, old in texts.items()}
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for f, old in texts.items():
        new, blocks = filled[f], len(BLOCK.findall(old))
        if args.check:
            print(f"{f}: {_blocks(blocks)}, {'up to date' if new == old else 'OUT OF DATE'}")
        else:
            if new != old:
                write_text(f, new)
            print(f"{f}: {_blocks(blocks)} filled from {args.results}/{'' if new != old else ' (no change)'}")
    return 1 if args.check and any(filled[f] != texts[f] for f in files) else 0


def _blocks(n: int) -> str:
    return f"{n} generated block{'' if n == 1 else 's'}"

if __name__ == "__main__":
    sys.exit(main())
