"""Bad maps and layouts at the command line: one line naming the option and the file, exit 2, and
nothing written (before, each was a traceback: ValueError, MapError or IsADirectoryError)."""

import pytest

from qlmujoco.mdp import DEFAULT_MEMORY_BUDGET_BYTES, estimate_mdp_bytes
from qlmujoco.grid import parse_map


def _over_budget_map(tmp_path):
    """A 250 x 250 map with 8 targets: 64 million states, about 4.6 GB of tables."""
    rows = [["."] * 250 for _ in range(250)]
    for i in range(8):
        rows[0][2 * i] = str(i + 1)
    text = "\n".join("".join(r) for r in rows) + "\n"
    assert estimate_mdp_bytes(parse_map(text)) > DEFAULT_MEMORY_BUDGET_BYTES
    path = tmp_path / "big.txt"
    path.write_text(text)
    return path


def _command(name):
    from qlmujoco.studies import commands

    return lambda argv: commands.run(name, argv)


def _fleet(module):
    import importlib

    return importlib.import_module(f"qlmujoco.fleet.{module}").main


CASES = [
    # (command, its arguments with {big}, {folder}, {out}; what the error line must say)
    ("grid_study", ["--map", "{big}", "--out", "{out}"], "--map: map 'big' (250 x 250 cells, 8 targets) has 64,000,000 states"),
    ("grid_study", ["--map", "{folder}", "--out", "{out}"], "--map: {folder}: cannot read the map file"),
    ("energy_study", ["--maps", "nosuch", "--out", "{out}"], "--maps: nosuch: no such map file (shipped maps: "),
    ("energy_study", ["--maps", "lars_map1", "{folder}", "--out", "{out}"], "--maps: {folder}: cannot read the map file"),
    ("energy_study", ["--maps", "{big}", "--out", "{out}"], "above the memory budget of 4.00 GB"),
    ("render_video", ["--map", "{big}", "--out", "{out}/v.mp4"], "--map: map 'big' (250 x 250 cells"),
    ("fleet.centralized", ["--library", "{folder}"], "--library: {folder}: cannot read the library file"),
    ("fleet.sim", ["--library", "nosuch"], "--library: nosuch: no such library file"),
]


@pytest.mark.parametrize("command, args, says", CASES, ids=[f"{c} {a[1]}" for c, a, _ in CASES])
def test_a_bad_map_or_layout_is_one_line_and_exit_2_before_any_output(tmp_path, capsys, command, args, says):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    fill = {"big": str(_over_budget_map(tmp_path)), "folder": str(folder), "out": str(tmp_path / "out")}
    argv = [a.format(**fill) for a in args]
    main = _fleet(command.split(".")[1]) if command.startswith("fleet.") else _command(command)
    with pytest.raises(SystemExit) as exit_:
        status = main(argv)
        raise SystemExit(status)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error:" in err[-1] and says.format(**fill) in err[-1], err
    assert not any("Traceback" in line for line in err)
    assert not (tmp_path / "out").exists()  # refused before the output folder was made


STUDIES_WITH_A_RUN_STORE = ["energy_study", "speed_study", "scaling_study", "library_multiagent", "warehouse_study"]


@pytest.mark.parametrize("name", STUDIES_WITH_A_RUN_STORE)
@pytest.mark.parametrize("typed_as", [None, "qlmujoco {name}", "python -m qlmujoco {name}"])
def test_a_study_names_itself_as_it_was_typed_in_one_error_line(tmp_path, capsys, name, typed_as):
    """The shared run options are checked the same way by every resumable study, and the error
    line starts with the command the user typed (``python -m experiments.NAME`` by default)."""
    from qlmujoco.studies import commands

    out = tmp_path / "out"
    cases = [(["--jobs", "0"], "--jobs must be at least 1, got 0"),
             (["--jobs", "two"], "--jobs must be an integer, got 'two'"),
             (["--address", "127.0.0.1:1"], "--address needs --backend ray")]
    prog = (typed_as or "python -m experiments.{name}").format(name=name)
    for argv, says in cases:
        with pytest.raises(SystemExit) as exit_:
            commands.run(name, argv + ["--out", str(out)], typed_as=typed_as and prog)
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"{prog}: error: ") and says in err[0], err
    assert not out.exists()
    assert commands.prog(name) == f"python -m experiments.{name}"  # the running command's name is not kept


def test_the_console_script_passes_its_own_name_to_the_command(capsys):
    from qlmujoco.studies import commands

    with pytest.raises(SystemExit):
        commands.main(["energy_study", "--jobs", "0"], typed_as="python -m qlmujoco")
    assert capsys.readouterr().err.startswith("python -m qlmujoco energy_study: error: --jobs must be at least 1")
    assert commands.main(["nosuch"], typed_as="python -m qlmujoco") == 2
    assert capsys.readouterr().err.startswith("python -m qlmujoco: unknown command 'nosuch'")
