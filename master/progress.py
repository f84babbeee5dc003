"""Live progress of a run: a panel redrawn in place on a terminal, a periodic line elsewhere.

The pure part turns a :class:`Snapshot` (plain values, taken from a search by
:func:`snapshot`) into text: :func:`panel_rows` gives the panel's rows, :func:`plain_line` the
one line of the log mode. :class:`Progress` only decides when to draw and how: a rich ``Live``
panel when stderr is a terminal, one line every few seconds when it is not (CI, a log file),
nothing when disabled (``--quiet``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from rich.console import Console, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

#: the budget limits in display order: (name, config key of the Budget field)
LIMITS = (("evaluations", "evaluations"), ("steps", "steps"), ("wall", "wall_s"), ("cpu", "cpu_s"))
#: the stopping kinds of the "saved" row: label and the variant of common.core.accounting
SAVED_KINDS = (("within", "ws1bs0"), ("between", "ws0bs1"), ("both", "ws1bs1"))
BASELINE = "ws0bs0"
SECONDS = frozenset({"wall", "cpu"})
PANEL_WIDTH = 110  # columns at most
BAR_WIDTH = 30  # the budget's bar, where there is room


@dataclass(frozen=True)
class Snapshot:
    """Where a run stands, in plain values (no search object: easy to test)."""

    title: str
    wall_s: float
    evaluations: int
    stopped: int = 0
    steps_simulated: int = 0
    steps_by_variant: Mapping[str, int] = field(default_factory=dict)
    #: every limit that is set: name -> (used so far, limit)
    limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    #: Pareto GA: (environments conquered, environments in all) and the training-set size
    conquered: tuple[int, int] | None = None
    training_set: int | None = None
    #: crowding: (generations completed, generations in all)
    generations: tuple[int, int] | None = None
    front_size: int | None = None
    #: distributed runs: workers connected and not gone
    workers_alive: int | None = None
    void_stops: int = 0
    void_steps: int = 0
    #: steps the simulator took (None: as many as ``steps_simulated``) and, while every
    #: evaluation ran in full, what no stopping would have had it take
    simulator_steps: int | None = None
    simulator_by_variant: Mapping[str, int] | None = None
    population: int | None = None


def snapshot(search: Any, title: str, workers_alive: int | None = None) -> Snapshot:
    """The snapshot of a :class:`~evo_iupg.master.search.Search` now."""
    c = search.counters
    wall, cpu = search.wall_s(), search.cpu_s()
    used = {
        "evaluations": c.evaluations,
        "steps": c.steps_simulated,
        "wall": wall,
        "cpu": cpu,
    }
    limits = {
        name: (float(used[name]), float(getattr(search.budget, key)))
        for name, key in LIMITS
        if getattr(search.budget, key)
    }
    conquered = generations = None
    training_set = None
    if search.milestones_key == "generations":  # deterministic crowding
        total = int(search.generations)
        generations = (len(search.milestones), total)
        # the generation under way counts too: a budget that is barely used (the CPU's) is
        # not shown as binding until the first generation is done
        limits["generations"] = (search.progress(), float(total))
    else:  # the Pareto GA: environments conquered of all
        conquered = (len(search.milestones), len(search.all_envs))
        training_set = len(search.training_set)
    live = search.live_front()
    if live is not None:
        front_size: int | None = int(live[3].shape[0])
    else:  # re-evaluating the front on a new environment: the members it holds
        front = getattr(search, "front", None)
        front_size = len(front) if front is not None else None
    return Snapshot(
        title=title,
        wall_s=wall,
        evaluations=c.evaluations,
        stopped=c.stopped_evaluations,
        steps_simulated=c.steps_simulated,
        steps_by_variant=dict(c.steps_by_variant),
        void_stops=c.void_stops,
        void_steps=c.__dict__.get("void_steps", 0),
        simulator_steps=c.__dict__.get("sim_steps_simulated"),
        simulator_by_variant=c.__dict__.get("sim_steps_by_variant"),
        population=len(getattr(search, "population", ())) or None,
        limits=limits,
        conquered=conquered,
        training_set=training_set,
        generations=generations,
        front_size=front_size,
        workers_alive=workers_alive,
    )


# ------------------------------------------------------------------------ pure text
def binding_limit(snap: Snapshot) -> tuple[str, float, float] | None:
    """The limit closest to exhausted: (name, used, limit), the largest fraction used; the
    first in display order on a tie; None when no limit is set."""
    best: tuple[str, float, float] | None = None
    for name, (used, limit) in snap.limits.items():
        if limit > 0 and (best is None or used / limit > best[1] / best[2]):
            best = (name, used, limit)
    return best


def budget_fraction(snap: Snapshot) -> float | None:
    """The fraction of the binding limit used, in [0, 1]; None without limits."""
    binding = binding_limit(snap)
    if binding is None:
        return None
    _, used, limit = binding
    return min(max(used / limit, 0.0), 1.0)


def eta_s(fraction: float | None, wall_s: float) -> float | None:
    """Seconds left if the run goes on at its rate so far; None before anything is known."""
    if fraction is None or fraction <= 0.0 or wall_s <= 0.0:
        return None
    return max(wall_s * (1.0 - fraction) / fraction, 0.0)


def format_duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def saved_percents(snap: Snapshot) -> dict[str, float | None]:
    """Steps saved so far against no stopping (ws0bs0), in percent: by within stopping only,
    between stopping only, both, and this run as it actually ran (None before any step)."""
    full = snap.steps_by_variant.get(BASELINE, 0)
    steps = {label: snap.steps_by_variant.get(v, 0) for label, v in SAVED_KINDS}
    steps["this run"] = snap.steps_simulated
    return {k: (100.0 * (1.0 - n / full) if full else None) for k, n in steps.items()}


def _amount(name: str, value: float) -> str:
    return format_duration(value) if name in SECONDS else f"{int(value)}"


def budget_text(snap: Snapshot) -> str:
    """The binding limit, its share used and the ETA: "evaluations 40/80 50%  ETA 0:00:05"."""
    binding = binding_limit(snap)
    if binding is None:
        return "no limit set"
    name, used, limit = binding
    fraction = budget_fraction(snap) or 0.0
    # before the first evaluation the rate is start-up time only: no honest ETA yet
    eta = format_duration(eta_s(fraction, snap.wall_s) if snap.evaluations else None)
    return f"{name} {_amount(name, used)}/{_amount(name, limit)} {100.0 * fraction:.0f}%  ETA {eta}"


def saved_text(snap: Snapshot) -> str:
    """ "within 1.2%  between 30.4%  both 31.0%  this run 31.0%" ("-" before any step)."""
    return "  ".join(
        f"{k} {'-' if v is None else f'{v:.1f}%'}" for k, v in saved_percents(snap).items()
    )


def saving_notes(snap: Snapshot) -> list[str]:
    """What a saving alone does not say, one line each: void stops (why "this run" may save
    less than "both", even less than nothing), simulator steps below the horizon's (episodes
    that ended early), and why a run stopped nothing."""
    notes = []
    if snap.void_stops:
        notes.append(
            f"{snap.void_stops} void stops: {snap.void_steps} steps simulated, then evaluated "
            "again (the front had shrunk): this run pays them, no variant does"
        )
    sim = snap.simulator_steps
    if sim is not None and sim < snap.steps_simulated:
        share = 100.0 * (1.0 - sim / snap.steps_simulated)
        text = (
            f"simulator steps {sim} of {snap.steps_simulated} horizon steps ({share:.1f}% "
            "filled after episodes ended)"
        )
        by_variant = snap.simulator_by_variant or {}
        if by_variant.get(BASELINE):  # a run without stopping knows what each variant's was
            both = 100.0 * (1.0 - by_variant["ws1bs1"] / by_variant[BASELINE])
            text += f"; both kinds of stopping would save {both:.1f}% of them"
        notes.append(text)
    crowded = snap.front_size and snap.population and snap.front_size * 2 > snap.population
    if snap.evaluations and not snap.stopped and crowded:
        notes.append(
            f"nothing stopped: the front holds {snap.front_size} of {snap.population} "
            "genomes, so few are dominated to stop against"
        )
    return notes


def _rate(snap: Snapshot) -> float:
    return snap.evaluations / snap.wall_s if snap.wall_s > 0 else 0.0


def panel_rows(snap: Snapshot) -> list[tuple[str, str]]:
    """The panel's rows, (label, text), without the title and the bar itself."""
    rows = [("budget", budget_text(snap))]
    if snap.conquered is not None:
        k, total = snap.conquered
        where = f" (training set {snap.training_set})" if snap.training_set is not None else ""
        rows.append(("conquered", f"{k}/{total} environments{where}"))
    if snap.generations is not None:
        done, total = snap.generations
        rows.append(("generation", f"{done}/{total} completed"))
    share = f" ({100.0 * snap.stopped / snap.evaluations:.0f}%)" if snap.evaluations else ""
    rows.append(
        (
            "evaluations",
            f"{snap.evaluations} at {_rate(snap):.1f}/s, {snap.stopped} stopped{share}, "
            f"{snap.steps_simulated} steps, elapsed {format_duration(snap.wall_s)}",
        )
    )
    if snap.front_size is not None:
        rows.append(("front", f"{snap.front_size}"))
    rows.append(("steps saved", saved_text(snap)))
    rows += [("note", line) for line in saving_notes(snap)]
    if snap.workers_alive is not None:
        rows.append(("workers", f"{snap.workers_alive} alive"))
    return rows


