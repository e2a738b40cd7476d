"""What every command-line entry point shares: it says what it is doing, keeps finished work.

* `say` and `phase`: one line on stderr when a phase starts and how long it took, so no phase
  longer than a couple of seconds passes in silence (counted work gets a tqdm bar instead).
* `warm_up_kernels`: compile (or load from numba's disk cache) every compiled kernel on a tiny
  map first, announced with where the cache lives, so that the timings that follow leave out
  compilation.
* `RunFiles`: the output folder of one run. Its rule: **a run's folder holds what that run made,
  listed in its ``manifest.json``**. The files the previous run's manifest lists (nothing else)
  stay until the new run replaces them or completes, and each file is recorded as it is written,
  so even an interrupted or crashed run leaves a manifest of what it finished, and no finished
  file is deleted before there is something to replace it. Files that no manifest lists (written
  by hand, or by a version without manifests) are left alone and reported.
* `interruptible`: Ctrl-C (SIGINT) prints one line saying what was kept and exits with status
  130, instead of a traceback (or numba's ``SystemError: CPUDispatcher(...) returned a result
  with an exception set`` when the signal lands inside a compiled kernel).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shlex
import signal
import sys
import threading
import time
from pathlib import Path as FilePath
from typing import IO, Callable, Iterator, NoReturn, Sequence

try:
    import fcntl
except ImportError:  # not POSIX: folders are not locked
    fcntl = None

INTERRUPTED_STATUS = 130
"""Exit status after SIGINT (128 + 2, the shell's convention)."""
BAD_INPUT_STATUS = 2
"""Exit status of a command refused for bad input before any work (argparse's)."""
MANIFEST = "manifest.json"
LOCK = ".qlmujoco-run.lock"
"""The lock file of an output folder: a run holds an exclusive `fcntl.flock` on it for its life
(`claim_folder`), and writes its pid and command into it for the run it refuses."""


class OneLineParser(argparse.ArgumentParser):
    """The parser of every command: bad arguments give one line on stderr and exit status 2 (no
    usage block above it, no traceback). A value such as ``-1,3`` (a cell with a negative row) is
    an argument, not an unknown option, so that the option's own check names what is allowed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-\d+(,|e)")  # argparse's, and -1,3 / -1e3

    def error(self, message: str):
        head, _, rest = message.partition(": ")
        if head.startswith("argument ") and rest.startswith(head[len("argument "):].split("/")[0] + " "):
            message = rest  # "argument --jobs: --jobs must be ..." says the option once
        self.exit(BAD_INPUT_STATUS, f"{self.prog}: error: {message} (--help lists the options)\n")


def say(message: str) -> None:
    """Print ``message`` to stderr at once (progress goes to stderr, results to stdout)."""
    print(message, file=sys.stderr, flush=True)


def count_of(n: int, noun: str) -> str:
    """``1 file``, ``2 files``: ``n`` and ``noun``, plural (an ``s`` added) unless ``n`` is 1."""
    return f"{n:,} {noun}{'' if n == 1 else 's'}"


def refuse(message: str) -> NoReturn:
    """Stop a command on bad input found before any work: one line ``error: <message>`` on
    stderr and exit status 2, as argparse does for a bad option."""
    say(f"error: {message}")
    raise SystemExit(BAD_INPUT_STATUS)


@contextlib.contextmanager
def phase(what: str) -> Iterator[None]:
    """Announce ``what`` on stderr, run the block, then say how long it took."""
    say(f"{what} ...")
    t0 = time.perf_counter()
    yield
    say(f"  done in {time.perf_counter() - t0:.1f} s")


# ----------------------------------------------------------------------------------------------
# Compiled kernels


def kernel_cache_dir() -> str:
    """Where numba keeps the compiled kernels on disk: ``qlmujoco.kernel_cache_dir()`` where the
    package sets one, else numba's ``config.CACHE_DIR`` (``NUMBA_CACHE_DIR``), else numba's
    default, ``__pycache__`` beside each module."""
    import numba

    import qlmujoco

    if hasattr(qlmujoco, "kernel_cache_dir"):
        return str(qlmujoco.kernel_cache_dir())
    if numba.config.CACHE_DIR:
        return str(numba.config.CACHE_DIR)
    return str(FilePath(__file__).resolve().parent / "__pycache__") + " (numba's default: beside each module)"


def _kernels_compiled() -> bool | None:
    """Whether the kernel cache already holds compiled kernels; None when the package cannot tell."""
    import qlmujoco

    return qlmujoco.kernel_cache_is_warm() if hasattr(qlmujoco, "kernel_cache_is_warm") else None


_COMPILED_AT_START = _kernels_compiled()
"""The cache's state when this module was first imported, before the command ran any kernel (a
command compiles one, loading its map, before `warm_up_kernels` gets to say so)."""


WARM_UP_MAP = "1..\n.#.\n..2"
"""The tiny map the kernels are compiled on (3 x 3, two targets)."""


def warm_up_kernels() -> float:
    """Run every compiled kernel once on `WARM_UP_MAP`: training with a convergence check and
    each planner (the exact optimum included). The first run compiles them (about 30 s on a
    2-core machine; numba keeps them on disk), later runs only load them.

    Returns the seconds it took.
    """
    from .grid import parse_map
    from .mdp import build_mdp
    from .path import Pose
    from .planners import planners_for
    from .qlearning import QLearningConfig, train

    compiled = _COMPILED_AT_START
    if compiled is None:
        say(f"preparing the compiled kernels: compiled on the first run (about half a minute), then loaded from "
            f"the cache in {kernel_cache_dir()} ...")
    elif compiled:
        say(f"preparing the compiled kernels: loading them from the cache in {kernel_cache_dir()} ...")
    else:
        say(f"preparing the compiled kernels: compiling them, a one-off for this version of the source "
            f"(about half a minute on 2 cores); they are cached in {kernel_cache_dir()} ...")
    t0 = time.perf_counter()
    mdp = build_mdp(parse_map(WARM_UP_MAP, name="warm_up"), "lars2023")
    result = train(mdp, QLearningConfig.preset("lars2023", episodes=20, check_every=10), seed=0)
    for plan in planners_for(mdp, result.q, 50).values():
        plan(Pose(0, 1, 0))
    seconds = time.perf_counter() - t0
    say(f"  kernels ready in {seconds:.1f} s")
    return seconds


# ----------------------------------------------------------------------------------------------
# Ctrl-C


def is_interrupt(exc: BaseException) -> bool:
    """True for a KeyboardInterrupt, also when it surfaced as the ``SystemError`` numba raises
    when SIGINT arrives inside a compiled call (the KeyboardInterrupt is then its context)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


