"""What a run leaves behind: resolved config, append-only event log, summary, best genomes
and checkpoints. A run directory holds exactly one run: a fresh run refuses a directory that
already holds something, and only a resume may continue one.

A run directory has one writer: the process that holds the OS lock (``fcntl.flock``) on its
``.lock`` file, for the run's whole life (:class:`DirLock`). The kernel drops the lock when its
holder dies however it dies, so a killed run never blocks its resume; a second writer while
the holder lives is refused in one line naming the holder's pid and host, before it touches
anything. A campaign directory is locked the same way.

Checkpoints are written atomically (temporary file, fsync, rename) with a SHA-256 of their
content; the previous one is kept, so a torn or corrupted newest checkpoint falls back to the
one before it (its event-log offset comes with it).

The event log is JSON Lines with sorted keys, written by orjson: a cheap job's master work
is a few hundred microseconds, and the standard encoder took 36 us of it per event. JSON
has no NaN or infinity; the log holds none (a task's steps are finite by its contract,
``evo check``), and orjson would write one as null.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import pickle
import re
import shutil
import socket
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import orjson
from evo_iupg.common.core.errors import BadInput, RunFailed

SUMMARY = "summary.json"
CONFIG = "config.json"
EVENTS = "events.jsonl"
BEST = "best.json"
CHECKPOINT = "checkpoint.pkl"
PREVIOUS_CHECKPOINT = "checkpoint.prev.pkl"
WORKERS_LOG = "workers.log"  # the embedded workers' stderr
LOCK = ".lock"  # the OS lock of the directory's one writer (pid and host inside); not data
CHECKPOINT_SCHEMA = 2
_MAGIC = b"evo-iupg checkpoint\n"


def path_safe(text: str) -> str:
    """``text`` as a file name: what a task name like ``pkg.mod:Class`` holds that a shell or
    another file system would trip on becomes ``_``."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).lstrip(".") or "_"


def atomic_write_json(path: Path, data: Any) -> None:
    """Write via a temporary file and rename, so a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2, sort_keys=True, default=json_default)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


#: how an evaluation event's line reads in the log, for counting them while a run goes on
EVALUATION_MARK = b'"type":"evaluation"'
_EVENT_LINE = orjson.OPT_SORT_KEYS | orjson.OPT_NON_STR_KEYS | orjson.OPT_APPEND_NEWLINE


def json_default(value: Any) -> Any:
    """What the run directory's JSON files make of numpy values, tuples and sets."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, set | tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def holds_something(path: Path) -> bool:
    """Whether the directory ``path`` holds anything but its lock file."""
    return any(entry.name != LOCK for entry in path.iterdir())


def _usable_directory(path: Path, resume: bool) -> DirLock:
    """``path`` as a run directory, locked for this process, or BadInput naming what is wrong
    with it (RunDirBusy: another process writes it). The lock is taken before anything in the
    directory is looked at for a fresh run or changed for a resume."""
    if resume:
        if not (path / CONFIG).is_file():
            raise BadInput(f"--resume {path}: not a run directory (no {CONFIG})")
        return DirLock.acquire(path, "run directory", create=False)
    lock = DirLock.acquire(path, "run directory")
    if holds_something(path):
        lock.release()
        raise BadInput(
            f"--out {path}: already holds a run; continue it with --resume {path} "
            "or give a new --out"
        )
    return lock


# --------------------------------------------------------------------------- the one writer
class RunDirBusy(BadInput):
    """Another live process holds the directory's lock: this one must not write there."""


@dataclass
class _Held:
    """A directory lock this process holds: its lock file's descriptor, how many holders in
    this process share it, and whether taking it made the directory."""

    path: Path
    fd: int
    holders: int
    made_directory: bool


#: how often a lock whose file its last holder removed at that moment is tried again
_LOCK_TRIES = 5


