"""update_readme fills the generated blocks of the README and of every docs/ page, all or none,
and outside a checkout says so in one line."""

import json

from qlmujoco.studies.update_readme import main as update

SETUP = "3 seeds, 12 start poses, 1,000 episodes a table (lars2023 schedule)\n"
"""What the ``setup`` block says of the summary below (hand count)."""


def _checkout(root):
    (root / "results" / "tiny").mkdir(parents=True)
    summary = {"meta": {"seeds": [0, 1, 2], "start_poses": 12, "config": {"episodes": 1000}, "schedule": "lars2023"}}
    (root / "results" / "tiny" / "summary.json").write_text(json.dumps(summary))
    (root / "docs").mkdir()
    (root / "README.md").write_text("front\n<!-- generated:setup:tiny -->\nold\n<!-- /generated -->\n")
    (root / "docs" / "page.md").write_text("a\n<!-- generated:setup:tiny -->\nold\n<!-- /generated -->\nb\n"
                                           "<!-- generated:setup:tiny -->\n<!-- /generated -->\n")
    (root / "docs" / "plain.md").write_text("no blocks\n")
    (root / "notes.md").write_text("<!-- generated:setup:tiny -->\nmine\n<!-- /generated -->\n")


def test_it_fills_the_readme_and_every_docs_page_by_default(tmp_path, monkeypatch, capsys):
    _checkout(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert update(["--check"]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "README.md: 1 generated block, OUT OF DATE", "docs/page.md: 2 generated blocks, OUT OF DATE",
        "docs/plain.md: 0 generated blocks, up to date"]
    assert update([]) == 0
    block = f"<!-- generated:setup:tiny -->\n{SETUP}<!-- /generated -->\n"
    assert (tmp_path / "README.md").read_text() == "front\n" + block
    assert (tmp_path / "docs" / "page.md").read_text() == "a\n" + block + "b\n" + block
    assert (tmp_path / "docs" / "plain.md").read_text() == "no blocks\n"
    assert "mine" in (tmp_path / "notes.md").read_text()  # only README.md and docs/*.md
    capsys.readouterr()
    assert update(["--check"]) == 0
    (tmp_path / "docs" / "page.md").write_text("a\n<!-- generated:setup:tiny -->\nstale\n<!-- /generated -->\n")
    assert update(["--check"]) == 1  # a stale page alone makes the check fail
    assert "docs/page.md: 1 generated block, OUT OF DATE" in capsys.readouterr().out


def test_an_error_in_one_page_writes_no_file(tmp_path, monkeypatch, capsys):
    _checkout(tmp_path)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "docs" / "page.md").write_text("x\n<!-- generated:table:missing -->\n<!-- /generated -->\n")
    assert update([]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: docs/page.md:2: ") and "missing" in err
    assert "old" in (tmp_path / "README.md").read_text()  # filled first, but not written


def test_named_files_instead_of_the_default(tmp_path, monkeypatch):
    _checkout(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert update(["--readme", "notes.md"]) == 0
    assert SETUP in (tmp_path / "notes.md").read_text() and "old" in (tmp_path / "README.md").read_text()


def test_outside_a_checkout_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert update(["--check"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith("error: README.md: no such file here: run update_readme in the root of a checkout")