@contextlib.contextmanager
def interruptible(kept: Callable[[], str]) -> Iterator[None]:
    """On Ctrl-C inside the block: stop the worker pools (`store.stop_pools`), print
    ``interrupted: <kept()>`` on stderr and exit with status 130, without a traceback. ``kept``
    says what is on disk. From the first SIGINT on, later ones are ignored (`_first_sigint`)."""
    previous = _set_sigint(_first_sigint)
    try:
        yield
    except BaseException as exc:
        if not is_interrupt(exc):
            _set_sigint(previous)
            raise
        # SIGINT stays ignored through the cleanup and the exit: a second Ctrl-C must not cut the
        # cleanup short, nor turn the exit status 130 into death by SIGINT.
        _set_sigint(signal.SIG_IGN)
        from .store import stop_pools

        stop_pools()  # the workers go first: their jobs are lost anyway, and they must not outlive us
        _close_progress_bars()
        say(f"interrupted: {kept()}")
        _set_sigint(_grace(previous, time.monotonic() + SIGINT_GRACE_S))
        _ignore_sigint_at_exit()
        raise SystemExit(INTERRUPTED_STATUS) from None
    _set_sigint(previous)


SIGINT_GRACE_S = 3.0
"""After an interrupted command has said what it kept: how long further SIGINTs stay ignored, s
(the interpreter's exit; later, in a caller that went on, Ctrl-C works as before)."""


def _ignore_sigint_at_exit() -> None:
    """Ignore SIGINT once the interpreter starts its exit (an `atexit` hook, registered once):
    Python resets its own handlers to the default on finalisation, where one more SIGINT would
    kill the process and turn status 130 into death by the signal."""
    global _EXIT_HOOK
    if not _EXIT_HOOK:
        import atexit

        atexit.register(lambda: _set_sigint(signal.SIG_IGN))
        _EXIT_HOOK = True


_EXIT_HOOK = False


def _grace(previous, until: float):
    """A SIGINT handler that ignores the signal until ``until`` (`time.monotonic`), then acts as
    ``previous`` did (a KeyboardInterrupt for Python's default)."""

    def handler(signum, frame):
        if time.monotonic() < until or previous == signal.SIG_IGN:
            return
        if callable(previous):
            return previous(signum, frame)
        raise KeyboardInterrupt

    return handler if previous is not None else None


