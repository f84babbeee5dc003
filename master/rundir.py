"""What a run leaves behind: resolved config, append-only event log, summary, best genomes."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from evo_iupg.common.core.errors import BadInput

SUMMARY = "summary.json"
CONFIG = "config.json"
EVENTS = "events.jsonl"
BEST = "best.json"


def atomic_write_json(path: Path, data: Any) -> None:
    """Write via a temporary file and rename, so a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=True, default=_jsonable)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, set | tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class RunDir:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self._events = open(self.path / EVENTS, "a", encoding="utf-8")  # noqa: SIM115

    def write_config(self, config: dict[str, Any]) -> None:
        atomic_write_json(self.path / CONFIG, config)

    def log(self, events: list[dict[str, Any]]) -> None:
        for event in events:
            self._events.write(json.dumps(event, default=_jsonable, sort_keys=True) + "\n")

    def flush(self) -> None:
        self._events.flush()

    def write_summary(self, summary: dict[str, Any]) -> None:
        self.flush()
        atomic_write_json(self.path / SUMMARY, summary)

    def write_best(self, best: list[dict[str, Any]]) -> None:
        atomic_write_json(self.path / BEST, best)

    def close(self) -> None:
        self._events.close()


def read_json(path: Path) -> Any:
    """A JSON file of a run directory; bad input (one line naming the file) when unusable."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file (is this a run directory?)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BadInput(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None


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
