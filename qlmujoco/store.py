"""Records that outlive a run: an append-only store checked line by line, and the backends that
compute the missing records (this process, a process pool, a Ray cluster).

Every study that runs many independent jobs (simulations, fleet evaluations, training sweeps)
builds on `compute`: each job has a key that hashes all of its inputs, a picklable task and a
top-level function that turns the task into one record (a JSON object). `compute` returns the
records in the order of the keys, taking those already in the store (with ``resume``) and running
the others on the chosen backend, appending each to the store as soon as it finishes. So an
interrupted study loses nothing that finished, and the results do not depend on the number of
workers or the order in which they finished.

Store format: one JSON object per line, written by one process and flushed after each line. Each
record carries ``key`` and ``digest``, the SHA-256 of its other content (`record_digest`). On
reading (`read_store`), a line is used only if it is complete (ends in a newline), is a JSON
object, has every required field, and its digest matches its content; any other line is reported
in one message naming the file and the first bad lines, and its record is computed again (the bad
lines are dropped from the file then, so the message comes once). A record edited by hand, a value
turned into NaN, a truncated or garbage line: none is ever used.

Nothing finished is lost to a new run: without ``resume`` no stored record is reused, but the
store is appended to, not emptied, so an interrupted run leaves the previous run's records beside
its own (a key hashes every input, so either is correct for its key). A study that completes calls
`keep_only` with its own keys, so that its store then holds exactly its records.

Ray: `backend_session` connects before any work is done (a study enters it before it touches its
output folder), and an address where no Ray cluster answers is an error within seconds
(`check_ray_address`), not a hang.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import closing, contextmanager
from pathlib import Path as FilePath
from typing import Any, Callable, Iterator, Mapping, Sequence

BACKENDS = ("process", "ray")
RAY_CONNECT_TIMEOUT_S = 30.0
"""How long `backend_session` waits for a Ray cluster at ``--address`` to accept a driver, s."""


class StoreError(ValueError):
    """A store cannot be used (the message names the file)."""


class BackendError(RuntimeError):
    """A backend cannot be used: no Ray, or no cluster at the address (the message says what to do)."""


# ----------------------------------------------------------------------------------------------
# Records and the store


def record_digest(record: Mapping) -> str:
    """SHA-256 (hex) of ``record`` without its ``digest`` field, as canonical JSON (keys sorted;
    NaN and infinities written as JSON's ``NaN``/``Infinity`` extensions, as `json` does)."""
    content = {k: v for k, v in record.items() if k != "digest"}
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def seal(record: Mapping) -> dict:
    """``record`` with its ``digest`` set."""
    out = {k: v for k, v in record.items() if k != "digest"}
    out["digest"] = record_digest(out)
    return out


def check_record(record: Any, required: Sequence[str] = ()) -> str | None:
    """Why ``record`` (a parsed line) cannot be used, or None when it can."""
    if not isinstance(record, dict):
        return f"not a JSON object but a {type(record).__name__}"
    if not isinstance(record.get("key"), str):
        return "no key"
    if "digest" not in record:
        return "no digest"
    missing = [f for f in required if f not in record]
    if missing:
        return f"missing {', '.join(missing[:3])}{', ...' if len(missing) > 3 else ''}"
    if record["digest"] != record_digest(record):
        return "its content does not match its digest (edited or damaged)"
    return None


def read_store(path: str | os.PathLike, required: Sequence[str] = (), *,
               report: Callable[[str], None] | None = None) -> dict[str, dict]:
    """The usable records of the store at ``path``, by key (a missing file: none).

    Lines that cannot be used (`check_record`; an incomplete last line, invalid JSON) are left
    out; ``report`` (default: a line on stderr) gets one message naming the file, how many lines
    were left out and why for the first three, unless every line was usable.
    """
    path = FilePath(path)
    out: dict[str, dict] = {}
    if not path.exists():
        return out
    if not path.is_file():
        raise StoreError(f"{path}: is not a file")
    bad: list[str] = []
    with open(path, "rb") as f:
        for number, line in enumerate(f, 1):
            if not line.endswith(b"\n"):
                bad.append(f"line {number}: cut off (the run was stopped while writing it)")
                break
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except ValueError:
                bad.append(f"line {number}: not valid JSON")
                continue
            why = check_record(record, required)
            if why:
                bad.append(f"line {number}: {why}")
            else:
                out[record["key"]] = record
    if bad:
        (report or _say)(f"{path}: {len(bad)} stored line{'s' if len(bad) > 1 else ''} cannot be used and "
                         f"{'are' if len(bad) > 1 else 'is'} left out; a record this run needs that is not "
                         f"intact elsewhere in the store is computed again "
                         f"({'; '.join(bad[:3])}{'; ...' if len(bad) > 3 else ''})")
    return out


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _trim_incomplete_line(path: FilePath) -> None:
    with open(path, "rb+") as f:
        data = f.read()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            f.truncate(end)


def load_store(path: str | os.PathLike, required: Sequence[str] = ()) -> dict[str, dict]:
    """`read_store`, and the lines it could not use dropped from the file (rewritten atomically),
    so that the next read reports nothing."""
    bad: list[str] = []
    records = read_store(path, required, report=lambda message: (bad.append(message), _say(message)))
    if bad:
        _rewrite(FilePath(path), records.values())
    return records


def keep_only(path: str | os.PathLike, keys: Sequence[str]) -> None:
    """Rewrite the store (atomically) to hold one record per key of ``keys``, in that order: what a
    study that completed made, and nothing of earlier runs.

    This is a study's check at completion: a run never reports complete what its store does not
    hold (another process that rewrote the store under it, a disk that lost lines).

    Raises:
        StoreError: a key has no intact record in the store; the store is then left as it is.
    """
    records = read_store(path, report=lambda message: None)
    wanted = list(dict.fromkeys(keys))
    missing = [k for k in wanted if k not in records]
    if missing:
        raise StoreError(f"{path}: holds {len(wanted) - len(missing)} of this run's {len(wanted)} records, so the "
                         "run is not complete (did another process write into it?); the same command with "
                         "--resume computes the missing ones")
    _rewrite(FilePath(path), [records[k] for k in wanted])


def _rewrite(path: FilePath, records) -> None:
    from .files import write_text

    write_text(path, "".join(json.dumps(r) + "\n" for r in records))


@contextmanager
def open_store(path: str | os.PathLike) -> Iterator[Callable[[Mapping], dict]]:
    """Yield ``save(record) -> record``, which appends the record with its digest to the store,
    flushes it, and returns it as `read_store` would give it back.

    The store is never emptied (see the module docstring); a trailing incomplete line is trimmed
    first, so that the next record starts on a line of its own.
    """
    path = FilePath(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        _trim_incomplete_line(path)
    with open(path, "a", encoding="utf-8") as f:
        def save(record: Mapping) -> dict:
            line = json.dumps(seal(record))
            f.write(line + "\n")
            f.flush()
            return json.loads(line)  # as a later read gives it back: lists, not tuples

        yield save


# ----------------------------------------------------------------------------------------------
# Backends


def check_jobs(jobs: int | None) -> int:
    """``jobs``, or every core when None; at least 1."""
    jobs = jobs or os.cpu_count() or 1
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    return jobs


def check_backend(backend: str, address: str | None = None) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {list(BACKENDS)}")
    if address and backend != "ray":
        raise ValueError("--address needs --backend ray")


def _ray():
    try:
        import ray
    except ImportError:
        raise BackendError('--backend ray needs Ray: pip install -e ".[ray]"') from None
    return ray


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Make sure a Ray cluster accepts a driver at ``address`` (``HOST:PORT``), within ``timeout_s``.

    First a plain TCP connection (a refused or unreachable port fails at once), then a Ray driver
    in a child process: ``ray.init`` itself waits minutes on a port where no Ray head answers.

    Raises:
        BackendError: the address is malformed, or nothing there accepts a Ray driver in time.
    """
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendError(f"--address {address!r}: expected HOST:PORT of a Ray head node (e.g. 10.0.0.1:6379)")
    advice = "start one with `ray start --head` there, or leave out --address for a local Ray"
    try:
        socket.create_connection((host, int(port)), timeout=min(5.0, timeout_s)).close()
    except OSError as exc:
        raise BackendError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); "
                           f"{advice}") from None
    probe = "import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); ray.shutdown()"
    try:
        done = subprocess.run([sys.executable, "-c", probe, address], capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BackendError(f"--address {address}: something listens there, but no Ray cluster accepted a driver "
                           f"within {timeout_s:g} s; {advice}") from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise BackendError(f"--address {address}: Ray could not connect ({last}); {advice}")


@contextmanager
def backend_session(backend: str, jobs: int | None = None, address: str | None = None):
    """Hold the backend for the block: for Ray, join the cluster at ``address`` (checked first,
    `check_ray_address`) or start a local instance with ``jobs`` CPUs (default 2) and no
    dashboard, and shut down what it started on exit. A no-op for the process pool.

    Raises:
        ValueError: an unknown backend, or an address without Ray.
        BackendError: Ray is not installed, or no cluster answers at ``address``.
    """
    check_backend(backend, address)
    if backend != "ray":
        yield
        return
    ray = _ray()
    started = not ray.is_initialized()
    if started:
        if address:
            check_ray_address(address)
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=2 if jobs is None else check_jobs(jobs), include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


_LIVE_POOLS: set = set()
"""The worker pools of `pool_map` running in this process now (`stop_pools` ends them)."""
POOL_STOP_TIMEOUT_S = 5.0
"""How long `stop_pools` waits for a terminated worker before it kills it, s."""


def pool_map(fn: Callable, tasks: Sequence, jobs: int | None) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(tasks[index]))`` as jobs finish, on ``jobs`` worker processes (1, or a
    single task: in this process). ``fn`` must be a module-level function (workers are spawned).

    The workers ignore SIGINT (a terminal's Ctrl-C reaches every process of its group): the
    parent alone handles it, and any exception or Ctrl-C in the parent, or closing the generator
    early, terminates the workers at once (`stop_pools`) instead of waiting for their jobs.
    """
    jobs = check_jobs(jobs)
    if jobs == 1 or len(tasks) <= 1:
        for i, t in enumerate(tasks):
            yield i, fn(t)
        return
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    from .cli import sigint_ignored

    pool = ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=mp.get_context("spawn"))
    _LIVE_POOLS.add(pool)
    try:
        with sigint_ignored():  # the workers start here and inherit it: Ctrl-C reaches the parent alone
            futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        for fut in as_completed(futures):
            try:
                result = fut.result()
            except BrokenProcessPool as exc:
                raise RuntimeError(f"a worker process died ({exc}); the jobs that finished before were "
                                   "kept") from exc
            yield futures[fut], result
    except BaseException:  # Ctrl-C, an error, or the consumer stopped early (GeneratorExit)
        _stop_pool(pool)
        raise
    _LIVE_POOLS.discard(pool)
    pool.shutdown(wait=True)


def stop_pools() -> None:
    """Terminate the workers of every pool `pool_map` runs in this process, and wait for them
    (`POOL_STOP_TIMEOUT_S`, then kill): what Ctrl-C does (`qlmujoco.cli.interruptible`), so that
    no worker outlives its study, however many SIGINTs arrive meanwhile (ignored here)."""
    for pool in list(_LIVE_POOLS):
        _stop_pool(pool)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    from .cli import sigint_ignored

    _LIVE_POOLS.discard(pool)
    with sigint_ignored():
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for p in processes:
            if p.is_alive():
                p.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        deadline = time.monotonic() + POOL_STOP_TIMEOUT_S
        for p in processes:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)


