"""REPORT.md's generic section: a summary no registered kind takes (e.g. ``library_h2``'s), as a
table of each of its lists of records. It is not registered: the driver (`qlmujoco.studies.report`)
puts it last; its summaries' lists must hold objects only (`mixed_records`)."""

from __future__ import annotations

from .report_common import fmt
from .report_kinds import Kind, Run, type_name


def _cell(v) -> str:
    return fmt(v, 3) if isinstance(v, float) else str(v)


def generic_section(summary) -> str:
    """Any other summary (an object or a list of records): a table of each list of records in it,
    its columns the scalar fields of its records (the first 12, in order of appearance)."""
    lines = []
    items = summary.items() if isinstance(summary, dict) else [("records", summary)]
    for key, value in items:
        if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            fields = list(dict.fromkeys(k for rec in value for k, v in rec.items() if not isinstance(v, (dict, list))))
            fields = fields[:12]
            lines += [f"`{key}`:", "", "| " + " | ".join(fields) + " |", "|" + " --- |" * len(fields)]
            for rec in value:
                lines.append("| " + " | ".join(_cell(rec.get(k, "")) for k in fields) + " |")
            lines.append("")
    return "\n".join(lines) or "(no records)"


def _generic_sections(runs: list[Run]) -> list[str]:
    out: list[str] = []
    for run in runs:
        out += [run.heading("Other results"), "", run.provenance(), "", generic_section(run.summary), ""]
        figs = run.figures(run.folder.parent)
        if figs:
            out += ["Figures: " + ", ".join(figs), ""]
    return out


GENERIC = Kind("records", matches=lambda s: True, fields={}, write=_generic_sections)
"""The section of a summary no registered kind takes; its lists must hold objects only (`mixed_records`)."""


def mixed_records(summary) -> str | None:
    """The first list of records in a generic summary that mixes objects with other values."""
    items = summary.items() if isinstance(summary, dict) else [("records", summary)]
    for key, value in items:
        if isinstance(value, list) and any(isinstance(v, dict) for v in value):
            for i, v in enumerate(value):
                if not isinstance(v, dict):
                    return f"{key}[{i}] is {type_name(v)} among records (objects)"
    if isinstance(summary, list) and summary and not any(isinstance(v, dict) for v in summary):
        return "a list of records holds no object"
    return None
