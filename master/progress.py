"""Live progress of a run: a rich status line on a terminal, a periodic log line elsewhere."""

from __future__ import annotations

import sys
import time
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.text import Text


def status_line(search: Any) -> str:
    c = search.counters
    wall = max(search.wall_s(), 1e-9)
    full = c.steps_by_variant["ws0bs0"]
    saved = 100.0 * (1.0 - c.steps_simulated / full) if full else 0.0
    return (
        f"{search.status()}  evals {c.evaluations}  {c.evaluations / wall:7.1f} evals/s  "
        f"steps {c.steps_simulated}  saved {saved:5.1f}%  stopped {c.stopped_evaluations}"
    )


class Progress:
    """Context manager; ``update`` is cheap to call after every result."""

    def __init__(self, spec: Any, enabled: bool = True, interval_s: float = 0.25) -> None:
        self.enabled = enabled
        self.console = Console(stderr=True)
        self.interactive = self.console.is_terminal
        self.interval_s = interval_s if self.interactive else 5.0
        self._last = 0.0
        self._live: Live | None = None
        self._title = (
            f"{spec.task_name} [{spec.preset}] seed {spec.seed} stopping {spec.stopping.name}"
        )

    def __enter__(self) -> Progress:
        if self.enabled and self.interactive:
            self._live = Live(Text(self._title), console=self.console, refresh_per_second=4)
            self._live.__enter__()
        elif self.enabled:
            print(self._title, file=sys.stderr, flush=True)
        return self

    def update(self, search: Any, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        line = status_line(search)
        if self._live is not None:
            self._live.update(Text(f"{self._title}\n{line}"))
        else:
            print(line, file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)
