"""Saving and loading a trained fleet Q-table (``.npz``: the table and its provenance as JSON).

Below both the trainer (`train`, which saves) and the arrival check's command (`certificate`,
which loads): neither needs the other for a file. Loading refuses, with one sentence naming the
file, anything that is not a table this library's trainer wrote: a missing, empty, truncated or
non-zip file, a bare ``.npy`` array, a pickled object, an archive without ``q`` or ``metadata``,
metadata that is not a JSON object, a table trained on another library, of the wrong shape or
with non-finite values.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path as FilePath

import numpy as np

from ..files import atomic_output
from .codes import N_ACTIONS
from .layout import Library
from .rules import n_states

ZIP_MAGIC = b"PK\x03\x04"
"""The first bytes of a zip archive, hence of every ``.npz`` file (an empty archive aside)."""


def save_fleet_table(result, path: str | os.PathLike) -> FilePath:
    """Write ``result`` (a `train.TrainedFleet`)'s table and its provenance to ``path`` (``.npz``),
    atomically."""
    meta = {"method": result.method, "seed": result.seed, "library_hash": result.library_hash,
            "config": {"alpha": result.config.alpha, "gamma": result.config.gamma,
                       "rewards": result.config.rewards.to_dict(), "episode_scale": result.config.episode_scale},
            "levels": [r.summary() for r in result.levels], "transfers": [list(t) for t in result.transfers]}
    path = FilePath(path)
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, q=result.q, metadata=np.array(json.dumps(meta)))
    return path


def _what_is_wrong(path: FilePath) -> str | None:
    """Why ``path`` cannot be a saved table, judged from the file itself before numpy reads it;
    None when it looks like a zip archive."""
    if not path.exists():
        return "no such file"
    if path.is_dir():
        return "a folder, not a file"
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not head:
        return "empty file (0 bytes)"
    if head.startswith(b"\x93NUMPY"):
        return "a bare .npy array, not the .npz archive the study saves (tables/seed_NN.npz)"
    if head[:1] == b"\x80":
        return "a pickled Python object; fleet tables are .npz archives and pickles are never loaded"
    if not head.startswith(ZIP_MAGIC):
        return "not a .npz archive (it does not start as a zip file)"
    return None


def _read(path: FilePath) -> tuple[np.ndarray, object]:
    """(q, parsed metadata) of an archive; ValueError with the reason."""
    try:
        with np.load(path, allow_pickle=False) as data:
            names = set(data.files)
            missing = [k for k in ("q", "metadata") if k not in names]
            if missing:
                raise ValueError(f"archive without {' and '.join(missing)} (it holds {sorted(names) or 'nothing'})")
            q = np.array(data["q"])
            raw = data["metadata"]
            if raw.dtype.kind not in "US" or raw.shape != ():
                raise ValueError(f"metadata is a {raw.dtype} array of shape {raw.shape}, not one JSON string")
            meta = json.loads(str(raw))
    except zipfile.BadZipFile:
        raise ValueError("truncated or damaged .npz archive") from None
    except (EOFError, OSError) as exc:
        raise ValueError(f"truncated or damaged .npz archive ({type(exc).__name__})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"metadata is not JSON ({exc.msg} at character {exc.pos})") from None
    except ValueError as exc:
        msg = str(exc)
        if "pickle" in msg:
            msg = "an entry holds pickled Python objects, which are never loaded"
        raise ValueError(msg) from None
    return q, meta


def load_fleet_q(path: str | os.PathLike, library: Library) -> tuple[np.ndarray, dict]:
    """The table saved by `save_fleet_table` and its metadata.

    Raises:
        ValueError: ``"<path>: <what is wrong>"`` (module doc), one line.
    """
    path = FilePath(path)
    problem = _what_is_wrong(path)
    if problem is not None:
        raise ValueError(f"{path}: {problem}")
    try:
        q, meta = _read(path)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: metadata is a JSON {type(meta).__name__}, not an object with the table's provenance")
    if meta.get("library_hash") != library.content_hash:
        raise ValueError(f"{path}: trained on another library (hash {str(meta.get('library_hash'))[:12]},"
                         f" this one {library.content_hash[:12]})")
    if q.dtype.kind not in "fiu":
        raise ValueError(f"{path}: table of dtype {q.dtype}, not numbers")
    q = q.astype(np.float64)
    if q.shape != (n_states(library), N_ACTIONS):
        raise ValueError(f"{path}: table of shape {q.shape}, this library needs {(n_states(library), N_ACTIONS)}")
    if not np.isfinite(q).all():
        raise ValueError(f"{path}: table with {int((~np.isfinite(q)).sum())} non-finite values")
    return q, meta
