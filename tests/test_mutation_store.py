"""The run store (qlmujoco.store): a record whose key was edited is never used, and a resumed
`compute` recomputes a record that lacks a required field (issue 26, the mutation run)."""

import json

from qlmujoco.store import compute, open_store, read_store, record_digest


def cube(task):
    """A job: module-level, so that spawned workers could run it."""
    return {"x": task, "cube": task ** 3}


def counted(tmp_path, keys, tasks, **kw):
    """Records of ``compute`` and the number of jobs it ran (from its progress calls)."""
    totals = []
    records = compute(keys, tasks, cube, tmp_path / "s.jsonl", progress=lambda done, total: totals.append(total),
                      quiet=True, **kw)
    return records, totals[0]


def test_a_record_whose_key_was_edited_is_not_used(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    counted(tmp_path, ["k2", "k3"], [2, 3], jobs=1)
    # By hand: the record of task 2 relabelled as the record of task 5 (its digest left as it was).
    lines = path.read_text().splitlines()
    first = json.loads(lines[0])
    assert first["key"] == "k2"
    first["key"] = "k5"
    path.write_text(json.dumps(first) + "\n" + lines[1] + "\n")
    assert set(read_store(path)) == {"k3"}
    assert "line 1: its content does not match its digest" in capsys.readouterr().err
    records, ran = counted(tmp_path, ["k5", "k3"], [5, 3], resume=True, jobs=1)
    assert ran == 1  # task 5 computed, task 3 taken from the store
    assert [r["cube"] for r in records] == [125, 27] and records[0]["key"] == "k5"


def test_the_digest_covers_the_key():
    record = {"key": "a", "x": 1}
    assert record_digest(record) != record_digest({"key": "b", "x": 1})
    assert record_digest(record) == record_digest({**record, "digest": "anything"})


def test_resume_recomputes_a_record_that_lacks_a_required_field(tmp_path):
    path = tmp_path / "s.jsonl"
    with open_store(path) as save:  # intact records (digest right), one without "cube"
        save({"key": "k2", "x": 2})
        save({"key": "k3", "x": 3, "cube": 27})
    assert set(read_store(path)) == {"k2", "k3"}  # both intact: only the requirement can refuse k2
    records, ran = counted(tmp_path, ["k2", "k3"], [2, 3], resume=True, required=("cube",), jobs=1)
    assert ran == 1 and [r["cube"] for r in records] == [8, 27]
