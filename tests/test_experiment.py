"""The grid study and the video command end to end, on small budgets: outputs, their values
against an independent re-computation, reruns, late failures, bad output paths and Ctrl-C."""

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path as FilePath

import numpy as np
import pytest

from qlmujoco.studies import grid_study
from qlmujoco.studies.grid_study import main
from qlmujoco import build_mdp, load_map
from qlmujoco.evaluate import all_start_poses
from qlmujoco.planners import plan_ql
from qlmujoco.qlearning import load_table

REPO = FilePath(__file__).resolve().parent.parent
REQUIRED = ("planner", "path_length_m", "path_length_m_sd", "turns", "turns_sd", "turns_after_first_move",
            "planning_time_ms", "success_rate")
SMALL = ["--episodes", "3000", "--repeats", "1"]


def _turns_after_first_move(poses: np.ndarray) -> int:
    """90-degree units between the headings of consecutive forward moves, counted from the poses."""
    moved = np.any(poses[1:, :2] != poses[:-1, :2], axis=1)
    headings = poses[1:, 2][moved]
    steps = np.abs(np.diff(headings)) % 4
    return int(np.sum(np.minimum(steps, 4 - steps)))


def test_lars_map1_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    main(["--seeds", "2", *SMALL, "--out", str(out)], map_name="lars_map1")
    captured = capsys.readouterr()
    printed = captured.out
    for label in ("QL", "Dijkstra", "A*", "BFS", "Optimal", "13.65 ± 1.32"):
        assert label in printed
    for phase in ("preparing the compiled kernels", "kernels ready in", "value iteration", "drawing"):
        assert phase in captured.err
    files = {p.name for p in out.iterdir()}
    assert {"summary.csv", "summary.json", "per_start.csv", "training_curve.png", "paths.png", "tables",
            "manifest.json"} <= files
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    assert sorted(p.name for p in (out / "tables").iterdir()) == ["seed_00.npz", "seed_01.npz"]
    summary = json.loads((out / "summary.json").read_text())
    records = {r["planner"]: r for r in summary["planners"]}
    assert list(records) == ["ql", "dijkstra", "astar", "bfs", "optimal"]
    for r in records.values():
        assert all(k in r for k in REQUIRED)
        assert r["path_length_cells_m"] == pytest.approx(r["path_length_m"] + 0.5)
    for name in ("dijkstra", "astar", "bfs", "optimal"):
        assert records[name]["success_rate"] == 1.0 and records[name]["n_paths"] == 524
    assert records["dijkstra"]["path_length_m"] == records["bfs"]["path_length_m"]
    for name in ("ql", "dijkstra", "astar", "bfs"):
        assert records[name]["cost"] >= records["optimal"]["cost"] - 1e-9

    # QL's figures against a re-computation: plan again from every start with the saved tables,
    # count length and turns from the poses, and compare with summary.json and per_start.csv.
    grid_map = load_map("lars_map1")
    mdp = build_mdp(grid_map, "lars2023")
    lengths, turns, ok = [], [], []
    by_start = {}
    for seed in (0, 1):
        q = load_table(out / "tables" / f"seed_{seed:02d}.npz", mdp).q
        for start in all_start_poses(grid_map):
            path = plan_ql(mdp, q, start, 200)
            ok.append(path.success)
            moved = int(np.count_nonzero(np.any(path.poses[1:, :2] != path.poses[:-1, :2], axis=1)))
            by_start[(str(seed), start.row, start.col, start.heading)] = (path.success, moved * 0.5)
            if path.success:
                lengths.append(moved * 0.5)
                turns.append(_turns_after_first_move(path.poses))
    assert 0 < len(lengths)
    assert records["ql"]["n_paths"] == len(ok) == 2 * 524
    assert records["ql"]["success_rate"] == pytest.approx(np.mean(ok))
    assert records["ql"]["path_length_m"] == pytest.approx(np.mean(lengths))
    assert records["ql"]["path_length_m_sd"] == pytest.approx(np.std(lengths))
    assert records["ql"]["turns_after_first_move"] == pytest.approx(np.mean(turns))
    with open(out / "per_start.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 524 * 4 + 524 * 2
    ql_rows = [r for r in rows if r["planner"] == "ql"]
    for r in ql_rows:
        success, length = by_start[(r["seed"], int(r["row"]), int(r["col"]), int(r["heading"]))]
        assert (r["success"] == "True") == success
        if success:
            assert float(r["length_m"]) == length
    with open(out / "summary.csv") as f:
        assert [r["planner"] for r in csv.DictReader(f)] == list(records)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} - {"manifest.json"}
    assert set(manifest["files"]) == on_disk

    # A rerun with fewer seeds into the same folder leaves only what it made: no seed_01, and a
    # file that no manifest lists is left alone.
    (out / "my_notes.txt").write_text("mine")
    main(["--seeds", "1", *SMALL, "--out", str(out)], map_name="lars_map1")
    assert sorted(p.name for p in (out / "tables").iterdir()) == ["seed_00.npz"]
    assert (out / "my_notes.txt").read_text() == "mine"
    manifest = json.loads((out / "manifest.json").read_text())
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert set(manifest["files"]) == on_disk - {"manifest.json", "my_notes.txt"}
    assert json.loads((out / "summary.json").read_text())["meta"]["seeds"] == [0]


