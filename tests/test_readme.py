"""The README and the docs/ pages work as typed: the Python blocks run, the Quickstart has the two
commands CI runs, every command they name exists with the options they show, every link they make
leads somewhere, and the README stays a front door."""

import contextlib
import importlib.util
import io
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from qlmujoco.studies import commands

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
PAGES = {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8") for p in sorted((ROOT / "docs").glob("*.md"))}
DOCS = {"README.md": README, **PAGES}
"""Every page of the documentation by its path from the checkout's root."""


def _section(title: str, text: str = README) -> str:
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end >= 0 else None]


def _blocks(text: str, language: str, page: str = README) -> list[tuple[int, str]]:
    """(line number in ``page``, code) of each fenced block of ``language`` in ``text``, a part of ``page``."""
    out = []
    for m in re.finditer(rf"^```{language}\n(.*?)^```$", text, flags=re.S | re.M):
        line = page[: page.index(m.group(0))].count("\n") + 2
        out.append((line, m.group(1)))
    return out


API = PAGES["docs/api.md"]
PYTHON_BLOCKS = _blocks(API, "python", API)


def test_the_python_api_section_has_the_single_robot_and_fleet_programs():
    assert [line for line, _ in _blocks(_section("From Python", API), "python", API)] == [line for line, _ in PYTHON_BLOCKS]
    assert len(PYTHON_BLOCKS) == 2


@pytest.mark.parametrize("line, code", PYTHON_BLOCKS, ids=[f"docs/api.md:{line}" for line, _ in PYTHON_BLOCKS])
def test_readme_python_block_runs(line, code):
    namespace: dict = {"__name__": "__readme__"}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, f"docs/api.md:{line}", "exec"), namespace)
    assert printed.getvalue().strip(), "the block prints what it computed"
    # What each block claims to have made, checked against the objects themselves.
    if "simulate(grid_map" in code:
        path, run, grid_map = namespace["path"], namespace["run"], namespace["grid_map"]
        assert path.success and run.success
        assert namespace["path_metrics"](path, grid_map.cell_size, namespace["mdp"].weights).length_m == (
            path.forward_moves * grid_map.cell_size)
    if "run_policy(" in code:
        run, cbs, task = namespace["run"], namespace["cbs"], namespace["task"]
        assert cbs.success and cbs.books_delivered == len(task.books) == 4
        assert run.n_robots == cbs.n_robots == 3


def test_quickstart_has_exactly_the_two_commands_and_ci_runs_the_test_command_verbatim():
    quickstart = _blocks(_section("Quickstart"), "bash")
    assert len(quickstart) == 2
    main_job, tests = (code.strip() for _, code in quickstart)
    assert main_job.startswith("python3 -m venv .venv && ") and "experiments.lars_map1" in main_job
    assert tests.startswith("python3 -m venv .venv && ") and tests.endswith("-m pytest -q")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert tests in ci


def test_every_module_the_readme_runs_exists():
    # Every `python -m MODULE` anywhere in the README and the docs pages, checked without running it.
    modules = set(re.findall(r"python -m ([A-Za-z_][\w.]*)", "\n".join(DOCS.values()))) - {"venv", "pytest", "pip"}
    modules = {m for m in modules if not m.split(".")[-1].isupper()}  # experiments.NAME: a placeholder
    assert {"experiments.lars_map1", "qlmujoco.scene"} <= modules
    for module in sorted(modules):
        if module.startswith("experiments."):
            assert module.split(".", 1)[1] in commands.COMMANDS, module
        assert importlib.util.find_spec(module) is not None, module


