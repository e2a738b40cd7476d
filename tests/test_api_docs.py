"""The API reference builds (pdoc) with a page for every module, from the docstrings."""

import pkgutil

import pytest

import qlmujoco
from qlmujoco.studies import api_docs


def test_the_reference_has_a_page_for_every_module_with_its_docstrings(tmp_path):
    pytest.importorskip("pdoc")
    out = tmp_path / "api"
    pages = api_docs.build(out, show_source=False)  # the command adds the highlighted source
    modules = {"qlmujoco"} | {m.name for m in pkgutil.walk_packages(qlmujoco.__path__, "qlmujoco.")}
    modules.discard("qlmujoco.__main__")
    assert {p.relative_to(out).with_suffix("").as_posix().replace("/", ".") for p in pages} == modules | {"index"}
    assert (out / "search.js").is_file()
    env = (out / "qlmujoco" / "env.html").read_text(encoding="utf-8")
    assert "Multi-goal navigation on a grid map" in env and "max_steps" in env
    mdp = (out / "qlmujoco" / "mdp.html").read_text(encoding="utf-8")
    assert "memory_budget_bytes" in mdp and "Tabulate the MDP" in mdp
    # Built again, the reference replaces the previous build's pages: one it no longer writes goes
    # (listed in the manifest), a file no manifest lists stays; no temporary folder is left beside it.
    import json

    manifest = json.loads((out / "manifest.json").read_text())
    (out / "qlmujoco" / "stale.html").write_text("old")
    manifest["files"].append("qlmujoco/stale.html")
    (out / "manifest.json").write_text(json.dumps(manifest))
    (out / "NOTES.md").write_text("mine")
    (out / "results").mkdir()
    (out / "results" / "run.csv").write_text("a,b")
    api_docs.build(out, show_source=False)
    assert not (out / "qlmujoco" / "stale.html").exists()
    assert (out / "NOTES.md").read_text() == "mine" and (out / "results" / "run.csv").read_text() == "a,b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["api"]
    assert set(api_docs.expected_pages()) == {p.relative_to(out).as_posix() for p in out.rglob("*")
                                              if p.is_file()} - {"manifest.json", "NOTES.md", "results/run.csv"}


def test_the_users_files_beside_a_reference_are_never_deleted_and_a_clash_is_refused(tmp_path, capsys):
    """Issue 26: api_docs --out DIR deleted DIR outright when it held qlmujoco.html, NOTES.md with it."""
    pytest.importorskip("pdoc")
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "index.html").write_text("my own page")  # a name the reference writes, listed by no manifest
    assert api_docs.main(["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "index.html is a file that no manifest lists" in err[-1]
    assert (tmp_path / "notes.txt").read_text() == "mine" and (tmp_path / "index.html").read_text() == "my own page"


def test_out_naming_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    pytest.importorskip("pdoc")
    f = tmp_path / "api.txt"
    f.write_text("x")
    assert api_docs.main(["--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "is a file, not a folder" in err and f.read_text() == "x"