@pytest.mark.parametrize("broken, lost", [("plot_paths", ["paths.png"]),
                                           ("summarize_planners", ["summary.json", "summary.csv"])])
def test_a_late_failure_keeps_every_other_output(tmp_path, monkeypatch, capsys, broken, lost):
    def fail(*args, **kwargs):
        raise RuntimeError("no ink")

    monkeypatch.setattr(grid_study, broken, fail)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main(["--seeds", "1", *SMALL, "--out", str(out)], map_name="lars_map1")
    assert "failed" in str(exc.value.code) and "no ink" in capsys.readouterr().err
    made = {"per_start.csv", "summary.json", "summary.csv", "training_curve.png", "paths.png", "tables/seed_00.npz"}
    for name in made - set(lost):
        assert (out / name).is_file(), name
    listed = set(json.loads((out / "manifest.json").read_text())["files"])
    assert listed == made - set(lost)
    for name in lost:
        assert not (out / name).exists()


@pytest.mark.parametrize("kind", ["file", "below a file", "unwritable"])
def test_a_bad_out_fails_before_any_work(tmp_path, kind, capsys):
    existing = tmp_path / "taken"
    existing.write_text("")
    out = {"file": existing, "below a file": existing / "run", "unwritable": FilePath("/proc/qlmujoco-run")}[kind]
    with pytest.raises(SystemExit) as exc:
        main(["--seeds", "1", "--out", str(out)], map_name="lars_map1")
    assert exc.value.code == 2  # bad input, as argparse's
    err = capsys.readouterr().err
    (message,) = err.strip().splitlines()  # one line, nothing before it: stopped before the first phase
    assert message.startswith("error: --out") and str(out) in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"] and existing.read_text() == ""


