"""The public task interface: what a researcher implements to get early stopping for free.

A task declares its genome space, environments, objectives (with per-step maxima and shaping
thresholds), steps per environment, and a per-step *episode*: a generator that simulates one
genome in one environment and yields, after each control step, the K per-step objective
contributions H(i, j, k), each at most the objective's ``hmax``. It may ``return`` extra data
(e.g. traces an objective needs) when it runs to completion. Like gymnasium's ``Env.step``, the
episode must be deterministic given (genome, environment, rng).

Tasks are found by name through the entry-point group ``evo_iupg.tasks`` (the built-ins register
there too) or given directly as ``module:Class``.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
import re
import sys
from abc import ABC, abstractmethod
from collections.abc import Generator, Mapping, Sequence
from importlib.metadata import entry_points
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from evo_iupg.common.core.bound import NO_CAP, Objective
from evo_iupg.common.core.config import COMMON_FIELDS, CROWDING_FIELDS, PARETO_FIELDS, Field
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.genome import BoxSpace

ENTRY_POINT_GROUP = "evo_iupg.tasks"

Episode = Generator[Sequence[float], None, Any]


class Task(ABC):
    """Base class of every task. Subclasses set the class attributes and implement ``episode``.

    ``algorithm`` picks the search: ``"pareto"`` (steady-state Pareto GA with shaping) or
    ``"crowding"`` (deterministic crowding; the task must then also be a :class:`CrowdingTask`).
    """

    name: ClassVar[str]
    algorithm: ClassVar[str] = "pareto"
    #: True when an objective couples environments (see :meth:`episode_in`): jobs then carry
    #: the extras of known environments and results may correct their values.
    couples_environments: ClassVar[bool] = False
    #: Task-specific config keys, on top of :data:`evo_iupg.common.core.config.COMMON_FIELDS`.
    fields: ClassVar[dict[str, Field]] = {}
    #: Preset name -> key overrides. Must contain "paper", "small" and "tiny".
    presets: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}, "small": {}, "tiny": {}}

    def __init__(self, config: Mapping[str, Any]) -> None:
        self.config = dict(config)

    @classmethod
    def config_fields(cls) -> dict[str, Field]:
        by_algorithm = CROWDING_FIELDS if cls.algorithm == "crowding" else PARETO_FIELDS
        return {**COMMON_FIELDS, **by_algorithm, **cls.fields}

    # --- declarations ----------------------------------------------------------------------
    @property
    @abstractmethod
    def objectives(self) -> tuple[Objective, ...]: ...

    @property
    @abstractmethod
    def environments(self) -> tuple[int, ...]: ...

    @property
    def steps_per_env(self) -> int:
        return int(self.config["steps_per_env"])

    @functools.cached_property
    def hmax(self) -> np.ndarray:
        """Per-objective per-step maxima, read-only. Worked out once: a task's objectives are
        fixed by its config, and the evaluator reads this for every job."""
        hmax = np.array([o.hmax for o in self.objectives], dtype=np.float64)
        hmax.flags.writeable = False
        return hmax

    def coupled_objectives(self) -> tuple[int, ...]:
        """Indices of the objectives that couple environments (the arm's A): their
        per-environment values are only attributed once every environment is simulated, so a
        per-environment cap cannot bound them while they stream, and they are never capped.
        A task that couples environments and names none has all of them taken as coupled."""
        return tuple(range(len(self.objectives))) if self.couples_environments else ()

    @functools.cached_property
    def caps(self) -> tuple[float, ...] | None:
        """Per objective, the value each environment's value is capped at (``--set
        cap=threshold``: its success threshold; ``inf`` for an objective without a threshold or
        one that couples environments), or ``None`` without caps (the default)."""
        if self.config.get("cap", "none") != "threshold":
            return None
        coupled = set(self.coupled_objectives())
        return tuple(
            float(o.threshold) if o.threshold is not None and k not in coupled else NO_CAP
            for k, o in enumerate(self.objectives)
        )

    def thresholds(self) -> np.ndarray:
        """Per-objective success thresholds on per-environment values."""
        return np.array(
            [o.threshold if o.threshold is not None else np.inf for o in self.objectives]
        )

    #: the genome space of box-genome tasks (the default operators below use it)
    space: BoxSpace

    def random_genome(self, rng: np.random.Generator) -> Any:
        """A uniform draw from the genome space (override for other genome kinds)."""
        return self.space.sample(rng)

    def mutate(self, genome: Any, rng: np.random.Generator) -> Any:
        """The paper's mutation (III-E) at the configured per-gene rate."""
        return self.space.mutate(genome, rng, float(self.config["mutation_rate"]))

    # --- simulation ------------------------------------------------------------------------
    @abstractmethod
    def episode(self, genome: Any, env_id: int, rng: np.random.Generator) -> Episode:
        """Simulate ``genome`` in ``env_id`` for ``steps_per_env`` steps, yielding H per step.

        ``rng`` is this evaluation's generator for ``env_id`` (a ``DeferredGenerator``: the
        generator's methods, built on the first draw; ``rng.generator`` is the generator)."""

    def episode_in(
        self,
        genome: Any,
        env_id: int,
        rng: np.random.Generator,
        training_set: Sequence[int],
        done: Mapping[int, Any],
    ) -> Episode:
        """The episode with its context: the whole training set and the extras of every
        environment already simulated for this genome (this evaluation's and known ones).

        Tasks whose objectives couple environments (the arm's categorisation A) yield, per
        step, the amount by which the bound falls once that step is known, with unknown terms
        at their maximum; :meth:`finish_values` then restores the exact per-environment
        values. Everything else just simulates ``env_id``.
        """
        return self.episode(genome, env_id, rng)

    def finish_values(
        self,
        values: dict[int, list[float]],
        extras: Mapping[int, Any],
        training_set: Sequence[int],
    ) -> dict[int, list[float]]:
        """Exact per-environment values once every training environment is simulated."""
        return values

    def replay_contributions(
        self,
        env_id: int,
        steps: Sequence[Sequence[float]],
        extra: Any,
        training_set: Sequence[int],
        done: Mapping[int, Any],
    ) -> Sequence[Sequence[float]]:
        """The per-step contributions a recorded episode (its ``steps`` and returned ``extra``)
        yields when other environments (``done``) ran before it: the counterfactual accounting
        of other orders replays them. Only tasks that couple environments differ from the
        recorded steps."""
        return steps

    def simulated_steps(self, env_id: int, steps: int) -> int:
        """Of the first ``steps`` steps of the episode just run in ``env_id``, how many the
        simulator took. All of them, unless an episode fills its horizon after it ended (the
        gym task after an early termination): those steps count toward the horizon, the bound
        and every variant's cost, but cost no simulation."""
        return steps

    def render_frame(self, width: int, height: int) -> np.ndarray:
        """An RGB image (height x width x 3, uint8) of the current simulation state.

        Only simulated tasks can render; they build their worlds with visual shapes once
        ``self.visual`` is set (visual shapes do not change the dynamics).
        """
        raise BadInput(f"task {self.name} has nothing to render")

    visual: bool = False

    def own_checks(self) -> list[str]:
        """Problems found by checks a task brings beyond the core's contract (e.g. its
        simulator's own checker); ``evo check`` adds them to its report. None by default."""
        return []

    def close(self) -> None:  # noqa: B027 - optional hook, most tasks hold nothing
        """Release simulator resources."""

    # --- genomes on disk and on the wire ---------------------------------------------------
    def encode_genome(self, genome: Any) -> Any:
        """A msgpack/JSON-safe form of a genome (flat float vectors by default)."""
        return [float(x) for x in np.asarray(genome, dtype=np.float64)]

    def decode_genome(self, data: Any) -> Any:
        return np.asarray(data, dtype=np.float64)

    def genome_problem(self, genome: Any) -> str:
        """Why a decoded genome (from a file: ``evo replay``'s best.json) cannot be one of this
        task's, or "". A box genome must have the space's genes, each within its range;
        tasks of other genome kinds say what theirs must be."""
        space = getattr(self, "space", None)
        vector = isinstance(genome, np.ndarray)  # another kind of genome is its task's to check
        if vector and isinstance(space, BoxSpace) and not space.contains(genome):
            return f"not {space.size} genes, each within its range"
        return ""


