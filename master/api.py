"""A Python API over run directories and campaigns, for notebooks, ``evo report`` and
``evo dashboard``: ``open_run(DIR)`` and ``open_campaign(DIR)`` (also importable as
``evo_iupg.api``).

A :class:`Run` gives the run's config, summary, best genomes, cost table, the events as a
pandas DataFrame (one row per evaluation), the first front after every change to it with its
hypervolume (:mod:`~evo_iupg.master.analysis.indicators`), the final front, and where the run
stands (a :class:`~evo_iupg.master.progress.Snapshot`, the terminal panel's values). A
:class:`Campaign` gives its runs as a table (task, preset, seed, stopping, every ``set`` key,
status, the summary's figures) and each run.

Everything here only reads. A run that is still going is read as the consistent prefix of
its ``events.jsonl`` (the complete lines written so far); :meth:`Run.refresh` reads what was
appended since, so a live view costs what is new, not the whole log. The compact campaigns
kept in the repository (config, summary, best genomes and ``cost.json``, no events) read
without complaint: what needs the events is then empty (the hypervolume history comes from
``hypervolume.json`` if the run kept one).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from evo_iupg.common.core.accounting import VARIANTS, variant_steps
from evo_iupg.common.core.dominance import STRICT
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.indicators import (
    HYPERVOLUME_FILE,
    FrontChange,
    FrontHistory,
    checked_hypervolume_table,
    hypervolume,
)
from evo_iupg.master.progress import LIMITS, Snapshot
from evo_iupg.master.rundir import (
    BEST,
    CONFIG,
    EVENTS,
    SUMMARY,
    UNFINISHED_STOPS,
    holder_of,
    read_json,
)

Event = dict[str, Any]

__all__ = ["Campaign", "EventLog", "Run", "is_campaign", "open_campaign", "open_run"]

COST_FILE = "cost.json"
CAMPAIGN_FILE = "campaign.json"
#: how far back (seconds of the run's clock) a worker's results count toward its throughput
WORKER_WINDOW_S = 60.0
#: statuses a run directory can have: its own (a campaign's index may say pending too)
RUNNING, DONE, INTERRUPTED, FAILED, UNFINISHED = (
    "running",
    "done",
    "interrupted",
    "failed",
    "unfinished",
)
#: the evaluation columns of :attr:`Run.events`, in order
EVENT_COLUMNS = (
    "evaluation",
    "job",
    "genome",
    "parent",
    "kind",
    "epoch",
    "training_set_size",
    "envs",
    "envs_started",
    "steps",
    "steps_simulated",
    "stopped",
    "stopped_env",
    "stopped_step",
    "stopped_reason",
    "first_dominated",
    "fitness",
    "joined_front",
    "front_size",
    "worker",
    "wall_s",
    "cpu_s",
    "master_wall_s",
)


def _pandas() -> Any:
    import pandas

    return pandas


# --------------------------------------------------------------------------- the event log
class EventLog:
    """The events of a run directory's ``events.jsonl`` read so far: only whole lines (a run
    still writing may have half a line on disk), extended by :meth:`refresh`. A log that was
    cut back (a resume truncates what its checkpoint never saw) is read again from its start."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.events: list[Event] = []
        self.malformed = 0
        self._offset = 0
        self._tail = b""  # the last bytes read: the same bytes must still be there
        self._inode: int | None = None

    def refresh(self) -> tuple[list[Event], bool]:
        """Read what was appended since the last call: (the new events, whether the log was
        read again from its start, so that what was built on the old events must be too)."""
        try:
            stat = os.stat(self.path)
        except FileNotFoundError:
            return [], False
        reset = self._reset_if_rewritten(stat)
        if stat.st_size == self._offset:
            return [], reset
        with open(self.path, "rb") as fh:
            fh.seek(self._offset)
            data = fh.read(stat.st_size - self._offset)
        end = data.rfind(b"\n") + 1
        if end == 0:
            return [], reset
        new = self._parse(data[:end])
        self._offset += end
        self._tail = data[max(0, end - 64) : end]
        self.events += new
        return new, reset

    def _reset_if_rewritten(self, stat: os.stat_result) -> bool:
        if self._inode == stat.st_ino and stat.st_size >= self._offset and self._same_tail():
            return False
        was_read = self._offset > 0
        self._inode, self._offset, self._tail = stat.st_ino, 0, b""
        self.events, self.malformed = [], 0
        return was_read

    def _same_tail(self) -> bool:
        if not self._tail:
            return True
        with open(self.path, "rb") as fh:
            fh.seek(self._offset - len(self._tail))
            return fh.read(len(self._tail)) == self._tail

    def _parse(self, chunk: bytes) -> list[Event]:
        events = []
        for line in chunk.splitlines():
            if not line.strip():
                continue
            try:
                row = orjson.loads(line)
            except orjson.JSONDecodeError:
                self.malformed += 1
                continue
            if isinstance(row, dict) and isinstance(row.get("type"), str):
                events.append(row)
            else:
                self.malformed += 1
        return events


