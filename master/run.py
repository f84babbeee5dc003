"""Setting up a run (task, config, search) and driving it serially in-process."""

from __future__ import annotations

import json
import signal
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.config import read_config_file, resolve
from evo_iupg.common.core.errors import BadInput, ForcedStop, RunFailed, debugging, one_line
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.rng import master_rng
from evo_iupg.common.core.signals import stop_signals
from evo_iupg.common.core.spec import RunSpec
from evo_iupg.common.core.task import CrowdingTask, Task, load_task_class
from evo_iupg.common.transport.wire import GENOME_ENCODING_ADVICE, genome_as_sent
from evo_iupg.master.crowding import DeterministicCrowding
from evo_iupg.master.pareto_ga import ParetoShapingGA
from evo_iupg.master.progress import Progress
from evo_iupg.master.rundir import RunDir, json_default, path_safe, read_checkpoint
from evo_iupg.master.search import Budget, Search


def resolve_spec(
    task_name: str,
    preset: str,
    stopping: str,
    config_file: Path | None,
    assignments: dict[str, str],
    seed: int | None,
) -> RunSpec:
    """Validate everything a user gave; raises BadInput with a one-line reason."""
    task_cls = load_task_class(task_name)
    try:
        stop = Stopping.parse(stopping)
    except ValueError:
        raise BadInput(
            f"--stopping: {stopping!r} is not one of both, within, between, none"
        ) from None
    layers: list[dict[str, Any]] = []
    if config_file is not None:
        layers.append(read_config_file(config_file))
    layers.append(dict(assignments))
    if seed is not None:
        layers.append({"seed": seed})
    config = resolve(task_cls.config_fields(), task_cls.presets, preset, layers)
    return RunSpec(task_name, preset, stop, config)


def spec_from_run_dir(run_dir: Path) -> RunSpec:
    """The spec a run directory was started with (its config.json)."""
    from evo_iupg.master.rundir import CONFIG, read_json

    path = Path(run_dir) / CONFIG
    stored = read_json(path)
    try:
        cls = load_task_class(stored["task"])
        # a key added since the run was made takes its default, as the run behaved before it
        config = {key: f.default for key, f in cls.config_fields().items()} | stored["config"]
        return RunSpec(stored["task"], stored["preset"], Stopping.parse(stored["stopping"]), config)
    except (ValueError, KeyError, TypeError) as exc:
        raise BadInput(f"{path}: unusable run config ({type(exc).__name__}: {exc})") from None


class StopRequest:
    """While active, a stop signal (:func:`stop_signals`: Ctrl-C, SIGTERM, SIGHUP) only sets
    :attr:`requested`; the run's loop reads it between steps, so the checkpoint written on the
    way out is never of a state torn in the middle of a tell. A second signal raises
    :class:`ForcedStop`. Outside the main thread, where signals cannot be caught, it does
    nothing."""

    #: the signal that last asked this process to stop, if any (the command's exit code is
    #: 128 + it, as a shell reports a process the signal ended)
    received: int | None = None
    #: whether a second signal stopped it at once (ForcedStop)
    forced: bool = False

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for signum in stop_signals():
                self._previous[signum] = signal.signal(signum, self._on_signal)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()

    def _on_signal(self, signum: int, frame: Any) -> None:
        StopRequest.received = signum
        if self.requested:
            StopRequest.forced = True
            raise ForcedStop
        self.requested = True

    @staticmethod
    def interrupt_on_stop_signals() -> None:
        """Outside a run's loop, SIGTERM and SIGHUP stop the command as Ctrl-C does:
        checkpoint, summary and best genome written, and the run resumes with --resume."""
        if threading.current_thread() is threading.main_thread():
            for signum in stop_signals():
                if signum != signal.SIGINT:
                    signal.signal(signum, _as_ctrl_c)


def _as_ctrl_c(signum: int, frame: Any) -> None:
    StopRequest.received = signum
    raise KeyboardInterrupt


def build(spec: RunSpec) -> tuple[Task, Search]:
    task = checked_task(spec)
    rng = master_rng(spec.seed)
    budget = Budget.from_config(spec.config)
    order = spec.config["order"]
    account_orders = not (spec.stopping.within or spec.stopping.between)
    population = int(spec.config["population"])
    if task.algorithm == "crowding":
        return task, DeterministicCrowding(task, rng, population, budget, order, account_orders)
    rule = spec.config["dominance"]
    return task, ParetoShapingGA(task, rng, population, budget, order, rule, account_orders)


