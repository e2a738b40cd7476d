"""Saved fleet tables: a round trip, and every kind of bad file refused by the arrival check's
command in one line naming the file and what is wrong, exit 2, before any check runs."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import certificate, table, train
from qlmujoco.fleet.layout import parse_library

DATA = Path(__file__).parent / "data"
SMALL = DATA / "fleet_small.txt"
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    lib = parse_library(SMALL.read_text(encoding="utf-8"))
    result = train.train_plain(lib, 20, train.TrainConfig(), seed=3)
    path = table.save_fleet_table(result, tmp_path_factory.mktemp("tables") / "good.npz")
    return lib, result, path


def test_a_saved_table_loads_back_bit_for_bit_with_its_provenance(saved):
    lib, result, path = saved
    q, meta = table.load_fleet_q(path, lib)
    np.testing.assert_array_equal(q, result.q)
    assert meta["seed"] == 3 and meta["method"] == result.method and meta["library_hash"] == lib.content_hash


def _bad_files(tmp: Path, good: Path, lib) -> dict[str, tuple[Path, str]]:
    """name: (file, what the error must say)."""
    q, meta = table.load_fleet_q(good, lib)
    out = {}
    raw = good.read_bytes()
    (tmp / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    out["truncated"] = (tmp / "truncated.npz", "truncated or damaged .npz archive")
    (tmp / "empty.npz").write_bytes(b"")
    out["empty"] = (tmp / "empty.npz", "empty file (0 bytes)")
    np.save(tmp / "bare.npy", q)
    out["npy"] = (tmp / "bare.npy", "a bare .npy array")
    with open(tmp / "pickled.npz", "wb") as f:
        pickle.dump({"q": q}, f)
    out["pickle"] = (tmp / "pickled.npz", "a pickled Python object")
    np.savez(tmp / "object.npz", q=np.array([{"a": 1}], dtype=object), metadata=np.array(json.dumps(meta)))
    out["object entry"] = (tmp / "object.npz", "pickled Python objects, which are never loaded")
    np.savez(tmp / "list_meta.npz", q=q, metadata=np.array(json.dumps([1, 2])))
    out["list metadata"] = (tmp / "list_meta.npz", "metadata is a JSON list, not an object")
    np.savez(tmp / "no_meta.npz", q=q)
    out["no metadata"] = (tmp / "no_meta.npz", "archive without metadata")
    np.savez(tmp / "bad_json.npz", q=q, metadata=np.array("{not json"))
    out["bad json"] = (tmp / "bad_json.npz", "metadata is not JSON")
    np.savez(tmp / "other_lib.npz", q=q, metadata=np.array(json.dumps({**meta, "library_hash": "0" * 64})))
    out["other library"] = (tmp / "other_lib.npz", "trained on another library")
    np.savez(tmp / "shape.npz", q=q[:-1], metadata=np.array(json.dumps(meta)))
    out["shape"] = (tmp / "shape.npz", f"table of shape {(q.shape[0] - 1, q.shape[1])}")
    nan = q.copy()
    nan[5, 2] = np.nan
    np.savez(tmp / "nan.npz", q=nan, metadata=np.array(json.dumps(meta)))
    out["nan"] = (tmp / "nan.npz", "table with 1 non-finite values")
    (tmp / "text.npz").write_text("hello\n")
    out["text"] = (tmp / "text.npz", "not a .npz archive")
    out["missing"] = (tmp / "nosuch.npz", "no such file")
    out["folder"] = (tmp, "a folder, not a file")
    return out


CASES = ["truncated", "empty", "npy", "pickle", "object entry", "list metadata", "no metadata", "bad json",
         "other library", "shape", "nan", "text", "missing", "folder"]


@pytest.mark.parametrize("case", CASES)
def test_the_arrival_check_command_refuses_a_bad_table_in_one_line(saved, tmp_path, capsys, case):
    lib, _, good = saved
    path, says = _bad_files(tmp_path, good, lib)[case]
    with pytest.raises(ValueError, match="^" + str(path).replace("\\", "\\\\").replace(".", r"\.") + ": "):
        table.load_fleet_q(path, lib)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        certificate.main([str(good), str(path), "--library", str(SMALL)])  # the good one first: nothing checked
    assert exit_.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and f"{path}: " in err[0] and says in err[0], err
    assert captured.out == ""  # refused before any check printed a row


def test_the_arrival_check_command_checks_good_tables(saved, capsys):
    lib, result, good = saved
    assert certificate.main([str(good), "--library", str(SMALL)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    single = certificate.single_robot_check(lib, result.q).not_arriving()
    pairs = certificate.encounter_check(lib, result.q).not_arriving()
    assert len(out) == 2 and out[1].split()[1:4] == [str(single["to_bay"]), str(single["carry"]), str(single["return"])]
    assert out[1].split()[5] == f"{pairs:,}"


def test_a_bad_library_is_one_line_too(saved, tmp_path, capsys):
    _, _, good = saved
    with pytest.raises(SystemExit) as exit_:
        certificate.main([str(good), "--library", str(tmp_path / "nosuch.txt")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --library: ")