class DirLock:
    """This process's hold on a directory's lock (``.lock``, ``fcntl.flock``). Within one
    process a lock is shared: a campaign holds its run's lock and the run's :class:`RunDir`
    takes it again; the last release removes the lock file (and the directory, if taking the
    lock made it and nothing else was put there)."""

    _held: ClassVar[dict[str, _Held]] = {}
    _guard: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, key: str) -> None:
        self._key: str | None = key

    @classmethod
    def acquire(cls, path: Path, what: str, create: bool = True) -> DirLock:
        """Lock the directory ``path`` (made first if ``create``); RunDirBusy (one line: the
        holder's pid and host) if another process holds it, BadInput if it cannot be locked."""
        path = Path(path)
        with cls._guard:
            key = os.path.realpath(path)
            held = cls._held.get(key)
            if held is not None:
                held.holders += 1
                return cls(key)
            if not create and not path.is_dir():
                raise BadInput(f"{path}: no such {what}")
            for _ in range(_LOCK_TRIES):
                made = _make_directory(path) if create else False
                key = os.path.realpath(path)
                fd = _locked_file(path, what)
                if fd is not None:
                    cls._held[key] = _Held(path, fd, 1, made)
                    return cls(key)
        raise BadInput(f"{path}: cannot lock its {LOCK} (it is removed as fast as it is made)")

    def release(self) -> None:
        """Let go of this hold (once; again is nothing)."""
        key, self._key = self._key, None
        if key is None:
            return
        with self._guard:
            held = self._held[key]
            held.holders -= 1
            if held.holders:
                return
            del self._held[key]
            lock_file = held.path / LOCK
            with contextlib.suppress(OSError):
                if _same_file(held.fd, lock_file):  # removed while held: no one else's yet
                    lock_file.unlink()
            os.close(held.fd)
            if held.made_directory:
                with contextlib.suppress(OSError):  # not empty: something was made there
                    held.path.rmdir()


def _make_directory(path: Path) -> bool:
    """Make the directory ``path`` (and its parents); whether it did not exist before."""
    try:
        path.mkdir(parents=True)
        return True
    except FileExistsError:
        if not path.is_dir():
            raise BadInput(f"--out {path}: exists and is not a directory") from None
        return False
    except OSError as exc:
        raise BadInput(f"--out {path}: cannot create it ({exc.strerror or exc})") from None


def _locked_file(path: Path, what: str) -> int | None:
    """The descriptor of ``path``'s lock file, locked and naming this process; None if the
    file was removed by its last holder between opening and locking it (try again)."""
    lock_file = path / LOCK
    try:
        fd = os.open(lock_file, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    except FileNotFoundError:  # the directory went with its last holder: make it again
        return None
    except OSError as exc:
        raise BadInput(f"{lock_file}: cannot open the lock ({exc.strerror or exc})") from None
    try:
        _flock_soon(fd)
    except BlockingIOError:
        holder = _holder(fd)
        os.close(fd)
        raise RunDirBusy(
            f"{path}: the {what} is in use by {holder}; one process writes it at a time: wait "
            "for that one to end (or stop it), then try again"
        ) from None
    except OSError as exc:
        os.close(fd)
        raise BadInput(f"{lock_file}: cannot lock it ({exc.strerror or exc})") from None
    if not _same_file(fd, lock_file):
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(_holder_record()).encode() + b"\n", 0)
    return fd


