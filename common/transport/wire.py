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

Each kind has one typed definition here (:class:`Hello`, :class:`Jobs`, :class:`Idle`,
:class:`Done`, :class:`Results`, :class:`Heartbeat`, :class:`Front`, :class:`Config`,
:class:`Failure`, :class:`Leaving`, :class:`Ack`, :class:`CampaignState`); peers build
messages with :func:`pack` and read them with :func:`unpack`, the one validating decoder, so a
malformed body of any kind is one :class:`WireError` (one counted drop), never a failure later.

Why frozen dataclasses and not msgspec Structs: msgspec is not installed here and would be a
new dependency for the offline image build (deploy/build-image.sh installs from a wheelhouse),
while the envelope, the numpy arrays and the one-result-costs-only-itself rule of a batch need
their own code either way; the field checks are a dozen lines (:func:`_checked`). A dataclass's
body is the map of its fields in their order, a field left out while it holds its default, so
every message's bytes are those the hand-built maps had: the schema version stays.
"""

from __future__ import annotations

import types
import typing
from dataclasses import MISSING, dataclass, fields
from typing import Any, ClassVar, Protocol, Self, TypeVar

import msgpack
import numpy as np
from evo_iupg.common.core.dominance import check_rule
from evo_iupg.common.core.jobs import Job, Result, StopRecord
from evo_iupg.common.core.spec import RunSpec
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
        message = Results.from_body(body)
    except MALFORMED as exc:
        return [], [WireError(f"malformed results ({type(exc).__name__}: {exc})")]
    return message.read()


def _read_each(entries: tuple[Any, ...], read: Any) -> tuple[list[Any], list[WireError]]:
    """What ``read`` makes of each entry, and the WireError of each it refused."""
    good: list[Any] = []
    errors: list[WireError] = []
    for entry in entries:
        try:
            good.append(read(entry))
        except WireError as err:
            errors.append(err)
    return good, errors


@dataclass(frozen=True)
class CampaignState:
    """What a campaign master says on ``current``: the run id being served (None between runs),
    whether the campaign is finished, and the master's incarnation (a random id per process, so
    that a worker tells a run served again by a restarted master from one it saw end)."""

    KIND: ClassVar[str] = "current"
    run_id: str | None
    finished: bool
    incarnation: str
    position: int = 0  # the run's number in the campaign (1-based; 0 between runs)
    total: int = 0

    def to_body(self) -> dict[str, Any]:
        return campaign_state_to_wire(self)

    @classmethod
    def from_body(cls, body: Any) -> CampaignState:
        return campaign_state_from_wire(body)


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


# ---------------------------------------------------------------------- messages
class Message(Protocol):
    """A message of one kind: its body as sent, and back."""

    KIND: ClassVar[str]

    def to_body(self) -> Any: ...

    @classmethod
    def from_body(cls, body: Any) -> Self: ...


M = TypeVar("M", bound=Message)


def pack(message: Message, run_id: str) -> bytes:
    """The bytes of ``message`` for run (or campaign) ``run_id``."""
    return encode(message.KIND, run_id, message.to_body())


def unpack(data: bytes, run_id: str, *expect: type[M]) -> M:
    """The message ``data`` holds, of one of the kinds ``expect``; raises WireError naming what
    is wrong (the envelope, the kind, or any field of the body)."""
    by_kind = {cls.KIND: cls for cls in expect}
    kind, body = decode(data, run_id, by_kind.keys())
    try:
        return by_kind[kind].from_body(body)
    except WireError:
        raise
    except MALFORMED as exc:
        raise WireError(f"malformed {kind} ({type(exc).__name__}: {exc})") from None


def _allowed(hint: Any) -> tuple[Any, ...]:
    return typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)


def _checked(name: str, value: Any, hint: Any) -> Any:
    """``value`` if it is of the field's type: ints are ints (not bools, not floats: an
    infinity or 2.5 where a job id belongs is refused here, not met later)."""
    for allowed in _allowed(hint):
        if allowed is type(None) and value is None:
            return value
        if allowed is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if allowed in (str, np.ndarray) and isinstance(value, allowed):
            return value
    raise TypeError(f"{name} {value!r:.60} is not {getattr(hint, '__name__', hint)}")


class FieldsBody:
    """A message whose body is the map of its dataclass fields, in their order; a field that
    holds its default is left out (a reader takes the default for a missing one), so a body
    is what it was when the field was added."""

    KIND: ClassVar[str]

    def to_body(self) -> dict[str, Any]:
        body = {}
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if f.default is MISSING or value != f.default:
                body[f.name] = value
        return body

    @classmethod
    def from_body(cls, body: Any) -> Self:
        if not isinstance(body, dict):
            raise TypeError(f"a {cls.KIND} body is a map, not {type(body).__name__}")
        hints = typing.get_type_hints(cls)
        values = {}
        for f in fields(cls):  # type: ignore[arg-type]
            if f.name in body:
                values[f.name] = _checked(f.name, body[f.name], hints[f.name])
            elif f.default is MISSING:
                raise KeyError(f.name)
        return cls(**values)


@dataclass(frozen=True)
class Hello(FieldsBody):
    """A worker's job request on ``next`` (``want``: how many jobs), or its greeting on
    ``config`` and on a campaign's ``current`` (``want`` None: it asks for no jobs)."""

    KIND: ClassVar[str] = "hello"
    worker: str
    want: int | None = None


