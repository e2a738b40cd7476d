"""Ctrl-C as a terminal sends it: SIGINT to every process of the foreground group (the pool's
workers too), once, or twice 0.3 s apart (an impatient user, or `timeout` forwarding to a group).
The study must exit 130 within seconds, keep what finished, and leave no process of its group
alive (issue 26: library_multiagent still running 60 s after one SIGINT; scaling_study and
speed_study alive for good after two, the main process in wait and the workers on a pipe)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import qlmujoco

ENV = {**os.environ, "PYTHONPATH": str(Path(qlmujoco.__file__).resolve().parents[1])}

SCRIPT = '''
import sys, time
from pathlib import Path
from qlmujoco import store
from qlmujoco.cli import RunFiles, interruptible


def job(t):
    if t >= 2:
        time.sleep(120)  # a long job: the workers are busy in it when the signal comes
    return {"t": t}


if __name__ == "__main__":
    out = Path(sys.argv[1])
    files = RunFiles.start(out, ["pool-test"])
    with interruptible(files.describe):
        store.compute([f"k{i}" for i in range(6)], list(range(6)), job, out / "s.jsonl", jobs=2, quiet=True,
                      progress=lambda done, total: print(f"finished {done}", file=sys.stderr, flush=True))
'''


def group_alive(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid``, from /proc."""
    alive = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":  # fields: state, ppid, pgrp, ...
                alive.append(int(entry))
    return alive


def interrupt_group(argv, wait_for: str, signals: int, tmp_path, start_timeout=240.0):
    """Start ``argv`` in its own session; when ``wait_for`` is on its stderr, SIGINT the whole group
    ``signals`` times 0.3 s apart. Returns (exit status, seconds to exit, stderr, live processes left)."""
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path, env=ENV,
                            start_new_session=True)
    err, seen = [], threading.Event()

    def read():
        for line in iter(proc.stderr.readline, b""):
            err.append(line.decode(errors="replace"))
            if wait_for in err[-1]:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert seen.wait(start_timeout), "".join(err)
        deadline = time.monotonic() + start_timeout
        while len(group_alive(proc.pid)) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)  # the pool's workers (2) beside the main process
        assert len(group_alive(proc.pid)) >= 3, "the pool's workers were not running"
        time.sleep(1.0)  # inside their jobs
        t0 = time.monotonic()
        for i in range(signals):
            if i:
                time.sleep(0.3)
            os.killpg(proc.pid, signal.SIGINT)
        status = proc.wait(timeout=30)
        seconds = time.monotonic() - t0
        deadline = time.monotonic() + 5
        while group_alive(proc.pid) and time.monotonic() < deadline:  # orphans exiting after the parent
            time.sleep(0.1)
        left = group_alive(proc.pid)
    finally:
        if proc.poll() is None or group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    reader.join(5)
    return status, seconds, "".join(err), left


@pytest.mark.parametrize("signals", [1, 2])
def test_a_pool_interrupted_through_its_group_exits_130_at_once_and_keeps_what_finished(tmp_path, signals):
    (tmp_path / "pool_job.py").write_text(SCRIPT)
    out = tmp_path / "out"
    status, seconds, err, left = interrupt_group([sys.executable, str(tmp_path / "pool_job.py"), str(out)],
                                                 "finished 2", signals, tmp_path)
    assert status == 130, err
    assert seconds < 10 and left == [], (seconds, left)
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("interrupted: kept 1 finished file")
    assert sorted(json.loads(line)["key"] for line in (out / "s.jsonl").read_text().splitlines()) == ["k0", "k1"]


def test_scaling_study_interrupted_twice_through_its_group_exits_130_with_its_instances_kept(tmp_path):
    out = tmp_path / "out"
    status, seconds, err, left = interrupt_group(
        [sys.executable, "-m", "qlmujoco", "scaling_study", "--sizes", "8", "--targets", "3", "--many", "20",
         "--seeds", "2", "--max-episodes", "100000", "--jobs", "2", "--out", str(out)],
        "instances (largest first)", 2, tmp_path)
    assert status == 130, err
    assert seconds < 15 and left == [], (seconds, left)
    assert "Traceback" not in err and "interrupted: " in err.strip().splitlines()[-1]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False and not (out / "summary.json").exists()
    for line in (out / "instances.jsonl").read_text().splitlines() if (out / "instances.jsonl").exists() else []:
        assert json.loads(line)["digest"]  # whatever finished is whole


def test_after_an_interrupt_in_process_ctrl_c_works_again_once_the_grace_has_passed(monkeypatch, capsys):
    """A caller that goes on after the SystemExit (a notebook) gets Ctrl-C back: ignored for
    SIGINT_GRACE_S (the interpreter's exit in a command), then a KeyboardInterrupt again."""
    from qlmujoco import cli

    monkeypatch.setattr(cli, "SIGINT_GRACE_S", 0.3)
    before = signal.getsignal(signal.SIGINT)
    try:
        with pytest.raises(SystemExit) as exc:
            with cli.interruptible(lambda: "nothing"):
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1)  # the handler raises here
        assert exc.value.code == 130 and "interrupted: nothing" in capsys.readouterr().err
        os.kill(os.getpid(), signal.SIGINT)  # within the grace: ignored
        time.sleep(0.05)
        time.sleep(0.4)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    finally:
        signal.signal(signal.SIGINT, before)