def discards_failed_genomes(spec: RunSpec) -> bool:
    """Does the run go on without a genome whose evaluation keeps failing (``on_failure``)?"""
    return spec.config.get("on_failure") == "discard"


def checked_task(spec: RunSpec) -> Task:
    """The run's task, once it and its search accept the config: everything :func:`build`
    would refuse (BadInput), found without building the population, so that a campaign
    can check its whole plan before it runs anything."""
    task = load_task_class(spec.task_name)(spec.config)
    try:
        _check_genome_encoding(task, spec.task_name)
        if task.algorithm == "crowding":
            if int(spec.config["population"]) % 2:
                raise BadInput("config key 'population': deterministic crowding needs an even size")
            if not isinstance(task, CrowdingTask):
                raise BadInput(f"task {spec.task_name}: crowding needs crossover and distance")
            _check_crowding_task(task, spec.task_name)
        elif task.algorithm != "pareto":
            raise BadInput(f"task {spec.task_name}: unknown algorithm {task.algorithm!r}")
    except BaseException:
        task.close()  # a campaign checking its plan goes on to the next run
        raise
    return task


def _check_genome_encoding(task: Task, name: str) -> None:
    """A genome goes to workers, best.json and checkpoints as ``encode_genome`` makes it: a
    task whose genomes cannot be encoded would fail there, after the run (its own generator:
    the run's is untouched)."""
    try:
        genome = task.random_genome(np.random.default_rng(0))
        json.dumps(task.encode_genome(genome), default=json_default)  # as best.json has it
        genome_as_sent(task, genome)
    except Exception as exc:
        raise BadInput(
            f"task {name}: a random genome cannot be encoded ({one_line(exc)}); "
            f"{GENOME_ENCODING_ADVICE}"
        ) from None


def _check_crowding_task(task: Any, name: str) -> None:
    """What deterministic crowding assumes of its task: one objective (a child is compared
    with its parent on it), and environments 0, 1, ... for the points it adds in turn."""
    if len(task.objectives) != 1:
        raise BadInput(
            f"task {name}: deterministic crowding takes one objective (e.g. -error with hmax 0), "
            f"not {len(task.objectives)}"
        )
    needed = int(task.initial_points) + int(task.generations) - 1
    if tuple(task.environments)[:needed] != tuple(range(needed)):
        raise BadInput(
            f"task {name}: crowding uses points 0..{needed - 1} (initial_points + generations - 1"
            f" = {needed}); the task's environments are {_ids(task.environments)}"
        )


def _ids(envs: Any) -> str:
    envs = tuple(envs)
    return str(list(envs)) if len(envs) <= 6 else f"{len(envs)} from {envs[0]}"


def summary(spec: RunSpec, search: Search, dropped_messages: int = 0) -> dict[str, Any]:
    c = search.counters
    return {
        "task": spec.task_name,
        "preset": spec.preset,
        "seed": spec.seed,
        "stopping": spec.stopping.name,
        "success": search.success,
        "stop_reason": search.stop_reason,
        "objective_names": [o.name for o in search.task.objectives],
        "evaluations": c.evaluations,
        "stopped_evaluations": c.stopped_evaluations,
        "steps_simulated": c.steps_simulated,
        "steps_by_variant": dict(c.steps_by_variant),
        "envs_by_variant": dict(c.envs_by_variant),
        "steps_by_order": dict(c.steps_by_order),
        # the steps the simulator took (an episode that ended early fills its horizon's steps
        # without stepping), and per variant where every evaluation ran in full
        "simulator_steps": c.__dict__.get("sim_steps_simulated", c.steps_simulated),
        "simulator_steps_by_variant": c.__dict__.get("sim_steps_by_variant"),
        search.milestones_key: list(search.milestones),
        "training_set": list(search.training_set),
        "front_history_sha256": search.front_history_sha256,
        "front_history_sha256_at": {str(n): h for n, h in sorted(search.history_at.items())},
        "requeued_jobs": c.requeued_jobs,
        "late_results_taken": c.late_results_taken,
        "discarded_genomes": c.discarded_genomes,
        "void_stops": c.void_stops,
        "void_steps": c.__dict__.get("void_steps", 0),
        # every budget the run ran under, as `evo run --resume DIR --set budget.*` changed it
        "budget_changes": list(search.__dict__.get("budget_changes", [])),
        "dropped_messages": dropped_messages,
        "dropped_results": c.unknown_results + c.discarded_results,
        "wall_s": search.wall_s(),
        "cpu_s": search.cpu_s(),
    }