def _flock_soon(fd: int, tries: int = 5) -> None:
    """The exclusive lock of ``fd`` now, or BlockingIOError: held for a moment only (by
    :func:`holder_of`'s look) is tried again for up to 50 ms."""
    for _ in range(tries - 1):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            time.sleep(0.01)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd``."""
    try:
        here, there = os.fstat(fd), os.stat(path)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _holder_record() -> dict[str, Any]:
    """What the lock file says of its holder: pid, host, command and since when."""
    command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "python"
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": command[:200],
        "since": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _holder(fd: int) -> str:
    """The holder of a lock, as its lock file names it. Its holder writes that just after
    taking the lock: an empty file is read again for a moment."""
    for _ in range(50):
        text = os.pread(fd, 4096, 0)
        if text.endswith(b"\n"):
            break
        time.sleep(0.01)
    try:
        record = json.loads(text)
        return (
            f"pid {int(record['pid'])} on host {record['host']} ({record['command']}, since "
            f"{record['since']})"
        )
    except (ValueError, KeyError, TypeError):
        return "another process (its lock file names none)"


def holder_of(path: Path) -> str | None:
    """Who holds the lock of the directory ``path`` (as the refusal names it), or None when
    no other process does: a look that neither makes nor removes anything."""
    lock_file = Path(path) / LOCK
    if os.path.realpath(path) in DirLock._held:
        return None
    try:
        fd = os.open(lock_file, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder(fd)
    except OSError:
        return None
    finally:
        os.close(fd)
    return None


def clear_directory(path: Path) -> None:
    """Remove everything in ``path`` but its lock file: a run directory started afresh by the
    process that holds its lock (removing the directory would let the lock go with it)."""
    for entry in Path(path).iterdir():
        if entry.name == LOCK:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


class RunDir:
    """The files of one run. A write that fails (a full disk, a vanished mount) ends the run
    with :class:`RunFailed` naming the file; every later write is skipped, so the checkpoint
    on disk stays the last good one and the run resumes from it once there is room."""

    #: the run directory this process opened last: what an interrupted command says it left
    latest: ClassVar[RunDir | None] = None

    def __init__(self, path: Path, resume: bool = False) -> None:
        self.path = Path(path)
        self._lock = _usable_directory(self.path, resume)  # first: this process's alone now
        self.failed: str | None = None
        self.written: set[str] = set()  # the files this process wrote (events aside)
        self.stop_reason: str | None = None  # the stop reason of the summary it wrote
        try:
            self._events = open(self.path / EVENTS, "ab")  # noqa: SIM115
        except OSError as exc:
            self._lock.release()
            raise BadInput(f"{self.path / EVENTS}: cannot write ({exc.strerror or exc})") from None
        RunDir.latest = self

    @contextlib.contextmanager
    def _writing(self, name: str) -> Iterator[bool]:
        """Yields whether to write at all; turns an OSError into RunFailed, once."""
        if self.failed is not None:
            yield False
            return
        try:
            yield True
        except OSError as exc:
            kept = (
                "the last good checkpoint is kept"
                if (self.path / CHECKPOINT).exists()
                else "no checkpoint was written yet"
            )
            self.failed = (
                f"cannot write {self.path / name} ({exc.strerror or exc}); {kept}: make room, "
                f"then evo run --resume {self.path}"
            )
            raise RunFailed(self.failed) from None

    def write_config(self, config: dict[str, Any]) -> None:
        with self._writing(CONFIG) as ok:
            if ok:
                atomic_write_json(self.path / CONFIG, config)
                self.written.add(CONFIG)

    def log(self, events: list[dict[str, Any]]) -> None:
        with self._writing(EVENTS) as ok:
            if ok:
                write, options = self._events.write, _EVENT_LINE
                for event in events:
                    write(orjson.dumps(event, default=json_default, option=options))

    def flush(self) -> None:
        with self._writing(EVENTS) as ok:
            if ok:
                self._events.flush()

    def write_summary(self, summary: dict[str, Any]) -> None:
        self.flush()
        with self._writing(SUMMARY) as ok:
            if ok:
                atomic_write_json(self.path / SUMMARY, summary)
                self.written.add(SUMMARY)
                self.stop_reason = str(summary.get("stop_reason", ""))

    def write_best(self, best: list[dict[str, Any]]) -> None:
        with self._writing(BEST) as ok:
            if ok:
                atomic_write_json(self.path / BEST, best)
                self.written.add(BEST)

    def close(self) -> None:
        """Close the log and let the directory go (its lock)."""
        try:
            self._events.close()
        except OSError:  # the unwritable tail of a failed run: already reported
            if self.failed is None:
                raise
        finally:
            self._lock.release()

    def events_size(self) -> int:
        """The log's length, on the disk: a checkpoint that records it must not count events
        a machine's crash could still take away."""
        with self._writing(EVENTS) as ok:
            if ok:
                self._events.flush()
                os.fsync(self._events.fileno())
        return (self.path / EVENTS).stat().st_size

    def truncate_events(self, offset: int) -> None:
        """Cut the log back to ``offset``: what follows describes work a restored state never
        saw. A log already shorter (its end never reached the disk) is said, not padded."""
        self.flush()
        size = (self.path / EVENTS).stat().st_size
        if size < offset:
            print(
                f"evo: {self.path / EVENTS} ends at {size} bytes, before the {offset} its "
                "checkpoint counted (its end never reached the disk): the run goes on from the "
                "checkpoint without those events",
                file=sys.stderr,
            )
            return
        with open(self.path / EVENTS, "r+b") as fh:
            fh.truncate(offset)

    def write_checkpoint(self, state: dict[str, Any]) -> None:
        """Atomically write ``state`` (with its checksum); the previous checkpoint is kept."""
        with self._writing(CHECKPOINT) as ok:
            if not ok:
                return
            body = pickle.dumps({"schema": CHECKPOINT_SCHEMA, **state}, pickle.HIGHEST_PROTOCOL)
            tmp = self.path / f".{CHECKPOINT}.tmp"
            try:
                with open(tmp, "wb") as fh:
                    fh.write(_MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)
                    fh.flush()
                    os.fsync(fh.fileno())
            except OSError:
                tmp.unlink(missing_ok=True)  # half a checkpoint only takes the room
                raise
            current = self.path / CHECKPOINT
            if current.exists():
                os.replace(current, self.path / PREVIOUS_CHECKPOINT)
            os.replace(tmp, current)
            self.written.add(CHECKPOINT)

    def left_behind(self, resume: str, forced: bool) -> str:
        """What an interrupted command says after "interrupted": what this process left in
        the directory and what resuming does (``resume``: how, with ``{dir}`` for it)."""
        how = resume.format(dir=self.path)
        has_checkpoint = any((self.path / n).exists() for n in (CHECKPOINT, PREVIOUS_CHECKPOINT))
        then = (
            f"{how} continues from its last checkpoint"
            if has_checkpoint
            else f"no checkpoint, so nothing to resume: remove {self.path} and run it again"
        )
        if forced:  # no checkpoint of where it stopped: the state may have been torn
            return f" again: stopped at once ({_written(self.written, _AT_THE_END)}); {then}"
        if self.written >= {CHECKPOINT, SUMMARY, BEST}:
            if self.stop_reason not in UNFINISHED_STOPS:  # it had ended: nothing to continue
                return f" after the run had ended ({self.stop_reason}; {_written(self.written)})"
            return f" ({_written(self.written)}; {how} continues it)"
        return f" ({_written(self.written)}); {then}"