def test_grid_study_is_an_entry_point():
    done = subprocess.run([sys.executable, "-m", "experiments.grid_study", "--help"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "--map" in done.stdout and "--schedule" in done.stdout
    done = subprocess.run([sys.executable, "-m", "experiments.grid_study", "--map", "nowhere"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "nowhere" in done.stderr and "Traceback" not in done.stderr


def _interrupt_when(cmd: list[str], cwd: FilePath, marker: str, delay: float = 0.3, timeout: float = 60,
                    group: bool = True):
    """Start ``cmd`` in its own process group, send SIGINT to the group (as a terminal's Ctrl-C
    does; ``group`` False: to the main process alone) once ``marker`` appears on its stderr (plus
    ``delay`` s); return (exit status, stderr)."""
    # SIGINT back to its default in the child: a test runner started in the background by a
    # non-interactive shell inherits SIGINT ignored, and Python keeps an ignored SIGINT ignored.
    proc = subprocess.Popen(cmd, cwd=cwd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    err = bytearray()
    seen = threading.Event()

    def read():
        while chunk := proc.stderr.read1(4096):
            err.extend(chunk)
            if marker.encode() in err:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(timeout), f"{marker!r} never appeared: {err.decode(errors='replace')}"
        time.sleep(delay)
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        status = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    return status, err.decode(errors="replace")


def test_ctrl_c_during_training_keeps_the_finished_tables(tmp_path):
    # 20 long tables: the signal lands inside the compiled training loop of one of them.
    out = tmp_path / "run"
    status, err = _interrupt_when([sys.executable, "-m", "experiments.grid_study", "--map", "lars_map1",
                                   "--seeds", "20", "--episodes", "400000", "--out", str(out)], tmp_path,
                                  "training 20 Q-tables", delay=1.0)
    assert status == 130, err
    assert "Traceback" not in err and "SystemError" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: kept") or last.startswith("interrupted: nothing finished"), last
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False
    mdp = build_mdp(load_map("lars_map1"), "lars2023")
    for rel in manifest["files"]:
        assert rel.startswith("tables/")
        load_table(out / rel, mdp)  # every file it kept is whole
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_ctrl_c_while_simulating_keeps_the_grid_results(tmp_path):
    # To the main process only: worker processes that are still starting up print their own
    # KeyboardInterrupt tracebacks when the whole group gets the signal (qlmujoco.batch starts
    # them; cli.sigint_ignored around the pool's start is the fix, the batch module's to make).
    out = tmp_path / "run"
    status, err = _interrupt_when([sys.executable, "-m", "experiments.lars_map1", "--seeds", "1", *SMALL,
                                   "--simulate", "--starts", "20", "--jobs", "2", "--out", str(out)], tmp_path,
                                  "simulating", delay=1.0, group=False)
    assert status == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted: kept ")
    manifest = json.loads((out / "manifest.json").read_text())
    # The grid results, and the store of finished simulations (for --resume) if any finished.
    grid = ["tables/seed_00.npz", "per_start.csv", "summary.json", "summary.csv"]
    assert manifest["files"][:4] == grid and set(manifest["files"][4:]) <= {"sim_runs.jsonl"}
    assert not (out / "sim_per_start.csv").exists()


def test_ctrl_c_while_rendering_writes_no_video(tmp_path):
    out = tmp_path / "clip.mp4"
    status, err = _interrupt_when([sys.executable, "-m", "experiments.render_video", "--planner", "bfs",
                                   "--out", str(out)], tmp_path, "rendering and encoding")
    assert status == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted: nothing written")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == [], f"left behind: {left}; stderr: {err}"  # no video, no temporary


@pytest.mark.parametrize("out, why", [(".", "is a folder"), ("clip.avi", "--out clip.avi: the video is an MP4; give a path ending in .mp4"),
                                      ("/proc/clip.mp4", "cannot write"), ("taken/clip.mp4", "is a file")])
def test_render_video_checks_out_before_any_work(tmp_path, monkeypatch, capsys, out, why):
    from qlmujoco.studies import render_video

    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("")
    assert render_video.main(["--planner", "bfs", "--out", out if out != "." else str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert why in err and "kernels" not in err


@pytest.mark.parametrize("backend, why", [("glx", "needs a display"), ("nonsense", "not a backend")])
def test_render_video_checks_the_renderer_first(tmp_path, backend, why):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    done = subprocess.run([sys.executable, "-m", "experiments.render_video", "--out", str(tmp_path / "v.mp4")],
                          cwd=tmp_path, env={**env, "MUJOCO_GL": backend, "PYTHONPATH": str(REPO)},
                          capture_output=True, text=True, timeout=60)
    assert done.returncode in (1, 2) and why in done.stderr, done.stderr
    assert "Traceback" not in done.stderr and "kernels" not in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_bad_cached_table_is_retrained(tmp_path, capsys):
    from qlmujoco.studies.render_video import q_table

    mdp = build_mdp(load_map("lars_map1"), "lars2023")
    cache = tmp_path / "lars_map1_ql_seed0.npz"
    for garbage in (b"", b"not a zip file at all", b"PK\x03\x04 truncated"):
        cache.write_bytes(garbage)
        q = q_table(mdp, 0, cache_dir=tmp_path)
        assert "retraining: the cached table" in capsys.readouterr().err
        np.testing.assert_array_equal(load_table(cache, mdp).q, q)  # replaced by a good table
    q_table(mdp, 0, cache_dir=tmp_path)
    assert "loaded the Q-table" in capsys.readouterr().err


def test_printed_table_puts_each_published_column_beside_ours():
    from qlmujoco.report import format_table

    def record(planner, length):
        return {"planner": planner, "path_length_m": length, "path_length_m_sd": 1.0,
                "path_length_cells_m": length + 0.5, "turns": 7.0, "turns_sd": 1.0,
                "turns_after_first_move": 6.0, "turns_after_first_move_sd": 1.0,
                "planning_time_ms": 0.01, "planning_time_ms_sd": 0.001, "success_rate": 1.0}

    text = format_table([record("ql", 13.0), record("dijkstra", 13.69)], "lars_map1", {"ql": "QL", "dijkstra": "Dijkstra"})
    head, _, ql, dijkstra = text.splitlines()
    columns = [c.strip() for c in head.replace("|", "  ").split("  ") if c.strip()]
    assert columns.index("pub. Length") == columns.index("as pub.") + 1
    assert columns.index("pub. Turns") == columns.index("Turns>1st") + 1
    assert columns.index("pub. Time") == columns.index("Time (ms)") + 1
    # QL is counted by moves as published; the baselines by cells including the start (+0.5 m).
    assert ql.split()[1:7] == ["13.00", "±", "1.00", "13.00", "±", "1.00"]
    assert dijkstra.split()[1:10] == ["13.69", "±", "1.00", "14.19", "±", "1.00", "14.19", "±", "1.15"]


def test_paths_figure_splits_the_tour_into_legs_at_each_new_target(tmp_path):
    from qlmujoco import Pose
    from qlmujoco.planners import DISPLAY_NAMES, planners_for
    from qlmujoco.report import _legs, plot_paths

    grid_map = load_map("lars_map1")
    path = planners_for(build_mdp(grid_map, "lars2023"))["dijkstra"](Pose(0, 0, 0))
    legs, order = _legs(path, grid_map)
    cells = path.cells()
    # The order is that of the first entries into target cells, counted here from the cells.
    targets = [tuple(t) for t in grid_map.targets]
    first = sorted((cells.index(t), k + 1) for k, t in enumerate(targets))
    assert order == [k for _, k in first]
    # Legs end on the targets in that order and join up into the whole tour.
    assert [tuple(leg[-1].astype(int)) for leg in legs] == [targets[k - 1] for k in order]
    joined = [tuple(c) for c in legs[0].astype(int)] + [tuple(c) for leg in legs[1:] for c in leg[1:].astype(int)]
    assert joined == cells
    plot_paths(tmp_path / "paths.png", grid_map, {"dijkstra": path}, DISPLAY_NAMES)
    assert (tmp_path / "paths.png").stat().st_size > 10_000


def _tiny_summary() -> dict:
    def record(planner, length, success=1.0):
        return {"planner": planner, "path_length_m": length, "path_length_m_sd": 0.5,
                "path_length_cells_m": length + 0.5, "turns": 3.0, "turns_sd": 1.0,
                "turns_after_first_move": 2.0, "turns_after_first_move_sd": 1.0, "planning_time_ms": 0.01,
                "planning_time_ms_sd": 0.001, "success_rate": success, "cost_gap": 1.5, "cost_gap_pct": 2.5,
                "share_optimal": 0.5}

    meta = {"map": "tiny", "cell_size": 0.5, "seeds": [0, 1, 2], "start_poses": 12, "schedule": "lars2023",
            "config": {"gamma": 0.99, "episodes": 1000}, "forward_cost": 1.0, "turn_cost": 5.55,
            "training_time_s": {"mean": 0.1, "sd": 0.01}, "kernel_preparation_s": 0.4,
            "discounted_optimum_gap": {"cost_gap": 0.2, "cost_gap_pct": 0.3},
            "ql_not_converged_at_checks": {"0": [[500, 0]], "1": [[500, 7], [900, 0]], "2": [[500, 3], [900, 2]]}}
    return {"meta": meta, "planners": [record("ql", 5.0, 2 / 3), record("optimal", 5.5)]}


def test_update_readme_fills_only_the_marked_blocks(tmp_path):
    from qlmujoco.studies.update_readme import main as update

    (tmp_path / "results" / "tiny").mkdir(parents=True)
    (tmp_path / "results" / "tiny" / "summary.json").write_text(json.dumps(_tiny_summary()))
    readme = tmp_path / "README.md"
    readme.write_text("# Title\nkept\n<!-- generated:table:tiny -->\nstale\n<!-- /generated -->\nIn ours, "
                      "<!-- generated:convergence:tiny -->\nold\n<!-- /generated -->\nend\n")
    args = ["--readme", str(readme), "--results", str(tmp_path / "results")]
    assert update(args + ["--check"]) == 1
    assert update(args) == 0
    text = readme.read_text()
    assert text.startswith("# Title\nkept\n<!-- generated:table:tiny -->\n```\nPath") and text.endswith("end\n")
    assert "stale" not in text and "old" not in text
    assert "QL          5.00 ± 0.50" in text and "66.67" in text  # ours, and the success rate in %
    assert "optimal on 50.0 % of paths" in text and "0.10 ± 0.01 s per table" in text
    # Hand count of the checks above: seed 0 converged at the first check; seeds 1 and 2 forced
    # 7 and 3 starts there, for 1 and 2 checks.
    assert ("1 of the 3 seeds have every start state converged at the first check (episode 500); the other 2 "
            "force starts from 3 to 7 states for 1 to 2 checks.") in text
    assert update(args + ["--check"]) == 0  # filled: up to date, and a second fill changes nothing
    readme.write_text("<!-- generated:table:missing -->\n<!-- /generated -->\n")
    assert update(args) == 2


def test_run_files_remove_only_what_the_previous_manifest_lists_and_only_once_replaced(tmp_path):
    from qlmujoco.cli import LOCK, MANIFEST, OutputError, RunFiles

    def on_disk():  # the lock file of a live run aside (a completed run removes it)
        return sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != LOCK)

    out = tmp_path / "run"
    first = RunFiles.start(out, ["first"])
    for rel in ("a.csv", "tables/t1.npz", "store.jsonl"):
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(rel)
        first.add(out / rel)
    (out / "late.txt").write_text("written without add")
    first.finish()
    assert json.loads((out / MANIFEST).read_text())["files"] == ["a.csv", "tables/t1.npz", "store.jsonl", "late.txt"]
    outside = tmp_path / "outside.txt"
    outside.write_text("not the run's")
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["files"].append("../outside.txt")
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / "mine.txt").write_text("no manifest lists me")

    # A new run deletes nothing when it starts: the first run's files stay until replaced.
    second = RunFiles.start(out, ["second"], keep=["store.jsonl"])
    assert on_disk() == sorted([MANIFEST, "a.csv", "late.txt", "mine.txt", "store.jsonl", "tables/t1.npz"])
    assert second.files == ["store.jsonl"]  # what a resumed run builds on is this run's
    assert second.superseded == ["a.csv", "tables/t1.npz", "late.txt"]
    (out / "a.csv").write_text("second")
    second.add(out / "a.csv")
    listed = json.loads((out / MANIFEST).read_text())
    assert (listed["files"], listed["superseded"], listed["complete"]) == (
        ["store.jsonl", "a.csv"], ["tables/t1.npz", "late.txt"], False)
    assert "2 files of the previous run stay" in second.describe()
    # Interrupted here: a third run supersedes the second's files and the first's leftovers alike.
    third = RunFiles.start(out, ["third"])
    assert sorted(third.superseded) == ["a.csv", "late.txt", "store.jsonl", "tables/t1.npz"]
    (out / "late.txt").write_text("rewritten without add")  # picked up by sync as this run's
    third.finish()
    assert on_disk() == sorted([MANIFEST, "late.txt", "mine.txt"])  # the rest went once the run completed
    assert not (out / LOCK).exists()
    assert not (out / "tables").exists()  # folders left empty go too
    assert outside.exists()  # never anything outside the folder
    assert json.loads((out / MANIFEST).read_text())["files"] == ["late.txt"]

    (out / MANIFEST).write_text("{not json")
    with pytest.raises(OutputError, match="manifest"):
        RunFiles.start(out)