def _ray_map(fn: Callable, tasks: Sequence, jobs: int | None, address: str | None):
    with backend_session("ray", jobs, address):
        ray = _ray()
        remote = ray.remote(fn)
        refs = {remote.remote(t): i for i, t in enumerate(tasks)}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield refs[ref], ray.get(ref)


def map_tasks(fn: Callable, tasks: Sequence, backend: str = "process", jobs: int | None = None,
              address: str | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(tasks[index]))`` as jobs finish, on ``backend`` (inside a
    `backend_session` the Ray connection is reused)."""
    check_backend(backend, address)
    if not tasks:
        return (x for x in ())  # a generator, so that callers may close() it
    if backend == "ray":
        return _ray_map(fn, tasks, jobs, address)
    return pool_map(fn, tasks, jobs)


# ----------------------------------------------------------------------------------------------


def compute(keys: Sequence[str], tasks: Sequence, fn: Callable[[Any], Mapping], store: str | os.PathLike, *,
            resume: bool = False, required: Sequence[str] = (), backend: str = "process", jobs: int | None = None,
            address: str | None = None, progress: Callable[[int, int], None] | None = None,
            what: str = "records", quiet: bool = False, reuse: Sequence[Mapping] = ()) -> list[dict]:
    """One record per key, in order: ``fn(tasks[i])`` with ``"key": keys[i]`` added, taken from
    ``store`` when ``resume`` finds it there intact, else computed on ``backend`` and appended
    (without ``resume`` everything is computed; the store keeps earlier records until `keep_only`).

    Args:
        keys: a key per task, hashing every input of its record; equal keys are computed once.
        fn: a module-level function from a task to a JSON-serialisable mapping.
        required: fields a stored record must have to be used (besides ``key`` and ``digest``).
        progress: called as ``progress(finished, total)`` with the number of jobs to run, before
            the first and after each one.
        what: what a record is, for the resume message (``"runs"``).
        quiet: no resume message on stderr.
        reuse: records this study already has (from an earlier call in the same run): used as they
            are, with or without ``resume``.
    """
    if len(keys) != len(tasks):
        raise ValueError(f"{len(keys)} keys for {len(tasks)} tasks")
    done = load_store(store, required) if resume else {}
    done.update((r["key"], dict(r)) for r in reuse)
    todo: dict[str, int] = {}
    for i, k in enumerate(keys):
        if k not in done:
            todo.setdefault(k, i)
    if resume and not quiet:
        _say(f"resume: {len(set(keys)) - len(todo)} {what} on disk in {store}, {len(todo)} to compute")
    order = list(todo.values())
    with open_store(store) as save:
        if progress:
            progress(0, len(order))
        with closing(map_tasks(fn, [tasks[i] for i in order], backend, jobs, address)) as results:
            for n, (j, result) in enumerate(results, 1):  # an exception here stops the workers (closing)
                key = keys[order[j]]
                done[key] = save({**result, "key": key})
                if progress:
                    progress(n, len(order))
    return [done[k] for k in keys]
