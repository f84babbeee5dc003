"""The wire format between master and workers.

Every message is a msgpack map ``{"v": SCHEMA_VERSION, "run": run_id, "kind": kind, "body":
...}``. numpy arrays travel as ``{"__nd__": [dtype, shape, bytes]}`` (exact, any dtype);
integer map keys are allowed. :func:`decode` checks version, run id and kind and raises
:class:`WireError` with a one-line reason; receivers log it, count it and carry on.

Kinds: ``hello`` (worker asks for a job), ``jobs``, ``idle`` (no job yet, ask again), ``done``
(the run is over), ``results`` (a worker's finished jobs: one message per batch of jobs it held,
or one per job when jobs take longer than a batch), ``heartbeat`` (a worker is still on a job),
``front`` (the live bar set), ``config`` (the run's resolved config, for workers), ``failure``
(a worker cannot build the run's task, or a job raised), ``ack`` (the master has the failure),
``current`` (a campaign master's answer to a worker's ``hello`` on the campaign's ``current``
key: the run being served, or that the campaign is finished; the envelope's ``run`` is then the
campaign id). Adding a kind leaves every existing message as it was: the schema version stays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
from evo_iupg.common.core.dominance import check_rule
from evo_iupg.common.core.jobs import Job, Result, StopRecord
from evo_iupg.common.core.task import Task

SCHEMA_VERSION = 6  # 3: jobs travel in batches ("jobs", a hello says how many it wants);
# 4: so do results ("results"); 5: liveliness tokens name a claim under the worker id, and a
# stopped worker says it is leaving ("leaving"); 6: a result says how many steps the simulator
# took per environment ("sim_steps")
KINDS = frozenset(
    {
        "hello",
        "jobs",
        "idle",
        "done",
        "results",
        "heartbeat",
        "front",
        "config",
        "failure",
        "leaving",
        "ack",
        "current",
    }
)
_ND = "__nd__"


class WireError(ValueError):
    """A message that cannot be accepted: malformed, another version, another run, wrong kind."""


#: what reading a malformed body raises: a missing key, a value of the wrong type or shape, an
#: infinity where an integer belongs (int(inf) is an OverflowError)
MALFORMED = (KeyError, TypeError, ValueError, AttributeError, IndexError, OverflowError)


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return {_ND: [obj.dtype.str, list(obj.shape), obj.tobytes()]}
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, tuple | set):
        return list(obj)
    raise TypeError(f"cannot send {type(obj).__name__}")


def _hook(obj: dict) -> Any:
    if _ND in obj and len(obj) == 1:
        dtype, shape, data = obj[_ND]
        return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape).copy()
    return obj


def encode(kind: str, run_id: str, body: Any) -> bytes:
    if kind not in KINDS:
        raise ValueError(f"unknown message kind {kind!r}")
    message = {"v": SCHEMA_VERSION, "run": run_id, "kind": kind, "body": body}
    return msgpack.packb(message, default=_default, use_bin_type=True)


def decode(
    data: bytes, run_id: str, kinds: frozenset[str] | set[str] | None = None
) -> tuple[str, Any]:
    """(kind, body) of a message for ``run_id``; raises WireError naming what is wrong."""
    try:
        message = msgpack.unpackb(bytes(data), object_hook=_hook, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises many types on garbage
        raise WireError(f"malformed message ({type(exc).__name__})") from None
    if not isinstance(message, dict) or not {"v", "run", "kind", "body"} <= message.keys():
        raise WireError("malformed message (not an evo envelope)")
    if not all(isinstance(message[key], t) for key, t in (("v", int), ("run", str), ("kind", str))):
        raise WireError("malformed message (its version, run or kind is not a plain value)")
    if message["v"] != SCHEMA_VERSION:
        raise WireError(f"schema version {message['v']!r}, expected {SCHEMA_VERSION}")
    if message["run"] != run_id:
        raise WireError(f"message for run {message['run']!r}, this is run {run_id!r}")
    kind = message["kind"]
    if kinds is not None and kind not in kinds:
        raise WireError(f"unexpected message kind {kind!r}")
    return kind, message["body"]


# ---------------------------------------------------------------------- payloads
#: what a task whose genomes cannot travel is told
GENOME_ENCODING_ADVICE = (
    "a genome that is not an array of numbers needs its own encode_genome and decode_genome"
)


def genome_as_sent(task: Task, genome: Any) -> Any:
    """The genome a worker decodes from a job that carries ``genome``: encoded by the task,
    through a message and back, decoded by the task. Raises what fails on the way."""
    _, body = decode(encode("jobs", "", {"genome": task.encode_genome(genome)}), "")
    return task.decode_genome(body["genome"])


def job_to_wire(job: Job, genome: Any) -> dict[str, Any]:
    return {
        "job_id": job.job_id,
        "attempt": job.attempt,
        "genome_id": job.genome_id,
        "genome": genome,
        "epoch": job.epoch,
        "base": job.base,
        "envs": list(job.envs),
        "training_set": list(job.training_set),
        "known": {int(k): [float(x) for x in v] for k, v in job.known.items()},
        "known_extras": {int(k): v for k, v in job.known_extras.items()},
        "bar": np.ascontiguousarray(job.bar, dtype=np.float64),
        "stoppable": job.stoppable,
        "kind": job.kind,
        "front_version": job.front_version,
        "issuer": job.issuer,
        "rule": job.rule,
        "orders": {name: list(order) for name, order in job.orders.items()},
    }


def job_from_wire(body: dict[str, Any], decode_genome: Any) -> Job:
    try:
        return Job(
            job_id=int(body["job_id"]),
            genome_id=int(body["genome_id"]),
            genome=decode_genome(body["genome"]),
            epoch=int(body["epoch"]),
            base=int(body["base"]),
            envs=tuple(int(e) for e in body["envs"]),
            training_set=tuple(int(e) for e in body["training_set"]),
            known={int(k): [float(x) for x in v] for k, v in body["known"].items()},
            known_extras={int(k): v for k, v in body.get("known_extras", {}).items()},
            bar=np.asarray(body["bar"], dtype=np.float64),
            stoppable=bool(body["stoppable"]),
            attempt=int(body["attempt"]),
            kind=str(body["kind"]),
            front_version=int(body["front_version"]),
            issuer=str(body["issuer"]),
            rule=check_rule(str(body["rule"])),
            orders={str(k): tuple(int(e) for e in v) for k, v in body["orders"].items()},
        )
    except MALFORMED as exc:
        raise WireError(f"malformed job ({type(exc).__name__}: {exc})") from None


def result_to_wire(result: Result) -> dict[str, Any]:
    stop = result.stopped
    return {
        "job_id": result.job_id,
        "attempt": result.attempt,
        "genome_id": result.genome_id,
        "epoch": result.epoch,
        "base": result.base,
        "envs": list(result.envs),
        "values": {int(k): [float(x) for x in v] for k, v in result.values.items()},
        "steps": {int(k): int(v) for k, v in result.steps.items()},
        "stopped": None
        if stop is None
        else {"env": stop.env, "step": stop.step, "reason": stop.reason, "bound": stop.bound},
        "first_dominated": None if result.first_dominated is None else list(result.first_dominated),
        "steps_per_env": result.steps_per_env,
        "extras": {int(k): v for k, v in result.extras.items()},
        "wall_s": result.wall_s,
        "cpu_s": result.cpu_s,
        "worker": result.worker,
        "issuer": result.issuer,
        "steps_by_order": {str(k): int(v) for k, v in result.steps_by_order.items()},
        "sim_steps": {int(k): int(v) for k, v in result.sim_steps.items()},
    }


def result_from_wire(body: dict[str, Any]) -> Result:
    try:
        stop = body["stopped"]
        fd = body["first_dominated"]
        return Result(
            job_id=int(body["job_id"]),
            attempt=int(body["attempt"]),
            genome_id=int(body["genome_id"]),
            epoch=int(body["epoch"]),
            base=int(body["base"]),
            envs=tuple(int(e) for e in body["envs"]),
            values={int(k): [float(x) for x in v] for k, v in body["values"].items()},
            steps={int(k): int(v) for k, v in body["steps"].items()},
            stopped=None
            if stop is None
            else StopRecord(
                int(stop["env"]),
                int(stop["step"]),
                str(stop["reason"]),
                [float(x) for x in stop["bound"]],
            ),
            first_dominated=None if fd is None else (int(fd[0]), int(fd[1])),
            steps_per_env=int(body["steps_per_env"]),
            extras={int(k): v for k, v in body["extras"].items()},
            wall_s=float(body["wall_s"]),
            cpu_s=float(body["cpu_s"]),
            worker=str(body["worker"]),
            issuer=str(body["issuer"]),
            steps_by_order={str(k): int(v) for k, v in body["steps_by_order"].items()},
            sim_steps={int(k): int(v) for k, v in body["sim_steps"].items()},
        )
    except MALFORMED as exc:
        raise WireError(f"malformed result ({type(exc).__name__}: {exc})") from None


def results_to_wire(results: list[Result]) -> dict[str, Any]:
    return {"results": [result_to_wire(r) for r in results]}


def results_from_wire(body: Any) -> tuple[list[Result], list[WireError]]:
    """The results of a ``results`` message, and what was wrong with each malformed one: a bad
    entry costs only itself, the others are used."""
    try:
        items = list(body["results"])
    except MALFORMED as exc:
        return [], [WireError(f"malformed results ({type(exc).__name__}: {exc})")]
    results: list[Result] = []
    errors: list[WireError] = []
    for item in items:
        try:
            results.append(result_from_wire(item))
        except WireError as err:
            errors.append(err)
    return results, errors


@dataclass(frozen=True)
class CampaignState:
    """What a campaign master says on ``current``: the run id being served (None between runs),
    whether the campaign is finished, and the master's incarnation (a random id per process, so
    that a worker tells a run served again by a restarted master from one it saw end)."""

    run_id: str | None
    finished: bool
    incarnation: str
    position: int = 0  # the run's number in the campaign (1-based; 0 between runs)
    total: int = 0


def campaign_state_to_wire(state: CampaignState) -> dict[str, Any]:
    return {
        "run_id": state.run_id,
        "finished": state.finished,
        "incarnation": state.incarnation,
        "position": state.position,
        "total": state.total,
    }


def campaign_state_from_wire(body: Any) -> CampaignState:
    try:
        run_id = body["run_id"]
        if run_id is not None and (
            not isinstance(run_id, str) or not run_id or set("/*$?#") & set(run_id)
        ):
            raise ValueError(f"bad run id {run_id!r}")
        finished = body["finished"]
        if not isinstance(finished, bool) or (finished and run_id is not None):
            raise ValueError(f"finished {finished!r} with run {run_id!r}")
        return CampaignState(
            run_id=run_id,
            finished=finished,
            incarnation=str(body["incarnation"]),
            position=int(body["position"]),
            total=int(body["total"]),
        )
    except MALFORMED as exc:
        raise WireError(f"malformed campaign state ({type(exc).__name__}: {exc})") from None
