"""REPORT.md's registry of kinds of summary, below the driver (`qlmujoco.studies.report`) and the
section modules (``report_*.py``), which both import it: `Run` (one run folder's summary), `Kind`
and the `kind` decorator that registers a section writer in `KINDS`, the ``matches`` helpers
`study_is` and `has_keys`, and `check_fields`, the check of `Kind.fields` made before a section runs."""

from __future__ import annotations

import datetime as _dt
import shlex
from dataclasses import dataclass
from pathlib import Path as FilePath
from typing import Callable

NUMBER = (int, float)
"""A field type of `Kind.fields`: a JSON number (a bool is not one)."""
OPTIONAL_NUMBER = (int, float, type(None))
"""A number or null (missing is allowed too: see `Kind.fields`)."""


# ----------------------------------------------------------------------------------------------
# Runs and their kinds


@dataclass(frozen=True)
class Run:
    """One run folder's summary: ``results/<name>/summary.json`` and the folder's manifest.

    Attributes:
        name: the folder's name (each section is named after it).
        folder: the folder.
        summary: the parsed ``summary.json`` (an object, or a list of objects).
        manifest: the folder's ``manifest.json`` (`qlmujoco.cli.RunFiles`), None when absent or unreadable.
    """

    name: str
    folder: FilePath
    summary: dict | list
    manifest: dict | None

    @property
    def meta(self) -> dict:
        return self.summary.get("meta", {}) if isinstance(self.summary, dict) else {}

    def heading(self, title: str, level: int = 2) -> str:
        """The section's heading: ``title`` and the run folder, e.g. ``## Energy study (run `scratch/`)``."""
        return f"{'#' * level} {title} (run `{self.name}/`)"

    def provenance(self) -> str:
        """Which run wrote the summary: its command and start time, from the folder's manifest."""
        m = self.manifest
        if not m:
            when = _dt.datetime.fromtimestamp((self.folder / "summary.json").stat().st_mtime).strftime("%Y-%m-%dT%H:%M:%S")
            return f"Run folder `{self.name}/`: no readable manifest.json; `summary.json` written {when}."
        state = "complete" if m.get("complete") else "not complete (interrupted or still running)"
        return (f"Run folder `{self.name}/`, made by `{command_line(m.get('command') or [])}`, "
                f"started {m.get('started', '?')}, {state}.")

    def figures(self, results: FilePath) -> list[str]:
        return [f"[{p.name}]({p.relative_to(results).as_posix()})" for p in sorted(self.folder.rglob("*.png"))]


def command_line(argv: list) -> str:
    """A manifest's ``command`` (a ``sys.argv``) as the user would type it."""
    argv = [str(a) for a in argv]
    if not argv:
        return "?"
    first = FilePath(argv[0])
    if first.name == "__main__.py" and first.parent.name == "qlmujoco":
        head = ["qlmujoco"]
    elif first.suffix == ".py" and first.parent.name == "experiments":
        head = ["python", "-m", f"experiments.{first.stem}"]
    else:
        head = [first.name]
    return shlex.join(head + argv[1:])


@dataclass(frozen=True)
class Kind:
    """A kind of summary and the function that writes its sections.

    Attributes:
        title: what the summaries are ("Energy study"), used in skip messages.
        matches: True for a summary of this kind (any JSON value may be passed; an exception
            counts as False).
        fields: what the section reads, checked before it runs: ``"a.b"`` is key ``b`` of the
            object at key ``a``; ``"a[]"`` every item of the list at ``a``, ``"a[].b"`` key ``b``
            of each. Each maps to the allowed type(s); a field whose types include None may be
            missing.
        write: the runs of this kind, in folder order -> the markdown lines of their sections.
    """

    title: str
    matches: Callable[[object], bool]
    fields: dict
    write: Callable[[list[Run]], list[str]]


KINDS: list[Kind] = []
"""The registered kinds, in report order (`kind`)."""


def kind(title: str, matches: Callable[[object], bool], fields: dict | None = None):
    """Register the decorated function as the section writer of summaries that ``matches``."""
    def register(write: Callable[[list[Run]], list[str]]):
        KINDS.append(Kind(title, matches, dict(fields or {}), write))
        return write
    return register


def study_is(name: str) -> Callable[[object], bool]:
    """``matches`` for the summaries whose ``meta.study`` is ``name``."""
    return lambda s: isinstance(s, dict) and isinstance(s.get("meta"), dict) and s["meta"].get("study") == name


def has_keys(*keys: str) -> Callable[[object], bool]:
    """``matches`` for the summary objects that hold every one of ``keys``."""
    return lambda s: isinstance(s, dict) and all(k in s for k in keys)


def check_fields(summary, fields: dict, what: str = "the summary") -> str | None:
    """The first problem of ``summary`` (called ``what``) against ``fields`` (`Kind.fields`), or None."""
    for path, types in fields.items():
        types = types if isinstance(types, tuple) else (types,)
        problem = _check_path(summary, path.replace("[]", ".[]").split("."), types, "", what)
        if problem:
            return problem
    return None


_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null",
               int: "an integer", float: "a number"}


def type_name(value) -> str:
    """What a JSON value is, in words ("an object", "a number", ...)."""
    return "a number" if type(value) is int else _TYPE_NAMES.get(type(value), type(value).__name__)


def _types_name(types: tuple) -> str:
    """What a field of ``types`` must be, in words ("a number or null")."""
    names = [_TYPE_NAMES.get(t, t.__name__) for t in types if not (t is int and float in types)]
    return " or ".join(dict.fromkeys(names))


def _check_path(value, parts: list[str], types: tuple, where: str, what: str) -> str | None:
    if not parts:
        if isinstance(value, bool) and bool not in types:
            return f"{where} is a boolean"
        if not isinstance(value, types):
            return f"{where} is {type_name(value)}, not {_types_name(types)}"
        return None
    part, rest = parts[0], parts[1:]
    if part == "[]":
        if not isinstance(value, list):
            return f"{where} is {type_name(value)}, not a list"
        for i, item in enumerate(value):
            problem = _check_path(item, rest, types, f"{where}[{i}]", what)
            if problem:
                return problem
        return None
    if not isinstance(value, dict):
        return f"{where or what} is {type_name(value)}, not an object"
    here = f"{where}.{part}" if where else part
    if part not in value:
        return None if type(None) in types else f"{here} is missing"
    return _check_path(value[part], rest, types, here, what)
