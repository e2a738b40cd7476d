"""A run owns its output folder: a second run into it is refused in one line naming the first
run's pid and command, exit 2, before it touches anything; and a run never reports complete what
its store does not hold (issue 26: two scaling studies into one --out both said complete with 14
records where the store held 3)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import qlmujoco
from qlmujoco import store
from qlmujoco.cli import LOCK, MANIFEST, RunFiles

# Child processes import this checkout's package (the tests run from a temporary folder).
ENV = {**os.environ, "PYTHONPATH": str(Path(qlmujoco.__file__).resolve().parents[1])}

HOLD = ("import sys; from pathlib import Path; from qlmujoco.cli import RunFiles; "
        "RunFiles.start(Path(sys.argv[1]), ['holder-study', '--out', sys.argv[1]]); "
        "print('held', flush=True); sys.stdin.read()")


def _holder(out: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True, env=ENV)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_process_into_a_held_folder_is_refused_in_one_line_before_any_work(tmp_path):
    out = tmp_path / "out"
    holder = _holder(out)
    try:
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        second = subprocess.run([sys.executable, "-m", "qlmujoco", "scaling_study", "--quick", "--jobs", "1",
                                 "--out", str(out)], capture_output=True, text=True, timeout=120, env=ENV)
        assert second.returncode == 2
        lines = second.stderr.splitlines()
        assert len(lines) == 1, second.stderr
        assert f"pid {holder.pid}" in lines[0] and "holder-study --out" in lines[0] and str(out) in lines[0]
        # Nothing in the folder was touched: the holder's manifest and lock are as they were.
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    finally:
        holder.communicate("", timeout=30)
    # The holder has ended (however it ends, the kernel drops its lock): the folder is free again.
    run = RunFiles.start(out, ["next"])
    assert json.loads((out / MANIFEST).read_text())["command"] == ["next"]
    run.finish()


def test_the_lock_is_held_for_the_run_and_released_when_it_completes(tmp_path):
    out = tmp_path / "out"
    run = RunFiles.start(out, ["first"])
    (out / "a.txt").write_text("a")
    run.add(out / "a.txt")
    # Another process is refused while the run lives ...
    probe = subprocess.run([sys.executable, "-c", HOLD, str(out)], capture_output=True, text=True, timeout=60,
                           input="", env=ENV)
    assert probe.returncode != 0 and "another run is writing into it" in probe.stderr
    assert f"pid {os.getpid()}" in probe.stderr and "first" in probe.stderr
    run.finish()
    # ... and let in once it completed; the lock file is never listed, removed or called a stray.
    assert LOCK not in json.loads((out / MANIFEST).read_text())["files"]
    holder = _holder(out)
    holder.communicate("", timeout=30)
    assert holder.returncode == 0 and (out / LOCK).exists() and (out / "a.txt").exists()
    # The lock is the process's, and dies with it: the holder never finished, yet the folder is free.
    RunFiles.start(out, ["after"]).finish()
    assert not (out / LOCK).exists()


def test_the_same_process_may_claim_its_own_folder_again(tmp_path):
    RunFiles.start(tmp_path, ["crashed"])  # a run an exception ended, never finished
    RunFiles.start(tmp_path, ["again"]).finish()


def test_keep_only_refuses_to_call_complete_a_store_that_lost_records(tmp_path):
    path = tmp_path / "s.jsonl"
    with store.open_store(path) as save:
        save({"key": "k1", "y": 1})
        save({"key": "k3", "y": 9})
    before = path.read_bytes()
    with pytest.raises(store.StoreError, match=r"holds 2 of this run's 3 records.*--resume"):
        store.keep_only(path, ["k1", "k2", "k3"])
    assert path.read_bytes() == before  # left as it is
    store.keep_only(path, ["k3", "k1"])
    assert [json.loads(line)["key"] for line in path.read_text().splitlines()] == ["k3", "k1"]


def test_a_study_whose_store_lost_records_exits_1_in_one_line_and_is_not_complete(tmp_path, capsys):
    import argparse

    from qlmujoco.studies.common import study_run

    args = argparse.Namespace(out=tmp_path, resume=False, backend="process", jobs=1, address=None)
    with pytest.raises(SystemExit) as exc:
        with study_run(args, ["s.jsonl"]) as files:
            with store.open_store(tmp_path / "s.jsonl") as save:
                save({"key": "k1"})
            store.keep_only(tmp_path / "s.jsonl", ["k1", "k2"])
            files.finish()
    assert str(exc.value).startswith("error: ") and "holds 1 of this run's 2 records" in str(exc.value)
    assert json.loads((tmp_path / MANIFEST).read_text())["complete"] is False