#: the files a run writes on its way out, as an interrupted command names them
_WAY_OUT = ((CHECKPOINT, "checkpoint"), (SUMMARY, "summary"), (BEST, "best genome"))
#: ... those only its end writes (a checkpoint is written every checkpoint_s too)
_AT_THE_END = _WAY_OUT[1:]


def _written(names: set[str], kinds: tuple[tuple[str, str], ...] = _WAY_OUT) -> str:
    """``checkpoint, summary and best genome written``, or what was and what was not."""
    done = [label for name, label in kinds if name in names]
    missing = [label for name, label in kinds if name not in names]
    if not done:
        return f"no {_and(missing, 'or')} written"
    return f"{_and(done)} written, no {_and(missing, 'or')}" if missing else f"{_and(done)} written"


def _and(words: list[str], last: str = "and") -> str:
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} {last} {words[-1]}"


def interrupted_note(resume: str, forced: bool = False) -> str:
    """What an interrupted command says after "interrupted": what this process left in its
    (last) run directory, or that it had none yet. ``resume``: how the run is resumed, with
    ``{dir}`` for its directory."""
    if RunDir.latest is not None:
        return RunDir.latest.left_behind(resume, forced)
    nothing = "before the run started: nothing written"
    return f" again: stopped at once, {nothing}" if forced else f" {nothing}"


#: how a report that quotes paths is written: a name that is not UTF-8 comes out escaped
PATH_BYTES = "backslashreplace"


def read_json(path: Path) -> Any:
    """A JSON file of a run directory; bad input (one line naming the file) when unusable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file (is this a run directory?)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise BadInput(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None


#: the stop reasons of a run that ended before its own end: ``--resume`` continues it
UNFINISHED_STOPS = frozenset({"", "interrupted", "failed"})


def finished_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of the run in ``run_dir`` if that run has ended for good (its goal met or
    a budget spent), else None: a run interrupted or failed, or killed before its summary."""
    path = Path(run_dir) / SUMMARY
    if not path.exists():
        return None
    summary = read_json(path)
    # one that does not say it ended (torn, or not a summary) leaves the checkpoint to decide
    if not isinstance(summary, dict):
        return None
    reason = summary.get("stop_reason", "")
    if isinstance(reason, str) and reason in UNFINISHED_STOPS:
        return None
    for key, kind in _ENDED_SUMMARY.items():
        value = summary.get(key)
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise BadInput(f"{path}: not a run summary ({key!r} missing or not {kind.__name__})")
    if not isinstance(summary["steps_by_variant"].get("ws0bs0"), int):
        raise BadInput(f"{path}: not a run summary (no 'ws0bs0' in 'steps_by_variant')")
    return summary