@runtime_checkable
class CrowdingTask(Protocol):
    """What deterministic crowding (:mod:`evo_iupg.master.crowding`) needs of a task beyond
    :class:`Task`: a growing training set of points, crossover, and a phenotype distance over
    the per-environment outputs each episode returns as its extra."""

    config: dict[str, Any]
    initial_points: int
    generations: int

    def random_genome(self, rng: np.random.Generator) -> Any: ...

    def mutate(self, genome: Any, rng: np.random.Generator) -> Any: ...

    def crossover(self, a: Any, b: Any, rng: np.random.Generator) -> tuple[Any, Any]: ...

    def distance(self, a: Mapping[int, Any], b: Mapping[int, Any]) -> float: ...

    def encode_genome(self, genome: Any) -> Any: ...


def builtin_tasks() -> dict[str, str]:
    """Registered task names -> "module:Class" targets, from the ``evo_iupg.tasks`` entry points."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


_TARGET = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


def load_task_class(name: str) -> type[Task]:
    """Resolve a task by registered name or as ``module:Class``; BadInput names the problem."""
    target = name if ":" in name else builtin_tasks().get(name)
    if target is None:
        known = ", ".join(sorted(builtin_tasks())) or "none registered"
        raise BadInput(f"unknown task '{name}' (known: {known}; or give module:Class)")
    if not _TARGET.match(target):
        raise BadInput(f"task '{name}': give a registered name or module:Class (a dotted module)")
    module_name, _, attr = target.partition(":")
    if ":" in name and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # module:Class from the current directory, as python -m does
    try:
        module = importlib.import_module(module_name)
        cls = getattr(module, attr)
    except (ImportError, AttributeError) as exc:
        source = "" if target == name else f" from {target}"  # a registered name's target
        raise BadInput(f"cannot load task '{name}'{source}: {exc}") from None
    except Exception as exc:  # a user's module may fail on import in any way
        raise BadInput(f"task '{name}': importing {module_name} failed: {exc!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise BadInput(f"task '{name}': {target} is not a Task subclass ({Task.__module__}.Task)")
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise BadInput(f"task '{name}': {target} is abstract (it does not implement {missing})")
    return cls