# --------------------------------------------------------------------------- counting
@dataclass
class _Worker:
    evaluations: int = 0
    steps: int = 0
    last_s: float = 0.0
    recent: deque[tuple[float, int]] = field(default_factory=deque)  # (run clock, steps)


@dataclass
class _Tracker:
    """What a run's events add up to, event by event: the counts the terminal panel shows,
    one row per evaluation, the conquests, the workers, and the front history."""

    steps_per_env: int
    front: FrontHistory | None
    evaluations: int = 0
    stopped: int = 0
    steps_simulated: int = 0
    steps_by_variant: dict[str, int] = field(default_factory=lambda: dict.fromkeys(VARIANTS, 0))
    k: int = 1
    wall_s: float = 0.0
    cpu_s: float = 0.0
    rows: list[dict[str, Any]] = field(default_factory=list)
    milestones: list[Event] = field(default_factory=list)  # shaping or generation events
    workers: dict[str, _Worker] = field(default_factory=dict)
    budget_reason: str | None = None

    def take(self, e: Event) -> None:
        kind = e.get("type")
        if kind == "evaluation":
            self._evaluation(e)
        elif kind in ("dropped_result", "void_stop") and isinstance(e.get("steps_simulated"), int):
            self.steps_simulated += int(e["steps_simulated"])
            if "first_dominated" in e and isinstance(e.get("envs"), list):  # a stale result
                self._add_variants(len(e["envs"]), e["first_dominated"])
        elif kind == "new_environment":
            self.k = int(e.get("k", self.k))
        elif kind in ("shaping", "generation"):
            self.milestones.append(e)
            self._clocks(e.get("wall_s"), e.get("cpu_s"))
        elif kind == "budget":
            self.budget_reason = str(e.get("reason"))
        if self.front is not None:
            by_variant = self.steps_by_variant
            self.front.take(e, self.evaluations, self.steps_simulated, by_variant, self.k)

    def _clocks(self, wall: Any, cpu: Any) -> None:
        if isinstance(wall, int | float):
            self.wall_s = max(self.wall_s, float(wall))
        if isinstance(cpu, int | float):
            self.cpu_s = max(self.cpu_s, float(cpu))

    def _add_variants(self, n_envs: int, first_dominated: Any) -> None:
        where = None
        if first_dominated is not None:
            where = (int(first_dominated[0]), int(first_dominated[1]))
        for v, n in variant_steps(n_envs, self.steps_per_env, where).items():
            self.steps_by_variant[v] += n

    def _evaluation(self, e: Event) -> None:
        self.evaluations += 1
        steps = e.get("steps")
        own = int(sum(steps.values())) if isinstance(steps, dict) else int(steps or 0)
        if isinstance(e.get("steps_simulated"), int):  # the Pareto GA logs the run's count
            self.steps_simulated = int(e["steps_simulated"])
        else:  # crowding logs the evaluation's own steps
            self.steps_simulated += own
        envs = e.get("envs")
        n_envs = len(envs) if isinstance(envs, list) else int(envs or 0)
        self._add_variants(n_envs, e.get("first_dominated"))
        stopped = e.get("stopped_env") is not None or e.get("stopped_reason") is not None
        self.stopped += stopped
        if isinstance(e.get("training_set_size"), int):
            self.k = int(e["training_set_size"])
        self._clocks(e.get("master_wall_s"), e.get("master_cpu_s"))
        self._worker(str(e.get("worker")), own)
        self.rows.append(_row(e, self.evaluations, own, self.steps_simulated, stopped))

    def _worker(self, name: str, steps: int) -> None:
        w = self.workers.setdefault(name, _Worker())
        w.evaluations += 1
        w.steps += steps
        w.last_s = self.wall_s
        w.recent.append((self.wall_s, steps))
        while w.recent and w.recent[0][0] < self.wall_s - WORKER_WINDOW_S:
            w.recent.popleft()