def default_out_dir(spec: RunSpec) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{path_safe(spec.task_name)}-s{spec.seed}-{spec.stopping.name}-{stamp}"


def restore_search(
    spec: RunSpec, state: dict[str, Any], rundir: RunDir, **resume: Any
) -> tuple[Task, Search]:
    """The search of a checkpoint, with its task rebuilt and the log cut back to match it.

    Logs a ``resume`` event (with the ``resume`` fields) and then a ``requeue`` event (why
    ``resumed``) for every job that was in flight at the checkpoint, which is issued again: the
    log accounts for every retry, as it does for a lost worker's. A finished run logs
    neither."""
    if state["spec"]["task"] != spec.task_name:
        raise BadInput(
            f"--resume {rundir.path}: the checkpoint is of task {state['spec']['task']}, "
            f"not {spec.task_name}"
        )
    if differs := _other_run(state["spec"], spec.to_json()):
        raise BadInput(f"--resume {rundir.path}: the checkpoint is of another run ({differs})")
    task, _ = build(spec)
    search: Search = state["search"]
    search.attach(task)
    rundir.truncate_events(state["events_offset"])
    if extended_budget(search, state["spec"], spec):
        rundir.write_config(spec.to_json())  # the budget it runs under now; the summary has both
    if search.done:  # a finished run resumed: nothing runs again, so nothing more is logged
        return task, search
    search.events.append({"type": "resume", "evaluations": search.counters.evaluations, **resume})
    holders = state.get("holders") or {}  # distributed runs: who held each job then
    for job_id in list(search.jobs):  # in flight at the checkpoint: issue again
        search.requeue(job_id, "resumed", holders.get(job_id))
    search.stop_reason = ""  # an interrupted run is running again
    return task, search


#: the keys ``evo run --resume DIR --set`` may change: a run that ended on its budget goes on
BUDGET_KEYS = ("budget.evaluations", "budget.steps", "budget.wall_s", "budget.cpu_s")


def extended_budget(search: Search, saved: dict[str, Any], spec: RunSpec) -> dict[str, Any]:
    """Give ``search`` the budget of ``spec`` where it differs from the checkpoint's
    (``saved``: its spec); returns what changed ({} if nothing). A run that ended on a budget
    runs on under the new one; one that met its goal has nothing to extend."""
    before = {k: (saved.get("config") or {}).get(k) for k in BUDGET_KEYS}
    after = {k: spec.config[k] for k in BUDGET_KEYS}
    if all(_as_stored(before[k]) == _as_stored(after[k]) for k in BUDGET_KEYS):
        return {}
    if search.done and not search.stop_reason.startswith("budget."):
        raise BadInput(
            f"the run ended by {search.stop_reason or 'its goal'}: a larger budget has "
            "nothing to run"
        )
    search.budget = Budget.from_config(spec.config)
    if search.done and not search.budget.exhausted(
        search.counters, search.wall_s(), search.cpu_s()
    ):
        search.done, search.stop_reason = False, ""
    change = {"evaluations": search.counters.evaluations, "from": before, "to": after}
    search.__dict__.setdefault("budget_changes", []).append(change)
    search.events.append({"type": "budget_extended", **change})
    return change


def _other_run(saved: dict[str, Any], mine: dict[str, Any]) -> str:
    """What tells the run a checkpoint was written by from the run directory's (its
    config.json), or "": a checkpoint copied in from another run must not go on under this
    one's name. Config keys one of them lacks (added to the task since) are not compared, nor
    are budgets (``evo run --resume DIR --set budget.*`` extends a run)."""
    for key in ("preset", "stopping"):
        if saved.get(key) != mine[key]:
            return f"{key} {saved.get(key)!r}, not {mine[key]!r}"
    theirs, ours = saved.get("config") or {}, mine["config"]
    for key in sorted((set(theirs) & set(ours)) - set(BUDGET_KEYS)):
        if _as_stored(theirs[key]) != _as_stored(ours[key]):
            return f"config key {key!r} {theirs[key]!r}, not {ours[key]!r}"
    return ""


