"""What a run leaves behind: resolved config, append-only event log, summary, best genomes
and checkpoints. A run directory holds exactly one run: a fresh run refuses a directory that
already holds something, and only a resume may continue one.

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
import hashlib
import json
import os
import pickle
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import orjson
from evo_iupg.common.core.errors import BadInput, RunFailed

SUMMARY = "summary.json"
CONFIG = "config.json"
EVENTS = "events.jsonl"
BEST = "best.json"
CHECKPOINT = "checkpoint.pkl"
PREVIOUS_CHECKPOINT = "checkpoint.prev.pkl"
WORKERS_LOG = "workers.log"  # the embedded workers' stderr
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


def _usable_directory(path: Path, resume: bool) -> Path:
    """``path`` as a run directory, or BadInput naming what is wrong with it."""
    if resume:
        if not (path / CONFIG).is_file():
            raise BadInput(f"--resume {path}: not a run directory (no {CONFIG})")
        return path
    if path.exists() and not path.is_dir():
        raise BadInput(f"--out {path}: exists and is not a directory")
    if path.is_dir() and any(path.iterdir()):
        raise BadInput(
            f"--out {path}: already holds a run; continue it with --resume {path} "
            "or give a new --out"
        )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--out {path}: cannot create it ({exc.strerror or exc})") from None
    return path


class RunDir:
    """The files of one run. A write that fails (a full disk, a vanished mount) ends the run
    with :class:`RunFailed` naming the file; every later write is skipped, so the checkpoint
    on disk stays the last good one and the run resumes from it once there is room."""

    def __init__(self, path: Path, resume: bool = False) -> None:
        self.path = _usable_directory(Path(path), resume)
        self.failed: str | None = None
        try:
            self._events = open(self.path / EVENTS, "ab")  # noqa: SIM115
        except OSError as exc:
            raise BadInput(f"{self.path / EVENTS}: cannot write ({exc.strerror or exc})") from None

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

    def write_best(self, best: list[dict[str, Any]]) -> None:
        with self._writing(BEST) as ok:
            if ok:
                atomic_write_json(self.path / BEST, best)

    def close(self) -> None:
        try:
            self._events.close()
        except OSError:  # the unwritable tail of a failed run: already reported
            if self.failed is None:
                raise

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
