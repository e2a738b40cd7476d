"""The record store: a record is used only when it is intact, and a bad Ray address fails fast."""

import json
import math
import time

import pytest

from qlmujoco import store
from qlmujoco.store import BackendError, check_ray_address, compute, read_store, record_digest


def square(task):
    """A job: module-level, so spawned workers can run it."""
    return {"x": task, "y": task * task, "half": task / 2, "nan": math.nan}


def run(tmp_path, tasks, **kw):
    counts = []
    records = compute([f"k{t}" for t in tasks], tasks, square, tmp_path / "s.jsonl",
                      progress=lambda done, total: counts.append(total), quiet=True, **kw)
    return records, counts[0]


def rewrite_line(path, number, edit):
    lines = path.read_text().splitlines(keepends=True)
    lines[number - 1] = edit(lines[number - 1])
    path.write_text("".join(lines))


def test_records_come_back_in_order_whatever_the_workers(tmp_path):
    one, n = run(tmp_path, [3, 1, 2, 1], jobs=1)
    assert n == 3  # the repeated key is computed once
    assert [r["y"] for r in one] == [9, 1, 4, 1] and [r["key"] for r in one] == ["k3", "k1", "k2", "k1"]
    two, _ = run(tmp_path, [3, 1, 2, 1], jobs=2)
    assert json.dumps(one) == json.dumps(two)  # NaN included
    assert all(r["digest"] == record_digest(r) for r in one)


def test_resume_recomputes_exactly_the_records_that_are_not_intact(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    fresh, _ = run(tmp_path, list(range(8)), jobs=1)  # one worker: line i is task i - 1
    # Five kinds of damage, one record each: a changed value, a value turned into NaN, a line that
    # is not an object, a record with only its key, and garbage; then a line cut off mid-write.
    rewrite_line(path, 1, lambda s: s.replace('"y": 0', '"y": 4584'))
    rewrite_line(path, 2, lambda s: s.replace('"y": 1', '"y": NaN'))
    rewrite_line(path, 3, lambda s: "[1, 2, 3]\n")
    rewrite_line(path, 4, lambda s: '{"key": "k3"}\n')
    rewrite_line(path, 5, lambda s: "}{ garbage\n")
    with open(path, "a") as f:
        f.write('{"key": "k9", "y": 8')
    resumed, recomputed = run(tmp_path, list(range(8)), resume=True)
    assert recomputed == 5
    assert json.dumps(resumed) == json.dumps(fresh)
    err = capsys.readouterr().err
    assert f"{path}: 6 stored lines cannot be used and are left out; a record this run needs that is not intact " in err
    assert "line 1: its content does not match its digest" in err and "line 2: its content does not match" in err
    assert "line 3: not a JSON object but a list" in err
    # Every line of the store is intact again, and resuming now computes nothing.
    assert len(read_store(path)) == 8
    _, again = run(tmp_path, list(range(8)), resume=True)
    assert again == 0


def test_garbage_lines_beside_intact_records_are_reported_without_promising_work(tmp_path, capsys):
    """Issue 26: garbage lines said "will be computed again", then the resume said "0 to compute"."""
    path = tmp_path / "s.jsonl"
    run(tmp_path, [1, 2])
    with open(path, "a") as f:
        f.write("}{ garbage\nmore garbage\n")
    capsys.readouterr()
    _, recomputed = run(tmp_path, [1, 2], resume=True)
    err = capsys.readouterr().err
    assert recomputed == 0
    assert "2 stored lines cannot be used and are left out" in err and "will be computed again" not in err


def test_a_record_missing_a_required_field_is_not_used(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    run(tmp_path, [1, 2])
    assert set(read_store(path, required=("x", "y"))) == {"k1", "k2"}
    assert set(read_store(path, required=("x", "z"))) == set()
    assert "missing z" in capsys.readouterr().err


def test_a_directory_is_not_a_store(tmp_path):
    with pytest.raises(store.StoreError, match="is not a file"):
        read_store(tmp_path)


def test_no_ray_cluster_at_an_address_is_an_error_within_seconds():
    t0 = time.perf_counter()
    with pytest.raises(BackendError, match=r"--address 127.0.0.1:1: no Ray cluster answers there"):
        check_ray_address("127.0.0.1:1")
    assert time.perf_counter() - t0 < 10  # a refused port fails at once, not after Ray's minutes of retries
    for bad in ("127.0.0.1", ":6379", "host:port"):
        with pytest.raises(BackendError, match="expected HOST:PORT"):
            check_ray_address(bad)


def test_a_bad_ray_address_leaves_the_previous_results_alone(tmp_path, capsys):
    pytest.importorskip("ray")
    from qlmujoco.studies import energy_study

    out = tmp_path / "energy"
    out.mkdir()
    (out / "summary.json").write_text('{"complete": "previous run"}')
    (out / "manifest.json").write_text(json.dumps({"command": [], "started": "", "complete": True,
                                                   "files": ["summary.json"]}))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(SystemExit) as exc:
        energy_study.main(["--maps", "lars_map1", "--starts", "1", "--backend", "ray", "--address", "127.0.0.1:1",
                           "--out", str(out)])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith(
        "error: --address 127.0.0.1:1: no Ray cluster answers there")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_new_run_without_resume_recomputes_but_loses_nothing_until_it_completes(tmp_path):
    path = tmp_path / "s.jsonl"
    first, _ = run(tmp_path, [1, 2, 3], jobs=1)
    # A second study, not resumed, over other keys, stopped after its first job.
    with pytest.raises(KeyboardInterrupt):
        compute(["k7", "k8"], [7, 8], square, path, jobs=1, quiet=True,
                progress=lambda done, total: (_ for _ in ()).throw(KeyboardInterrupt) if done == 1 else None)
    kept = read_store(path)
    assert set(kept) == {"k1", "k2", "k3", "k7"}  # the first study's records are still there
    # Without resume nothing stored is reused: all of them are computed again...
    again, computed = run(tmp_path, [1, 2, 3], jobs=1)
    assert computed == 3 and json.dumps(again) == json.dumps(first)
    # ... and a study that completed keeps exactly its own records, in its order.
    store.keep_only(path, [r["key"] for r in again][::-1])
    assert [json.loads(line)["key"] for line in path.read_text().splitlines()] == ["k3", "k2", "k1"]


def test_records_made_earlier_in_the_same_study_are_reused_without_resume(tmp_path):
    first, _ = run(tmp_path, [1, 2], jobs=1)
    counts = []
    both = compute(["k1", "k2", "k5"], [1, 2, 5], square, tmp_path / "s.jsonl", reuse=first, quiet=True,
                   progress=lambda done, total: counts.append(total))
    assert counts[0] == 1 and [r["y"] for r in both] == [1, 4, 25]


def test_bad_lines_are_reported_once_and_dropped(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    run(tmp_path, [1, 2], jobs=1)
    with open(path, "a") as f:
        f.write("garbage\n")
    run(tmp_path, [1, 2], resume=True)
    assert capsys.readouterr().err.count("cannot be used") == 1
    run(tmp_path, [1, 2], resume=True)
    assert "cannot be used" not in capsys.readouterr().err