def _first_sigint(signum, frame) -> None:
    """The SIGINT handler inside `interruptible`: the first Ctrl-C raises KeyboardInterrupt, and
    every later one is ignored (an impatient user, or `timeout` forwarding to a process group),
    so that the cleanup it starts runs to its end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _set_sigint(handler):
    """Install ``handler`` for SIGINT and return the previous one; None (nothing done) outside
    the main thread, where Python cannot set handlers."""
    if handler is None or threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, handler)


def _close_progress_bars() -> None:
    """Close every open tqdm bar, so that its last redraw comes before the interrupt line, not
    after it (as it would when its finaliser runs at exit)."""
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT inside the block, then restore the handler. Worker processes started inside
    it (fork or spawn) inherit the ignored signal, so a terminal's Ctrl-C, which reaches every
    process of the group, is handled by the parent alone (which stops the workers) instead of
    printing a traceback from each worker."""
    previous = _set_sigint(signal.SIG_IGN)
    try:
        yield
    finally:
        _set_sigint(previous)


# ----------------------------------------------------------------------------------------------
# Output folders


class OutputError(ValueError):
    """An output path cannot be used; the message names it and says why."""


def check_output_dir(out: FilePath, option: str = "--out") -> FilePath:
    """Make sure ``out`` is (or can become) a writable folder, before any work is done.

    Raises:
        OutputError: ``out`` is an existing file, cannot be created, or cannot be written to.
    """
    out = FilePath(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot write there ({exc.strerror or exc})") from None
    return out


_HELD: dict[str, IO] = {}
"""The folders this process holds, by resolved path: their open lock files."""


def claim_folder(out: FilePath, command: Sequence[str], option: str = "--out") -> None:
    """Make this process the one run writing into the folder ``out``: an exclusive, non-blocking
    `fcntl.flock` on ``out/`` `LOCK`, held until `release_folder` or the process ends (the kernel
    drops it then, however the process ended: no stale lock). A folder this process already holds
    is claimed again (a run that an exception ended in the same process, e.g. in a test).

    Raises:
        OutputError: another process holds the folder; the message names its pid and command.
    """
    key = str(FilePath(out).resolve())
    path = FilePath(out) / LOCK
    f = _HELD.get(key)
    while f is None and fcntl is not None:
        f = open(path, "a+", encoding="utf-8")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "a process that has not yet written its pid"
            f.close()
            raise OutputError(f"{option} {out}: another run is writing into it ({holder}); wait for it to end, "
                              f"or choose another {option}") from None
        try:  # the file locked is still the folder's (not one a finishing run removed meanwhile)
            same = os.fstat(f.fileno()).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            _HELD[key] = f
        else:
            f.close()
            f = None
    if f is not None:
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}, started {time.strftime('%Y-%m-%d %H:%M:%S')}: {shlex.join(command)}\n")
        f.flush()


def release_folder(out: FilePath) -> None:
    """Let other runs into ``out`` (`claim_folder`) and remove the lock file, so that a completed
    run's folder holds what its manifest lists; nothing when this process does not hold it."""
    f = _HELD.pop(str(FilePath(out).resolve()), None)
    if f is not None:
        with contextlib.suppress(FileNotFoundError):
            (FilePath(out) / LOCK).unlink()  # while still locked: a waiting claim sees a new file
        f.close()  # closing the file drops the lock