def _help(module: str) -> str:
    """The ``--help`` text of the command ``python -m module`` runs."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as done:
        if module.startswith("experiments."):
            commands.run(module.split(".", 1)[1], ["--help"])
        else:
            importlib.import_module(module).main(["--help"])
    assert done.value.code == 0
    return out.getvalue()


def test_the_entry_point_table_commands_take_the_options_it_shows():
    table = _section("Entry points").split("| command | what it does |", 1)[1]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) >= 10
    for row in rows:
        for cmd in re.findall(r"`(python -m [^`]+)`", row):
            words = shlex.split(cmd)
            help_text = _help(words[2])
            for flag in (w for w in re.findall(r"--[a-z][\w-]*", row)):
                assert flag in help_text, f"{cmd}: {flag} is not an option of {words[2]}"
    listed = set(re.findall(r"python -m experiments\.(\w+)", table.split("\n\n", 1)[0]))
    assert listed - set(commands.COMMANDS) == set()


def test_constraints_pin_every_dependency_within_pyprojects_ranges():
    tomllib = pytest.importorskip("tomllib")
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    wanted = project["dependencies"] + [r for extra in project["optional-dependencies"].values() for r in extra]
    for spec in map(Requirement, wanted):
        name = canonicalize_name(spec.name)
        assert name in pins, f"constraints.txt has no pin for {spec.name}"
        assert spec.specifier.contains(pins[name]), f"constraints.txt: {spec.name}=={pins[name]} is outside {spec}"


def test_the_readme_picture_is_what_its_documented_command_makes(tmp_path):
    # The committed image is the output of the command the README gives for it, run here again
    # into a temporary folder; software rendering is deterministic up to rounding.
    imageio = pytest.importorskip("imageio.v2")
    (picture,) = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", README)
    (command,) = [c for _, c in _blocks(README, "bash") if picture in c]
    words = shlex.split(command.strip())
    assert words[:3] == ["python", "-m", "experiments.render_video"]
    args = words[3:]
    args[args.index("--out") + 1] = str(tmp_path / "again.png")
    from qlmujoco.studies import render_video

    with contextlib.redirect_stdout(io.StringIO()):
        assert render_video.main(args) == 0
    committed = imageio.imread(ROOT / picture).astype(int)
    again = imageio.imread(tmp_path / "again.png").astype(int)
    assert committed.shape == again.shape
    assert np.abs(committed - again).mean() < 1.0
    assert (ROOT / picture).stat().st_size < 50_000  # kept small


def test_the_readme_is_a_front_door():
    # What it is, the picture, the Quickstart, the entry points, where results go, the results,
    # the documentation, citing and the licence, in at most about 300 lines; the rest is in docs/.
    assert len(README.splitlines()) <= 300
    titles = re.findall(r"^## (.+)$", README, re.M)
    assert titles == ["Quickstart", "Entry points", "Where results go", "Results", "Documentation", "Citing", "License"]
    documentation = _section("Documentation")
    linked = set(re.findall(r"\]\((docs/[\w.-]+\.md)\)", README)) | {
        f"docs/{name}" for name in re.findall(r"\]\(([\w.-]+\.md)\)", PAGES["docs/README.md"])}
    assert set(PAGES) <= linked, "a docs page neither the README nor docs/README.md links to"
    assert "(docs/README.md)" in documentation


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _outside_code(text: str) -> str:
    return re.sub(r"^```.*?^```$", "", text, flags=re.S | re.M)


LINKING = {**DOCS, **{name: (ROOT / name).read_text(encoding="utf-8")
                      for name in ("models/pioneer3dx/README.md", "models/maps/README.md")}}
"""The documentation and the model's and maps' READMEs, which link to it."""


@pytest.mark.parametrize("page", sorted(LINKING))
def test_every_link_of_the_page_leads_to_a_file_and_heading_that_exist(page):
    text = _outside_code(LINKING[page])
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    assert links or page != "README.md"
    for link in links:
        if re.match(r"[a-z]+:", link):  # https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        path = (ROOT / page).parent / target if target else ROOT / page
        assert path.exists(), f"{page}: {link}: no such file"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", _outside_code(path.read_text(encoding="utf-8")), re.M)
            assert anchor in {_slug(h) for h in headings}, f"{page}: {link}: no such heading"


def _row(table: str, first: str) -> list[str]:
    (line,) = [line for line in table.splitlines() if line.startswith(f"| {first} ")]
    return [cell.strip() for cell in line.strip("|").split("|")]


@pytest.mark.parametrize("name", ["lars_map1", "lars_map2", "cba_library"])
def test_the_front_doors_grid_results_are_the_generated_tables_of_the_page(name):
    # The README's short table repeats figures of docs/grid_studies.md's generated blocks, which
    # update_readme refills: the two must say the same.
    block = re.search(rf"<!-- generated:table:{name} -->\n```\n(.*?)```", PAGES["docs/grid_studies.md"], re.S)[1]
    numbers = {row.split()[0]: re.findall(r"-?\d+\.\d+|-(?= )", row) for row in block.splitlines()[2:7]}
    ql, dijkstra = numbers["QL"], numbers["Dijkstra"]
    # columns: length ± sd, as pub. ± sd, pub. length ± sd, turns>1st ± sd, pub. turns ± sd, ...
    gap = re.search(r"QL gap to the optimum .*?: [\d.]+ \(([\d.]+) %\)", block)[1]
    row = _row(_section("Results"), f"`{name}`")
    assert row[1] == f"{ql[0]} m, {ql[6]} turns"
    assert row[2] == f"{ql[4]} m, {ql[8]}"
    assert row[3] == f"{dijkstra[2]} m, {dijkstra[6]}"
    assert row[4] == f"{dijkstra[4]} m, {dijkstra[8]}"
    assert row[5] == f"{gap} %"