def _row(e: Event, number: int, own: int, total: int, stopped: bool) -> dict[str, Any]:
    """One evaluation as a row of :attr:`Run.events`."""
    steps = e.get("steps")
    envs = e.get("envs")
    return {
        "evaluation": number,
        "job": e.get("job_id"),
        "genome": e.get("genome_id"),
        "parent": e.get("parent_id", e.get("parent_ids")),
        "kind": e.get("kind"),
        "epoch": e.get("epoch", e.get("generation")),
        "training_set_size": e.get("training_set_size"),
        "envs": envs,
        "envs_started": len(steps) if isinstance(steps, dict) else envs,
        "steps": own,
        "steps_simulated": total,
        "stopped": stopped,
        "stopped_env": e.get("stopped_env"),
        "stopped_step": e.get("stopped_step"),
        "stopped_reason": e.get("stopped_reason"),
        "first_dominated": e.get("first_dominated"),
        "fitness": e.get("fitness"),
        "joined_front": e.get("joined_front"),
        "front_size": e.get("front_size"),
        "worker": e.get("worker"),
        "wall_s": e.get("wall_s"),
        "cpu_s": e.get("cpu_s"),
        "master_wall_s": e.get("master_wall_s"),
    }


# --------------------------------------------------------------------------- a run
def _read_optional(path: Path) -> Any:
    """A JSON file of the run directory, or None if it is not there (BadInput if unusable)."""
    return read_json(path) if path.is_file() else None


def _stopped_for_good(summary: Any) -> bool:
    reason = summary.get("stop_reason", "") if isinstance(summary, dict) else ""
    return isinstance(reason, str) and reason not in UNFINISHED_STOPS