@dataclass(frozen=True)
class Idle(FieldsBody):
    """No job yet: ask again."""

    KIND: ClassVar[str] = "idle"


@dataclass(frozen=True)
class Done(FieldsBody):
    """The run is over."""

    KIND: ClassVar[str] = "done"
    stop_reason: str | None


@dataclass(frozen=True)
class Ack(FieldsBody):
    """The master has the failure (or leaving) report."""

    KIND: ClassVar[str] = "ack"


@dataclass(frozen=True)
class Heartbeat(FieldsBody):
    """A worker is still on a job (it extends the leases of all of its jobs)."""

    KIND: ClassVar[str] = "heartbeat"
    worker: str
    job_id: int
    attempt: int


@dataclass(frozen=True, eq=False)
class Front(FieldsBody):
    """The live bar set: an F x K matrix of float64, of one epoch, base and version, stamped
    with the issuing master's id ("" from a master that stamped none)."""

    KIND: ClassVar[str] = "front"
    epoch: int
    base: int
    version: int
    matrix: np.ndarray
    issuer: str = ""

    @classmethod
    def from_body(cls, body: Any) -> Self:
        front = super().from_body(body)
        if front.matrix.ndim != 2:
            raise ValueError(f"a front is a matrix, not of shape {front.matrix.shape}")
        object.__setattr__(front, "matrix", front.matrix.astype(np.float64, copy=False))
        return front


@dataclass(frozen=True)
class Failure(FieldsBody):
    """A worker cannot build the run's task (no job), or a job raised on it."""

    KIND: ClassVar[str] = "failure"
    worker: str
    job_id: int | None
    attempt: int | None
    genome_id: int | None
    error: str

    @classmethod
    def of(cls, worker: str, job: Job | None, error: str) -> Failure:
        if job is None:
            return cls(worker, None, None, None, error)
        return cls(worker, job.job_id, job.attempt, job.genome_id, error)


@dataclass(frozen=True)
class Leaving(FieldsBody):
    """A worker was stopped (Ctrl-C, SIGTERM) and goes."""

    KIND: ClassVar[str] = "leaving"
    worker: str


@dataclass(frozen=True)
class Batch:
    """A list of entries under the key that names the kind; each entry is read on its own
    (``read``): a bad one costs only itself, the others are used."""

    KIND: ClassVar[str]
    entries: tuple[Any, ...]

    def to_body(self) -> dict[str, Any]:
        return {self.KIND: list(self.entries)}

    @classmethod
    def from_body(cls, body: Any) -> Self:
        items = body[cls.KIND]
        if not isinstance(items, list):
            raise TypeError(f"{cls.KIND} is a list, not {type(items).__name__}")
        return cls(tuple(items))


@dataclass(frozen=True)
class Jobs(Batch):
    """A batch of jobs."""

    KIND: ClassVar[str] = "jobs"

    @classmethod
    def of(cls, jobs: list[Job], encode_genome: Any) -> Jobs:
        return cls(tuple(job_to_wire(job, encode_genome(job.genome)) for job in jobs))

    def read(self, decode_genome: Any) -> tuple[list[Job], list[WireError]]:
        return _read_each(self.entries, lambda entry: job_from_wire(entry, decode_genome))


@dataclass(frozen=True)
class Results(Batch):
    """A worker's finished jobs."""

    KIND: ClassVar[str] = "results"

    @classmethod
    def of(cls, results: list[Result]) -> Results:
        return cls(tuple(result_to_wire(r) for r in results))

    def read(self) -> tuple[list[Result], list[WireError]]:
        return _read_each(self.entries, result_from_wire)


@dataclass(frozen=True)
class Config:
    """The run's spec, for workers to build the task from."""

    KIND: ClassVar[str] = "config"
    spec: RunSpec

    def to_body(self) -> dict[str, Any]:
        return self.spec.to_json()

    @classmethod
    def from_body(cls, body: Any) -> Config:
        return cls(RunSpec.from_json(body))