def _as_stored(value: Any) -> str:
    """A config value as config.json holds it: a tuple and a list, or a numpy scalar and a
    float, compare alike."""
    return json.dumps(value, sort_keys=True, default=json_default)


def run_serial(
    spec: RunSpec, out: Path, show_progress: bool = True, resume: bool = False
) -> dict[str, Any]:
    """Master and evaluator in one process, synchronous: the deterministic mode. Checkpoints
    every ``checkpoint_s``; with ``resume`` it continues the run in ``out`` from its last one.
    From the moment it holds the run directory a stop signal only asks the run to stop: the
    loop's first look writes the checkpoint, summary and best genome, however early."""
    built = None if resume else build(spec)  # bad config fails here, before the run directory
    with StopRequest() as stop:
        if built is None:
            rundir = RunDir(out, resume=True)
            try:
                task, search = restore_search(spec, read_checkpoint(out), rundir)
            except BaseException:
                rundir.close()
                raise
        else:
            task, search = built
            try:
                rundir = RunDir(out)
            except BaseException:
                task.close()
                raise
            rundir.write_config(spec.to_json())
        return _drive_serial(spec, task, search, rundir, stop, show_progress)


def _drive_serial(
    spec: RunSpec, task: Task, search: Search, rundir: RunDir, stop: StopRequest, show: bool
) -> dict[str, Any]:
    """The serial run's loop, to its end; its files on the way out, however it ends."""
    every = float(spec.config["checkpoint_s"])
    next_checkpoint = time.monotonic() + every

    def checkpoint() -> None:
        rundir.log(search.drain_events())
        rundir.write_checkpoint(
            {
                "spec": spec.to_json(),
                "run_id": "",
                "search": search,
                "events_offset": rundir.events_size(),
                "counters": None,
            }
        )

    progress = Progress(spec, enabled=show)
    failure = ""
    try:
        with progress:
            while not search.done:
                if stop.requested:
                    raise KeyboardInterrupt  # between steps: the state is whole
                job = search.ask()
                if job is None:
                    raise RuntimeError("serial run has no job to evaluate but is not done")
                try:
                    result = evaluate(task, job, spec.seed, spec.stopping)
                except Exception as exc:  # the task's code raised, as a worker would report
                    failure = _evaluation_failed(search, job, exc, discards_failed_genomes(spec))
                    if failure:
                        break
                    rundir.log(search.drain_events())
                    continue
                search.tell(result)
                rundir.log(search.drain_events())
                progress.update(search)
                if time.monotonic() >= next_checkpoint:
                    checkpoint()
                    next_checkpoint = time.monotonic() + every
    except ForcedStop:
        raise  # the state may be torn: the last checkpoint stays as it is
    except KeyboardInterrupt:
        search.stop_reason = "interrupted"
        checkpoint()
        raise
    else:
        checkpoint()  # a finished run resumes to its summary at once
    finally:
        rundir.log(search.drain_events())
        result = summary(spec, search)
        rundir.write_summary(result)
        rundir.write_best(search.best())
        rundir.close()
        task.close()
    if failure:
        raise RunFailed(f"{failure} (checkpoint in {rundir.path})")
    return result


def _evaluation_failed(search: Search, job: Job, exc: Exception, discard: bool) -> str:
    """Log a failed evaluation as a worker's failure is logged; with ``discard`` give up on
    its genome and return "" if the search can go on, else say why the run stops: in one
    process an evaluation is deterministic, so a retry would fail alike. The job stays in
    flight, so ``--resume`` (once the task is mended) evaluates it again."""
    if debugging():
        traceback.print_exc()
    error = one_line(exc)
    search.events.append(
        {"type": "failure", "worker": "local", "job_id": job.job_id, "error": error}
    )
    failed = f"the evaluation of genome {job.genome_id} failed, as job {job.job_id}: {error}"
    if discard:
        search.discard(job.job_id, error)
        stuck = search.stuck()
        if not stuck:
            return ""
        failed = stuck
    search.stop_reason = "failed"
    return failed