class Run:
    """One run directory, finished or still going (see the module's docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise BadInput(f"{self.path}: no such run directory")
        if not (self.path / CONFIG).is_file():
            raise BadInput(f"{self.path}: not a run directory (no {CONFIG})")
        spec = read_json(self.path / CONFIG)
        if not isinstance(spec, dict) or not isinstance(spec.get("config"), dict):
            raise BadInput(f"{self.path / CONFIG}: not a run's config (no 'config' object)")
        self.spec: dict[str, Any] = spec
        self.log = EventLog(self.path / EVENTS)
        self._lock = threading.RLock()
        self._tracker = self._new_tracker()
        self._summary: Any = None
        self._summary_mtime: float | None = None

    # ------------------------------------------------------------------ what it is
    @property
    def name(self) -> str:
        return self.path.name

    @property
    def config(self) -> dict[str, Any]:
        """The resolved config (config.json's ``config``)."""
        return self.spec["config"]

    @property
    def task_name(self) -> str:
        return str(self.spec.get("task", "?"))

    @property
    def title(self) -> str:
        seed = self.config.get("seed", "?")
        return (
            f"{self.task_name} [{self.spec.get('preset', '?')}] seed {seed} "
            f"stopping {self.spec.get('stopping', '?')}"
        )

    @cached_property
    def task(self) -> Any:
        """The run's task, built from its config; None when it cannot be built here (a
        missing extra, a task module that is not importable)."""
        from evo_iupg.common.core.task import load_task_class

        try:
            return load_task_class(self.task_name)(self.config)
        except Exception:  # a missing extra or an unknown task: the rest still reads
            return None

    @property
    def is_pareto(self) -> bool:
        """A Pareto-GA run (the robots, gym): it has a front; crowding (symreg) has none."""
        return getattr(self.task, "algorithm", "pareto") == "pareto" and not self._is_crowding()

    def _is_crowding(self) -> bool:
        summary = self.summary
        return (isinstance(summary, dict) and "generations" in summary) or any(
            m.get("type") == "generation" for m in self._current().milestones
        )

    @cached_property
    def objective_names(self) -> list[str]:
        if self.task is not None:
            return [o.name for o in self.task.objectives]
        for source in (self.summary, self.cost):
            if isinstance(source, dict) and isinstance(source.get("objective_names"), list):
                return [str(n) for n in source["objective_names"]]
        return []

    @cached_property
    def hmax(self) -> np.ndarray | None:
        """Per objective its per-step maximum: the bound of its fitness, ``[0, hmax]``."""
        if self.task is None:
            return None
        return np.asarray(self.task.hmax, dtype=float)

    # ------------------------------------------------------------------ its files
    @property
    def summary(self) -> dict[str, Any] | None:
        """summary.json (None while a fresh run is going), read again when it changes."""
        path = self.path / SUMMARY
        try:
            mtime = path.stat().st_mtime
        except FileNotFoundError:
            return None
        if mtime != self._summary_mtime:
            loaded = read_json(path)
            if not isinstance(loaded, dict):
                raise BadInput(f"{path}: not a JSON object")
            self._summary, self._summary_mtime = loaded, mtime
        return self._summary

    @property
    def best(self) -> list[dict[str, Any]] | None:
        """best.json: the final front's genomes with their fitness (None before the end)."""
        best = _read_optional(self.path / BEST)
        return best if isinstance(best, list) else None

    @property
    def cost(self) -> dict[str, Any] | None:
        """cost.json, the compact cost table (None if the run has none: ``evo report`` writes
        it; this API never does)."""
        cost = _read_optional(self.path / COST_FILE)
        return cost if isinstance(cost, dict) else None

    @property
    def status(self) -> str:
        """``running`` (a process holds the directory's lock), ``done`` (ended for good: its
        goal met or a budget spent), ``interrupted``, ``failed``, or ``unfinished`` (killed
        before its summary)."""
        if holder_of(self.path) is not None:
            return RUNNING
        summary = self.summary
        if summary is None:
            return UNFINISHED
        if _stopped_for_good(summary):
            return DONE
        return FAILED if summary.get("stop_reason") == FAILED else INTERRUPTED

    # ------------------------------------------------------------------ its events
    def _new_tracker(self) -> _Tracker:
        t = int(self.config.get("steps_per_env", 0) or 0) or 1
        front = None
        if self.hmax is not None and self.task.algorithm == "pareto":
            front = FrontHistory(self.hmax, str(self.config.get("dominance", STRICT)))
        return _Tracker(t, front)

    def refresh(self) -> int:
        """Read the events appended since the last look; returns how many are new."""
        with self._lock:
            new, reset = self.log.refresh()
            if reset:
                self._tracker = self._new_tracker()
                new = list(self.log.events)
            for e in new:
                self._tracker.take(e)
            return len(new)

    def _current(self) -> _Tracker:
        self.refresh()
        return self._tracker

    @property
    def raw_events(self) -> list[Event]:
        """Every event read so far, as logged (dicts)."""
        self.refresh()
        return self.log.events

    @property
    def events(self) -> Any:
        """One row per evaluation (a pandas DataFrame; empty for a run kept without events):
        genome, parent, epoch, environments started, steps, whether and where it stopped,
        fitness (the bound where it stopped), worker, ... (:data:`EVENT_COLUMNS`), and one
        ``fitness.<objective>`` column per objective of a Pareto-GA run."""
        rows = list(self._current().rows)
        frame = _pandas().DataFrame(rows, columns=list(EVENT_COLUMNS))
        names = self.objective_names
        if self.is_pareto and names and rows:
            values = np.array(
                [
                    r["fitness"] if isinstance(r["fitness"], list) else [math.nan] * len(names)
                    for r in rows
                ],
                dtype=float,
            )
            for i, name in enumerate(names):
                frame[f"fitness.{name}"] = values[:, i]
        return frame

    @property
    def front_history(self) -> list[FrontChange]:
        """The first front after every change to it, with its hypervolume (empty without
        events or for a crowding run)."""
        front = self._current().front
        return list(front.changes) if front is not None else []

    @property
    def hypervolume(self) -> Any:
        """The hypervolume after every front change (DataFrame: evaluations, steps_simulated,
        steps_<variant>, k, front_size, hypervolume), from the events, or else from the
        run's hypervolume.json."""
        columns = ["evaluations", "steps_simulated", *(f"steps_{v}" for v in VARIANTS)]
        columns += ["k", "front_size", "hypervolume"]
        changes = self.front_history
        if changes:
            rows = [
                [
                    c.evaluations,
                    c.steps_simulated,
                    *(c.steps_by_variant[v] for v in VARIANTS),
                    c.k,
                    int(c.front.shape[0]),
                    c.hypervolume,
                ]
                for c in changes
            ]
            return _pandas().DataFrame(rows, columns=columns)
        return self._stored_hypervolume(columns)

    def _stored_hypervolume(self, columns: list[str]) -> Any:
        data = self.stored_hypervolume()
        if data is None:
            return _pandas().DataFrame(columns=columns)
        frame = {key: data[key] for key in ("evaluations", "steps_simulated")}
        frame |= {f"steps_{v}": data["steps_by_variant"][v] for v in VARIANTS}
        frame |= {key: data[key] for key in ("k", "front_size", "hypervolume")}
        return _pandas().DataFrame(frame, columns=columns)

    def stored_hypervolume(self) -> dict[str, Any] | None:
        """hypervolume.json if the run kept one that belongs to its summary, else None."""
        path = self.path / HYPERVOLUME_FILE
        data = _read_optional(path)
        if data is None:
            return None
        data = checked_hypervolume_table(data, str(path))
        sha = (self.summary or {}).get("front_history_sha256")
        return data if data.get("front_history_sha256") == sha else None

    def _best_members(self) -> list[dict[str, Any]]:
        return [m for m in self.best or [] if isinstance(m.get("fitness"), list)]

    def best_front(self) -> np.ndarray:
        """The final front's fitness (members x objectives) as best.json holds it (empty
        before the run wrote one)."""
        rows = [m["fitness"] for m in self._best_members()]
        return np.array(rows, dtype=float).reshape(len(rows), len(self.objective_names))

    @property
    def front(self) -> Any:
        """The current (for a finished run: final) first front, one row per member: genome,
        ``joined`` (the evaluation at which it first joined the front; NaN when only best.json
        tells the front), one column per objective, normalised hypervolume in ``attrs``."""
        with self._lock:
            changes = self.front_history
            if changes:
                joined = self._tracker.front.joined_at
                genomes, matrix = list(changes[-1].genome_ids), changes[-1].front
                when = [joined.get(g, math.nan) for g in genomes]
            else:
                genomes = [m.get("genome_id") for m in self._best_members()]
                matrix, when = self.best_front(), [math.nan] * len(genomes)
        names = self.objective_names
        frame = _pandas().DataFrame(matrix if names else None, columns=names or None)
        frame.insert(0, "joined", when)
        frame.insert(0, "genome", genomes)
        if self.hmax is not None and self.is_pareto and len(genomes):
            frame.attrs["hypervolume"] = hypervolume(matrix, self.hmax)
        return frame

    # ------------------------------------------------------------------ where it stands
    @property
    def conquered(self) -> list[Event]:
        """The shaping events (Pareto GA) or generation events (crowding) so far; for a run
        kept without events, the summary's list of them."""
        milestones = self._current().milestones
        if milestones or self.log.events:
            return list(milestones)
        summary = self.summary or {}
        return list(summary.get("conquered") or summary.get("generations") or [])

    def snapshot(self) -> Snapshot:
        """Where the run stands, as the terminal panel shows it (its binding budget, ETA,
        conquests, evaluations, front, steps saved, workers alive)."""
        with self._lock:  # one reader at a time of what a refresh changes
            t = self._current()
            summary = self.summary if _stopped_for_good(self.summary) else None
            count = _Counts.of(summary, t)
            limits = self._limits(count)
            conquered = generations = None
            done = len(self.conquered)
            if self._is_crowding():
                generations = (done, int(getattr(self.task, "generations", 0) or done))
                if generations[1]:
                    limits["generations"] = (float(done), float(generations[1]))
            elif self.task is not None:
                conquered = (done, len(self.task.environments))
            return Snapshot(
                title=self.title,
                wall_s=count.wall_s,
                evaluations=count.evaluations,
                stopped=count.stopped,
                steps_simulated=count.steps_simulated,
                steps_by_variant=count.steps_by_variant,
                limits=limits,
                conquered=conquered,
                training_set=t.k if conquered is not None else None,
                generations=generations,
                front_size=self._front_size(t),
                workers_alive=self._workers_alive(t),
            )

    def _limits(self, count: _Counts) -> dict[str, tuple[float, float]]:
        """Every budget limit the config sets: name -> (used so far, limit)."""
        used = {
            "evaluations": count.evaluations,
            "steps": count.steps_simulated,
            "wall": count.wall_s,
            "cpu": count.cpu_s,
        }
        limits = {}
        for name, key in LIMITS:
            limit = float(self.config.get(f"budget.{key}", 0) or 0)
            if limit:
                limits[name] = (float(used[name]), limit)
        return limits

    @staticmethod
    def _front_size(t: _Tracker) -> int | None:
        if t.front is not None and t.front.changes:
            return int(t.front.changes[-1].front.shape[0])
        last = t.rows[-1].get("front_size") if t.rows else None
        return int(last) if isinstance(last, int) else None

    def _workers_alive(self, t: _Tracker) -> int | None:
        remote = [w for name, w in t.workers.items() if name != "local"]
        if not remote:
            return None
        if self.status != RUNNING:
            return 0
        lease = 3.0 * float(self.config.get("lease_s", 10.0) or 10.0)
        return sum(1 for w in remote if t.wall_s - w.last_s <= lease)

    def workers(self) -> Any:
        """Per worker: evaluations and steps in all, and over the last ``WORKER_WINDOW_S``
        seconds of the run's clock (evaluations/s, steps/s), and how long ago (on that clock)
        its last result came (DataFrame)."""
        with self._lock:
            t = self._current()
            rows = [_worker_row(name, w, t.wall_s) for name, w in sorted(t.workers.items())]
        columns = ["worker", "evaluations", "steps", "evaluations_per_s", "steps_per_s"]
        return _pandas().DataFrame(rows, columns=[*columns, "last_result_s_ago"])

    def last_written_s_ago(self) -> float | None:
        """Seconds since the event log last grew (None without one)."""
        try:
            return max(0.0, time.time() - (self.path / EVENTS).stat().st_mtime)
        except FileNotFoundError:
            return None


def _worker_row(name: str, w: _Worker, now: float) -> dict[str, Any]:
    """One worker's row of :meth:`Run.workers`, ``now`` on the run's clock."""
    span = min(WORKER_WINDOW_S, now) or 1.0
    recent = [steps for at, steps in w.recent if at >= now - WORKER_WINDOW_S]
    return {
        "worker": name,
        "evaluations": w.evaluations,
        "steps": w.steps,
        "evaluations_per_s": len(recent) / span,
        "steps_per_s": sum(recent) / span,
        "last_result_s_ago": now - w.last_s,
    }


@dataclass(frozen=True)
class _Counts:
    """A run's counts: its summary's once it has ended for good (a run kept without events
    has no others), else what its events add up to so far."""

    evaluations: int
    stopped: int
    steps_simulated: int
    steps_by_variant: dict[str, int]
    wall_s: float
    cpu_s: float

    @classmethod
    def of(cls, summary: dict[str, Any] | None, t: _Tracker) -> _Counts:
        if summary is None:
            return cls(t.evaluations, t.stopped, t.steps_simulated, dict(t.steps_by_variant),
                       t.wall_s, t.cpu_s)  # fmt: skip
        return cls(
            int(summary.get("evaluations", t.evaluations)),
            int(summary.get("stopped_evaluations", t.stopped)),
            int(summary.get("steps_simulated", t.steps_simulated)),
            dict(summary.get("steps_by_variant") or t.steps_by_variant),
            float(summary.get("wall_s", t.wall_s)),
            float(summary.get("cpu_s", t.cpu_s)),
        )


def open_run(path: str | os.PathLike[str]) -> Run:
    """The run in the directory ``path`` (BadInput, one line, if it is not one)."""
    return Run(Path(path))


# --------------------------------------------------------------------------- a campaign
#: the summary's figures in a campaign's table of runs, beside the steps of every variant
SUMMARY_COLUMNS = (
    "success",
    "stop_reason",
    "evaluations",
    "steps_simulated",
    "cpu_s",
    "wall_s",
    "front_history_sha256",
)


class Campaign:
    """A campaign directory: its index (campaign.json) and its runs."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._runs: dict[str, Run] = {}
        self._index_mtime: float | None = None
        self.index: dict[str, Any] = {}
        self.refresh()

    def refresh(self) -> None:
        """Read campaign.json again if it changed (a running campaign rewrites it after every
        change of a run's status)."""
        where = self.path / CAMPAIGN_FILE
        try:
            mtime = where.stat().st_mtime
        except FileNotFoundError:
            raise BadInput(f"{self.path}: not a campaign directory (no {CAMPAIGN_FILE})") from None
        if mtime == self._index_mtime:
            return
        data = read_json(where)
        if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
            raise BadInput(f"{where}: not a campaign index (no runs list)")
        for i, entry in enumerate(data["runs"], 1):
            if not (
                isinstance(entry, dict)
                and isinstance(entry.get("name"), str)
                and isinstance(entry.get("dir"), str)
            ):
                raise BadInput(f"{where}: run {i} is not an object with a name and a dir")
        self.index, self._index_mtime = data, mtime

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def entries(self) -> list[dict[str, Any]]:
        """The index's runs (name, dir, task, preset, seed, stopping, set, status, summary)."""
        return list(self.index["runs"])

    @property
    def names(self) -> list[str]:
        return [e["name"] for e in self.entries]

    def entry(self, name: str) -> dict[str, Any]:
        for e in self.entries:
            if e["name"] == name:
                return e
        raise BadInput(f"{self.path}: no run {name!r} in its {CAMPAIGN_FILE}")

    def run(self, name: str) -> Run:
        """The run ``name`` (opened once, then refreshed on each look)."""
        run = self._runs.get(name)
        if run is None:
            run = open_run(self.path / self.entry(name)["dir"])
            self._runs[name] = run
        else:
            run.refresh()
        return run

    def __iter__(self) -> Iterator[Run]:
        """The runs that have a directory with a config (pending ones have none yet)."""
        for e in self.entries:
            if (self.path / e["dir"] / CONFIG).is_file():
                yield self.run(e["name"])

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def runs(self) -> Any:
        """The runs as a table (DataFrame, one row per run in the index's order): name, task,
        preset, seed, stopping, ``set.<key>`` for every key any run sets, status, dir, error,
        the summary's figures, ``steps_<variant>`` and ``saved_<variant>`` (percent of the
        steps without stopping, ws0bs0, each variant saved)."""
        entries = self.entries
        keys = sorted({k for e in entries for k in (e.get("set") or {})})
        rows = [_campaign_row(e, keys) for e in entries]
        frame = _pandas().DataFrame(rows)
        counts = ["seed", "evaluations", "steps_simulated", "conquered"]
        counts += [f"steps_{v}" for v in VARIANTS]
        return frame.astype(dict.fromkeys(counts, "Int64"))  # a count, or <NA> before the end


def _campaign_row(entry: dict[str, Any], set_keys: list[str]) -> dict[str, Any]:
    row = {k: entry.get(k) for k in ("name", "task", "preset", "seed", "stopping")}
    overrides = entry.get("set") or {}
    row |= {f"set.{k}": overrides.get(k) for k in set_keys}
    row |= {k: entry.get(k) for k in ("status", "dir", "error")}
    summary = entry.get("summary") if isinstance(entry.get("summary"), dict) else {}
    row |= {k: summary.get(k) for k in SUMMARY_COLUMNS}
    conquered = summary.get("conquered") or summary.get("generations") or []
    row["conquered"] = len(conquered) if summary else None
    by_variant = summary.get("steps_by_variant") or {}
    base = by_variant.get("ws0bs0")
    for v in VARIANTS:
        row[f"steps_{v}"] = by_variant.get(v)
    for v in VARIANTS:
        saved = None
        if base and by_variant.get(v) is not None:
            saved = 100.0 * (1.0 - by_variant[v] / base)
        row[f"saved_{v}"] = saved
    return row


def open_campaign(path: str | os.PathLike[str]) -> Campaign:
    """The campaign in the directory ``path`` (BadInput, one line, if it is not one)."""
    path = Path(path)
    if not path.is_dir():
        raise BadInput(f"{path}: no such campaign directory")
    return Campaign(path)


def is_campaign(path: str | os.PathLike[str]) -> bool:
    return (Path(path) / CAMPAIGN_FILE).is_file()
