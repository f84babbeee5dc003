"""Multiobjective indicators of a Pareto-GA run's front, computed by moocore: the hypervolume
of the first front after every change to it, the front in objective space, and the
empirical attainment surfaces of several runs' final fronts.

Every objective is maximised and lies in ``[0, hmax]`` (its per-step maximum: a fitness is a
mean of per-step contributions, each at most ``hmax``). The indicators work in the normalised
space ``f / hmax``, the unit cube, with the reference point at its origin: a hypervolume is
the share of the cube the front dominates, in ``[0, 1]``, comparable across runs and tasks
whatever their objectives' scales.

- :class:`FrontHistory` records the front after every event that changes it (a full
  evaluation that joined, a front shrink, a re-evaluated member discarded, the rebuilt front of
  a shaping step), replayed by :class:`~evo_iupg.master.analysis.epochs.FrontReplay`, with the
  evaluations and the steps (as the run ran and as every stopping variant would have) at that
  point and the front's hypervolume. Runs with and without stopping take the same decisions,
  so the curve against each variant's steps is the curve that variant would have drawn.
- ``hypervolume.json`` (:func:`hypervolume_table`): that history without the fronts, a few
  numbers per change, the compact record the report writes beside the run.
- :func:`attainment_surfaces`: the points attained by at least ``p`` percent of the runs
  (moocore's EAF: at least ``ceil(p n / 100)`` of ``n`` fronts), for the median and quartiles.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.dominance import STRICT
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.epochs import (
    FrontReplay,
    _numbers,  # a list of n numbers, no bools
)

Event = dict[str, Any]

HYPERVOLUME_FILE = "hypervolume.json"
HYPERVOLUME_FORMAT = 1
#: the event types that may change the first front (an evaluation only when it joined)
FRONT_EVENTS = frozenset({"front_shrink", "front_rebuilt", "discarded_genome"})
#: the attainment levels drawn: lower quartile, median, upper quartile
QUARTILES = (25, 50, 75)


def _moocore() -> Any:
    import moocore

    return moocore


def normalised(front: np.ndarray, hmax: np.ndarray) -> np.ndarray:
    """``front / hmax``, clipped to the unit cube (a float's rounding can pass ``hmax``)."""
    points = np.asarray(front, dtype=float).reshape(-1, len(hmax))
    return np.clip(points / np.asarray(hmax, dtype=float), 0.0, 1.0)


def hypervolume(front: np.ndarray, hmax: np.ndarray) -> float:
    """The share of the normalised objective space ``[0, 1]^K`` the front dominates (all
    objectives maximised, the reference point at the origin); 0 for an empty front."""
    points = normalised(front, hmax)
    if points.shape[0] == 0:
        return 0.0
    return float(_moocore().hypervolume(points, ref=np.zeros(len(hmax)), maximise=True))


@dataclass(frozen=True)
class FrontChange:
    """The first front just after one change: where the run was and what the front held."""

    evaluations: int  # evaluation events up to here
    steps_simulated: int  # steps the run simulated up to here
    steps_by_variant: dict[str, int]  # ... and what each stopping variant would have
    k: int  # the training-set size
    front: np.ndarray  # members x objectives, in slot order
    genome_ids: list[int]  # the members' genomes, in the same order
    hypervolume: float


@dataclass
class FrontHistory:
    """The first front after every change, from a run's events given one at a time with the
    run's counts at that event (:meth:`take`)."""

    hmax: np.ndarray
    rule: str = STRICT
    changes: list[FrontChange] = field(default_factory=list)
    #: genome id -> the evaluation at which it first joined the front
    joined_at: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.hmax = np.asarray(self.hmax, dtype=float)
        self._replay = FrontReplay(self.rule)
        self._genome_at: dict[int, int] = {}  # slot -> the genome the front holds there

    def take(
        self, e: Event, evaluations: int, steps: int, by_variant: Mapping[str, int], k: int
    ) -> None:
        """Replay ``e`` (the counts: the run's, ``e`` included) and record the front if it
        changed."""
        kind = e.get("type")
        joined = kind == "evaluation" and bool(e.get("joined_front"))
        if not joined and kind not in FRONT_EVENTS:
            return
        self._replay.take(e)
        if joined:
            genome = int(e["genome_id"])
            self._genome_at[int(e["slot"])] = genome
            self.joined_at.setdefault(genome, evaluations)
        elif kind == "front_rebuilt":
            for m in e["members"]:
                genome = int(m["genome_id"])
                self._genome_at[self._replay.slot_of[genome]] = genome
        self._record(evaluations, steps, by_variant, k)

    def _record(self, evaluations: int, steps: int, by_variant: Mapping[str, int], k: int) -> None:
        slots = self._replay.front.sorted_keys()
        front = self._replay.matrix().reshape(len(slots), len(self.hmax))
        self.changes.append(
            FrontChange(
                evaluations=evaluations,
                steps_simulated=steps,
                steps_by_variant=dict(by_variant),
                k=k,
                front=front,
                genome_ids=[self._genome_at[s] for s in slots],
                hypervolume=hypervolume(front, self.hmax),
            )
        )


# ------------------------------------------------------------------ hypervolume.json
def hypervolume_table(
    changes: Sequence[FrontChange],
    objective_names: Sequence[str],
    hmax: np.ndarray,
    front_history_sha256: str | None,
) -> dict[str, Any]:
    """The compact record of a run's hypervolume history (``hypervolume.json``): per front
    change the evaluations, steps (run and variants), training-set size, front size and
    hypervolume; ``front_history_sha256`` ties it to the run's summary."""
    return {
        "format": HYPERVOLUME_FORMAT,
        "front_history_sha256": front_history_sha256,
        "objective_names": list(objective_names),
        "hmax": [float(x) for x in hmax],
        "evaluations": [c.evaluations for c in changes],
        "steps_simulated": [c.steps_simulated for c in changes],
        "steps_by_variant": {v: [c.steps_by_variant.get(v, 0) for c in changes] for v in VARIANTS},
        "k": [c.k for c in changes],
        "front_size": [int(c.front.shape[0]) for c in changes],
        "hypervolume": [c.hypervolume for c in changes],
    }


_TABLE_SERIES = ("evaluations", "steps_simulated", "k", "front_size", "hypervolume")


def checked_hypervolume_table(data: Any, where: str) -> dict[str, Any]:
    """``data`` if it is a usable ``hypervolume.json``, else BadInput naming ``where``."""
    if not isinstance(data, dict) or data.get("format") != HYPERVOLUME_FORMAT:
        raise BadInput(f"{where}: not a hypervolume table of format {HYPERVOLUME_FORMAT}")
    n = len(data.get("evaluations") or [])
    if not all(_numbers(data.get(key), n) for key in _TABLE_SERIES):
        raise BadInput(f"{where}: its series are not {n} numbers each")
    by_variant = data.get("steps_by_variant")
    if not isinstance(by_variant, dict) or not all(
        _numbers(by_variant.get(v), n) for v in VARIANTS
    ):
        raise BadInput(f"{where}: steps_by_variant lacks {n} numbers for a variant")
    return data


# ------------------------------------------------------------------ attainment
def attainment_surfaces(
    fronts: Sequence[np.ndarray], hmax: np.ndarray, percentiles: Sequence[int] = QUARTILES
) -> dict[int, np.ndarray]:
    """Per percentile ``p``, the points (maximised, in the objectives' own units) of the
    surface attained by at least ``p`` percent of ``fronts`` (each members x objectives, two
    or three objectives): moocore's exact EAF, computed on the normalised minimised space."""
    hmax = np.asarray(hmax, dtype=float)
    kept = [normalised(f, hmax) for f in fronts if np.asarray(f).size]
    if not kept:
        return {int(p): np.zeros((0, len(hmax))) for p in percentiles}
    points = 1.0 - np.vstack(kept)
    sets = np.repeat(np.arange(1, len(kept) + 1), [f.shape[0] for f in kept])
    levels = _moocore().eaf(points, sets, percentiles=[float(p) for p in percentiles])
    return {
        int(p): hmax * (1.0 - levels[np.isclose(levels[:, -1], p)][:, :-1]) for p in percentiles
    }


def staircase(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of the region that 2-D ``points`` (both maximised) dominate, as the x and
    y of a line from the y axis down to the x axis: an attainment surface as it is drawn."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    xs: list[float] = []
    ys: list[float] = []
    for i in np.lexsort((-pts[:, 0], -pts[:, 1])):  # y descending, the largest x first
        x, y = float(pts[i, 0]), float(pts[i, 1])
        if xs and x <= xs[-1]:
            continue  # inside the region the points before it dominate
        xs += [xs[-1] if xs else 0.0, x]
        ys += [y, y]
    if xs:
        xs.append(xs[-1])
        ys.append(0.0)
    return np.array(xs), np.array(ys)