def plain_line(snap: Snapshot) -> str:
    """The same facts on one line, for logs."""
    parts = [budget_text(snap)]
    if snap.conquered is not None:
        parts.append(f"conquered {snap.conquered[0]}/{snap.conquered[1]}")
    if snap.generations is not None:
        parts.append(f"generation {snap.generations[0]}/{snap.generations[1]}")
    parts.append(f"{snap.evaluations} evals {_rate(snap):.1f}/s {snap.stopped} stopped")
    if snap.front_size is not None:
        parts.append(f"front {snap.front_size}")
    parts.append(f"saved {saved_text(snap)}")
    if snap.workers_alive is not None:
        parts.append(f"workers {snap.workers_alive}")
    return " | ".join(parts)


def render_panel(snap: Snapshot, width: int | None = None) -> RenderableType:
    """The rich panel of a snapshot: the rows of :func:`panel_rows`, a bar beside the budget;
    ``width`` fixed, so that the panel does not change its width from one redraw to the next."""
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="bold", no_wrap=True)
    grid.add_column()
    fraction = budget_fraction(snap)
    for label, text in panel_rows(snap):
        if label == "budget" and fraction is not None:
            # a narrower bar on a narrow terminal, so that the budget's text stays on its line
            bar = BAR_WIDTH if width is None else max(4, min(BAR_WIDTH, width - len(text) - 20))
            cell = Table.grid(padding=(0, 1))
            cell.add_row(ProgressBar(total=1.0, completed=fraction, width=bar), Text(text))
            grid.add_row(label, cell)
        else:
            grid.add_row(label, Text(text))
    return Panel(grid, title=Text(snap.title, style="bold"), title_align="left", width=width)