class RunFiles:
    """The files one run writes into its output folder, listed in ``<out>/manifest.json``.

    Use `start`; pass every written file to `add` (the manifest is rewritten each time, so an
    interrupted run lists what it finished); call `finish` at the end. Files that appear in the
    folder during the run without `add` are picked up by `sync` (called by `finish` and
    `describe`): the rule is "what was not there when the run started is this run's".

    Nothing finished is deleted before the new run has something to replace it with: the files of
    earlier runs (what the previous manifest lists) stay, listed as ``superseded`` in the new
    manifest, until this run writes a file of the same name or completes (`finish` removes the
    rest). So an interrupted run leaves its own finished files beside the previous run's, each
    listed as what it is, and the next run removes both.
    """

    def __init__(self, out: FilePath, command: list[str]):
        self.out = FilePath(out)
        self.files: list[str] = []
        self.superseded: list[str] = []
        self.command = command
        self.complete = False
        self.started = time.strftime("%Y-%m-%dT%H:%M:%S")
        self.started_at = time.time()
        self.strays: set[str] = set()

    @classmethod
    def start(cls, out: FilePath, command: list[str] | None = None, *, keep: Sequence[str] = (),
              option: str = "--out") -> "RunFiles":
        """Check ``out`` (`check_output_dir`), read what the previous run's manifest lists (those
        files become `superseded`, except the files named in ``keep``, paths relative to ``out``,
        e.g. a store a resumed run builds on: they become this run's), and write this run's
        manifest.

        Raises:
            OutputError: ``out`` is not a usable folder, or its manifest cannot be read.
        """
        out = check_output_dir(out, option)
        command = list(sys.argv if command is None else command)
        claim_folder(out, command, option)  # before anything in the folder is read or touched
        kept = [k for k in keep if (out / k).is_file()]
        superseded = [f for f in previous_run_files(out) if f not in kept]
        if superseded:
            say(f"the previous run's {count_of(len(superseded), 'file')} in {out}/ stay until this run replaces them; "
                "those it does not write again are removed when it completes")
        listed = set(kept) | set(superseded) | {MANIFEST, LOCK}
        strays = [p for p in out.rglob("*") if p.is_file() and p.relative_to(out).as_posix() not in listed]
        if strays:
            say(f"note: {out}/ holds {count_of(len(strays), 'file')} that no manifest lists (e.g. "
                f"{strays[0].relative_to(out)}); left as they are")
        run = cls(out, command)
        run.strays = {p.relative_to(out).as_posix() for p in strays}
        run.files = list(kept)
        run.superseded = superseded
        run._write()
        return run

    def _rel(self, path: str | os.PathLike) -> str:
        return FilePath(path).resolve().relative_to(self.out.resolve()).as_posix()

    def add(self, path: str | os.PathLike) -> FilePath:
        """Record ``path`` (a file just written inside the folder) and update the manifest."""
        rel = self._rel(path)
        if rel in self.superseded:
            self.superseded.remove(rel)
        if rel not in self.files:
            self.files.append(rel)
        self._write()
        return FilePath(path)

    def sync(self) -> None:
        """Record every file in the folder that was not there when the run started, or that an
        earlier run left and this one rewrote (written by code that did not call `add`)."""
        for p in sorted(self.out.rglob("*")):
            rel = p.relative_to(self.out).as_posix()
            if not p.is_file() or rel in (MANIFEST, LOCK) or rel in self.strays or rel in self.files or ".tmp" in p.name:
                continue
            if rel in self.superseded:
                if p.stat().st_mtime < self.started_at:
                    continue
                self.superseded.remove(rel)
            self.files.append(rel)
        self._write()

    def finish(self) -> None:
        """Mark the run complete (after `sync`) and remove the earlier runs' files it did not replace."""
        self.complete = True
        self.sync()
        _remove_files(self.out, self.superseded)
        self.superseded = []
        self._write()
        release_folder(self.out)

    def describe(self) -> str:
        """One line on what the folder holds, e.g. for the interrupt message (after `sync`)."""
        self.sync()
        earlier = (f"; {count_of(len(self.superseded), 'file')} of the previous run "
                   f"{'stays' if len(self.superseded) == 1 else 'stay'} until a run completes"
                   if self.superseded else "")
        if not self.files:
            return f"nothing finished yet; {self.out}/{MANIFEST} lists no files of this run{earlier}"
        return (f"kept {len(self.files)} finished {'file' if len(self.files) == 1 else 'files'} in {self.out}/ ({', '.join(self.files[:4])}"
                f"{', ...' if len(self.files) > 4 else ''}), listed in {MANIFEST}{earlier}")

    def _write(self) -> None:
        from .files import write_text

        data = {"command": self.command, "started": self.started, "complete": self.complete,
                "files": self.files, "superseded": self.superseded}
        write_text(self.out / MANIFEST, json.dumps(data, indent=2) + "\n")


def previous_run_files(out: FilePath) -> list[str]:
    """The files inside ``out`` that its manifest lists (this run's and those it superseded) and
    that are still there; none without a manifest.

    Raises:
        OutputError: the manifest exists but is not a manifest.
    """
    manifest = FilePath(out) / MANIFEST
    if not manifest.exists():
        return []
    try:
        data = json.loads(manifest.read_text(encoding="utf-8"))
        files = data["files"] + data.get("superseded", [])
        assert isinstance(files, list) and all(isinstance(f, str) for f in files)
    except (ValueError, KeyError, TypeError, AssertionError, UnicodeDecodeError):
        raise OutputError(f"{manifest}: not a qlmujoco run manifest; remove it or choose another --out") from None
    root = FilePath(out).resolve()
    inside = []
    for rel in dict.fromkeys(files):
        path = (root / rel).resolve()
        if root in path.parents and path.is_file():  # never anything outside the folder
            inside.append(path.relative_to(root).as_posix())
    return inside


def _remove_files(out: FilePath, files: Sequence[str]) -> int:
    """Delete ``files`` (relative to ``out``, only inside it) and the folders they leave empty."""
    root = FilePath(out).resolve()
    removed = 0
    for rel in files:
        path = (root / rel).resolve()
        if root not in path.parents or not path.is_file():
            continue
        path.unlink()
        removed += 1
        parent = path.parent
        while parent != root and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent
    return removed