#: what an ended run's summary must hold to be reported on (key: type)
_ENDED_SUMMARY: dict[str, type] = {
    "stop_reason": str,
    "success": bool,
    "evaluations": int,
    "steps_simulated": int,
    "steps_by_variant": dict,
    "front_history_sha256": str,
}


def read_events(path: Path) -> list[dict[str, Any]]:
    """Events of a run directory (the last line may be torn if the run was killed)."""
    rows = []
    with open(Path(path) / EVENTS, encoding="utf-8") as fh:
        for line in fh:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def _load_checkpoint(path: Path) -> dict[str, Any]:
    """One checkpoint file, verified; ValueError with the reason when it is unusable."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(exc.strerror or str(exc)) from None
    head, digest, body = (
        data[: len(_MAGIC)],
        data[len(_MAGIC) : len(_MAGIC) + 64],
        data[len(_MAGIC) + 65 :],
    )
    if head != _MAGIC:
        raise ValueError("not a checkpoint of this program")
    if hashlib.sha256(body).hexdigest().encode() != digest:
        raise ValueError("checksum mismatch (truncated or corrupted)")
    try:
        state = pickle.loads(body)  # our own file, verified by its checksum
    except Exception as exc:  # unpickling can raise nearly anything
        raise ValueError(f"cannot be loaded ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("schema") != CHECKPOINT_SCHEMA:
        raise ValueError(f"checkpoint schema is not {CHECKPOINT_SCHEMA}")
    return state


def read_checkpoint(run_dir: Path) -> dict[str, Any]:
    """The newest usable checkpoint of ``run_dir``: the latest, or else the one before it."""
    run_dir = Path(run_dir)
    latest, previous = run_dir / CHECKPOINT, run_dir / PREVIOUS_CHECKPOINT
    if not latest.exists() and not previous.exists():
        raise BadInput(f"--resume {run_dir}: no {CHECKPOINT} there")
    try:
        return _load_checkpoint(latest)
    except ValueError as first:
        if not previous.exists():
            raise BadInput(f"--resume {run_dir}: {CHECKPOINT}: {first}") from None
        try:
            state = _load_checkpoint(previous)
        except ValueError as second:
            raise BadInput(
                f"--resume {run_dir}: {CHECKPOINT}: {first}; {PREVIOUS_CHECKPOINT}: {second}"
            ) from None
        print(
            f"evo: {latest}: {first}; resuming from {PREVIOUS_CHECKPOINT}",
            file=sys.stderr,
        )
        return state


# --------------------------------------------------------------------------- log and summary
def log_disagreement(events: list[dict[str, Any]], summary: Any) -> str | None:
    """How the log of a run that has ended for good disagrees with its summary, or None (also
    for a run still going, interrupted or failed: its summary is not its last word). Every
    event with an ``evaluations`` count (a Pareto GA's evaluations, shapings, a crowding run's
    generations, resumes) states the evaluation events logged up to it, and the summary counts
    them all: two writers interleaved, or a cut or edited log, break that."""
    reason = summary.get("stop_reason", "") if isinstance(summary, dict) else ""
    if not isinstance(reason, str) or reason in UNFINISHED_STOPS:
        return None
    seen = 0
    for number, event in enumerate(events, 1):
        if event.get("type") == "evaluation":
            seen += 1
        stated = event.get("evaluations")
        if isinstance(stated, int) and not isinstance(stated, bool) and stated != seen:
            return (
                f"event #{number} ({event.get('type')}) counts {stated} evaluations so far, "
                f"but {seen} evaluation events come up to it"
            )
    counted = summary.get("evaluations")
    if isinstance(counted, int) and not isinstance(counted, bool) and counted != seen:
        return f"it holds {seen} evaluation events, {SUMMARY} counts {counted}"
    return None


def check_log_against_summary(run_dir: Path, events: list[dict[str, Any]], summary: Any) -> None:
    """BadInput (one line) when the log of a finished run disagrees with its summary: a
    report of it would be of neither."""
    problem = log_disagreement(events, summary)
    if problem is not None:
        raise BadInput(
            f"{Path(run_dir) / EVENTS}: disagrees with the {SUMMARY} of its finished run: "
            f"{problem} (written by two processes at once, or cut or edited since); not reported"
        )