# ------------------------------------------------------------------------ drawing
class Progress:
    """Context manager; ``update`` is cheap to call after every result (it draws at most every
    ``interval_s`` on a terminal, every ``plain_interval_s`` elsewhere)."""

    def __init__(
        self,
        spec: Any,
        enabled: bool = True,
        interval_s: float = 0.25,
        plain_interval_s: float = 5.0,
        console: Console | None = None,
        run_id: str | None = None,
    ) -> None:
        self.enabled = enabled
        self.console = console or Console(stderr=True)
        self.interactive = self.console.is_terminal and not self.console.is_dumb_terminal
        self.interval_s = interval_s if self.interactive else plain_interval_s
        self._last = -float("inf")
        self._live: Live | None = None
        self._search: Any = None
        self._workers_alive: int | None = None
        self._printed: Snapshot | None = None
        # a distributed run names its id too: a container's log then says which run it serves
        served = f"run {run_id}: " if run_id else ""
        self.title = (
            f"{served}{spec.task_name} [{spec.preset}] seed {spec.seed} "
            f"stopping {spec.stopping.name}"
        )

    def __enter__(self) -> Progress:
        if self.enabled and self.interactive:
            width = min(self.console.width, PANEL_WIDTH)
            starting = Panel(Text("starting"), title=Text(self.title, style="bold"), width=width)
            self._live = Live(starting, console=self.console, auto_refresh=False, transient=False)
            self._live.__enter__()
        elif self.enabled:
            print(self.title, file=sys.stderr, flush=True)
        return self

    def update(self, search: Any, force: bool = False, workers_alive: int | None = None) -> None:
        """Draw the run's state if the last drawing is old enough (or ``force``).
        ``workers_alive``: the number of workers a distributed master knows to be alive."""
        if not self.enabled:
            return
        self._search, self._workers_alive = search, workers_alive
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        self._last = now
        self._draw(snapshot(search, self.title, workers_alive))

    def _draw(self, snap: Snapshot) -> None:
        if self._live is not None:
            width = min(self.console.width, PANEL_WIDTH)
            self._live.update(render_panel(snap, width), refresh=True)
        else:
            print(plain_line(snap), file=sys.stderr, flush=True)
            self._printed = snap

    def __exit__(self, *exc: object) -> None:
        try:
            if self.enabled and self._search is not None:
                snap = snapshot(self._search, self.title, self._workers_alive)
                # the final state; a log gets it unless its last line already says it
                if self._live is not None or (
                    self._printed is None
                    or (self._printed.evaluations, self._printed.steps_simulated)
                    != (snap.evaluations, snap.steps_simulated)
                ):
                    self._draw(snap)
        finally:
            if self._live is not None:
                self._live.__exit__(None, None, None)
                self._live = None
