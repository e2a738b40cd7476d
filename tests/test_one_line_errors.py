"""Issue 26's tracebacks and unclear errors: each is one line naming the parameter and what is
allowed, exit 2, before any work; and a "one-line" error is one line (no usage block above it)."""

import numpy as np
import pytest

from qlmujoco.studies import commands

WALLED = "type octile\nheight 5\nwidth 6\nmap\n@@@@@@\n@....@\n@.@..@\n@....@\n@@@@@@\n"
"""A MovingAI room whose border is a wall: cell (0, 0) is not free, as on every ROS map with a border."""


def _error_line(capsys, name, argv):
    with pytest.raises(SystemExit) as exc:
        commands.run(name, argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err  # exactly one line: no usage block above it
    return lines[0]


@pytest.mark.parametrize("name", list(commands.COMMANDS))
def test_an_unknown_option_is_exactly_one_line_for_every_command(capsys, name):
    line = _error_line(capsys, name, ["--no-such-option"])
    assert "usage:" not in line and ("unrecognized arguments: --no-such-option" in line
                                     or "the following arguments are required" in line)


@pytest.mark.parametrize("module", ["qlmujoco.scene", "qlmujoco.fleet.certificate", "qlmujoco.fleet.sim",
                                    "qlmujoco.fleet.centralized"])
def test_an_unknown_option_is_exactly_one_line_for_every_module_command(capsys, module):
    """The commands run as ``python -m qlmujoco.MODULE`` answer as the studies do: one line, exit 2."""
    import importlib

    with pytest.raises(SystemExit) as exc:
        importlib.import_module(module).main(["--no-such-option"])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "usage:" not in lines[0], lines
    assert lines[0].startswith(f"python -m {module}: error: ")


@pytest.fixture
def walled(tmp_path):
    path = tmp_path / "room.map"
    path.write_text(WALLED)
    return path


@pytest.mark.parametrize("extra, says", [
    (["--targets", "1,1", "-1,3"], "argument --targets: '-1,3' is not ROW,COL (two whole numbers, 0-based)"),  # was "unrecognized arguments"
    (["--targets", "1,1", "--robot-radius", "-0.1"], "--robot-radius: must be a non-negative number of metres"),
    (["--targets", "1,1", "--cell-size", "0"], "--cell-size: must be a positive number of metres"),
])
def test_convert_map_option_errors_name_the_option(tmp_path, capsys, walled, extra, says):
    line = _error_line(capsys, "convert_map", [str(walled), "--cell-size", "0.5", *extra, "-o", str(tmp_path / "o.txt")])
    assert says in line
    assert not (tmp_path / "o.txt").exists()


def test_robot_radius_zero_written_any_way_is_allowed(tmp_path, capsys, walled):
    for text in ("0.00", "0e0", "-0.0"):
        out = tmp_path / f"o{text}.txt"
        assert commands.run("convert_map", [str(walled), "--cell-size", "1", "--targets", "1,1",
                                            "--robot-radius", text, "-o", str(out)]) == 0
        assert out.is_file()


def _ros(tmp_path, side_px=20, res=0.05):
    from PIL import Image

    Image.fromarray(np.full((side_px, side_px), 255, np.uint8)).save(tmp_path / "r.pgm")
    (tmp_path / "r.yaml").write_text(f"image: r.pgm\nresolution: {res}\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n"
                                     "free_thresh: 0.196\nnegate: 0\n")
    return tmp_path / "r.yaml"


@pytest.mark.parametrize("extra, says", [
    (["--cell-size", "1e-4"], "above the memory budget of 4.00 GB"),  # was an 18.6 GiB allocation
    (["--cell-size", "1e9"], "larger than the map itself (1 x 1 m); at most 1 m"),  # was numpy's error
    (["--cell-size", "0.25", "--tile-size", "0.5"], "--tile-size (tile_size) applies to MovingAI .map files only"),
])
def test_convert_map_refuses_cell_sizes_it_cannot_convert_and_a_tile_size_on_yaml(tmp_path, capsys, extra, says):
    yaml = _ros(tmp_path)
    with pytest.raises(SystemExit) as exc:  # convert_map's errors from the conversion: one line, exit 2
        rc = commands.run("convert_map", [str(yaml), *extra, "--targets", "0,0", "--robot-radius", "0",
                                          "-o", str(tmp_path / "o.txt")])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and says in err[0]
    assert not (tmp_path / "o.txt").exists()


def test_the_memory_check_uses_the_grid_size_the_conversion_would_make(tmp_path):
    """A 0.025 m cell on 20 x 20 pixels of 0.05 m: a 40 x 40 grid, converted; the same cell with a
    budget below its bytes is refused (a check on pixels, or on cells of the wrong side, passes)."""
    from qlmujoco.map_import import CONVERSION_BYTES_PER_CELL, check_conversion_size, grid_from_pixels

    blocked = np.zeros((20, 20), bool)
    assert grid_from_pixels(blocked, 0.05, 0.025, 0.0).shape == (40, 40)
    need = 40 * 40 * CONVERSION_BYTES_PER_CELL + 21 * 21 * 24
    check_conversion_size(20, 20, 0.05, 0.025, budget_bytes=need)
    with pytest.raises(ValueError, match="a 40 x 40 grid"):
        check_conversion_size(20, 20, 0.05, 0.025, budget_bytes=need - 1)


def test_a_cell_reaching_past_the_image_is_blocked_without_padding_it():
    """3 x 3 free pixels, 2-pixel cells: a 2 x 2 grid whose last row and column reach past the image."""
    from qlmujoco.map_import import grid_from_pixels

    assert grid_from_pixels(np.zeros((3, 3), bool), 1.0, 2.0, 0.0).tolist() == [[False, True], [True, True]]
    assert grid_from_pixels(np.zeros((4, 4), bool), 1.0, 2.0, 0.0).tolist() == [[False, False], [False, False]]


def test_grid_study_on_a_walled_imported_map_defaults_to_a_free_plot_start(tmp_path, capsys, walled):
    """Issue 26: --plot-start (0, 0, 0) was refused on every walled map though the user never gave it.
    Here the study gets past it to the next check (--out naming a file)."""
    from qlmujoco.studies.grid_study import default_plot_start
    from qlmujoco.map_import import load_any_map

    assert default_plot_start(load_any_map(str(walled), 1.0, [(2, 3), (1, 1)], robot_radius=0.0)).cell == (2, 3)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    line = _error_line(capsys, "grid_study", ["--map", str(walled), "--cell-size", "1", "--targets", "2,3", "1,1",
                                              "--robot-radius", "0", "--out", str(blocker)])
    assert "--plot-start" not in line and "is a file, not a folder" in line
    # A start the user gave that is not free: refused, naming what is allowed.
    line = _error_line(capsys, "grid_study", ["--map", str(walled), "--cell-size", "1", "--targets", "2,3", "1,1",
                                              "--robot-radius", "0", "--plot-start", "0", "0", "0",
                                              "--out", str(tmp_path / "o")])
    assert "--plot-start 0 0 0: not a free cell" in line and "e.g. 2 3 0" in line
    assert not (tmp_path / "o").exists()


def test_default_plot_start_keeps_the_shipped_maps_corner():
    from qlmujoco import load_map
    from qlmujoco.studies.grid_study import default_plot_start

    assert default_plot_start(load_map("lars_map1")).cell == (0, 0)


def test_report_results_naming_a_file(tmp_path, capsys):
    f = tmp_path / "results.txt"
    f.write_text("x")
    line = _error_line(capsys, "report", ["--results", str(f)])
    assert "--results" in line and "is a file, not a folder" in line and f.read_text() == "x"


@pytest.mark.parametrize("start", [(0.5, 0, 0), (0, 0), (True, 0, 0), "000", (0, 0, 0, 0)])
def test_grid_env_reset_refuses_a_start_that_is_not_three_whole_numbers(start):
    from qlmujoco import build_mdp, load_map
    from qlmujoco.env import GridNavEnv

    env = GridNavEnv(build_mdp(load_map("lars_map1")))
    with pytest.raises(ValueError, match=r"options\['start'\] must be \(row, col, heading\), three whole numbers"):
        env.reset(options={"start": start})
    obs, info = env.reset(options={"start": (np.int64(0), 0, 1)})
    assert (info["row"], info["col"], info["heading"]) == (0, 0, 1)


@pytest.mark.parametrize("n_robots", [2.5, True, "2", None])
def test_library_fleet_env_refuses_a_fleet_size_that_is_not_a_whole_number(n_robots):
    pytest.importorskip("pettingzoo")
    from qlmujoco.fleet.env import LibraryFleetEnv

    with pytest.raises(ValueError, match="n_robots must be a whole number"):
        LibraryFleetEnv(n_robots=n_robots)


def test_one_stray_file_is_one_file(tmp_path, capsys):
    from qlmujoco.cli import RunFiles

    (tmp_path / "mine.txt").write_text("x")
    RunFiles.start(tmp_path, ["t"]).finish()
    assert "holds 1 file that no manifest lists" in capsys.readouterr().err
    (tmp_path / "two.txt").write_text("y")
    RunFiles.start(tmp_path, ["t"]).finish()
    assert "holds 2 files that no manifest lists" in capsys.readouterr().err

