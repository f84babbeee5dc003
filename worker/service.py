"""``evo-worker``: pull jobs from a master over Zenoh, evaluate them, send results back.

The worker is a Zenoh client: it holds a liveliness token (the master requeues its jobs when
the token goes), pulls one job at a time with ``get`` on the master's queryable (so each job
reaches exactly one worker), and while evaluating polls a depth-1 ring channel for the newest
front of the job's epoch and base, between steps and without blocking: stopping uses the live
front. A heartbeat at most every ``heartbeat_s`` keeps the job's lease alive. When the master
goes away the worker keeps asking; Zenoh reconnects by itself when it comes back.

Failures are the master's to judge, so the worker tells it (a ``failure`` query, answered with
an ``ack``: delivered before the worker goes on or exits): a task this worker cannot build (a
missing optional extra, say) ends the worker with a one-line error; a job that raises is
reported and the worker takes the next one.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import StepHook, evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.task import Task, load_task_class
from evo_iupg.common.transport.session import Keys, open_session
from evo_iupg.common.transport.wire import (
    WireError,
    decode,
    encode,
    job_from_wire,
    result_to_wire,
)

log = logging.getLogger("evo.worker")

REPLY_KINDS = frozenset({"job", "idle", "done"})


@dataclass
class WorkerStats:
    jobs: int = 0
    dropped_messages: int = 0
    busy_s: float = 0.0
    started: float = 0.0
    failed_jobs: int = 0
    first_job: float = 0.0  # perf_counter when the first job started evaluating
    last_job: float = 0.0  # ... and when the last one's result was sent

    @property
    def active_s(self) -> float:
        return self.last_job - self.first_job


class Worker:
    def __init__(
        self,
        keys: Keys,
        config: zenoh.Config,
        worker_id: str | None = None,
        get_timeout_s: float = 10.0,
        heartbeat_s: float = 1.0,
        max_idle_s: float = 0.0,
        prefetch: bool = True,
    ) -> None:
        self.keys = keys
        self.prefetch = prefetch
        self.worker_id = worker_id or f"{socket.gethostname()}-{os.getpid()}"
        self.get_timeout_s = get_timeout_s
        self.heartbeat_s = heartbeat_s
        self.max_idle_s = max_idle_s
        self.session = self._open(config)
        self.stats = WorkerStats(started=time.perf_counter())
        self._token = self.session.liveliness().declare_token(keys.worker(self.worker_id))
        self._front = self.session.declare_subscriber(keys.front, zenoh.handlers.RingChannel(1))
        self._task: Task | None = None
        self._spec: dict[str, Any] | None = None

    # ------------------------------------------------------------------ plumbing
    def _open(self, config: zenoh.Config) -> zenoh.Session:
        """Open the client session, waiting for the master to come up if it is not yet."""
        give_up = time.monotonic() + self.max_idle_s if self.max_idle_s else None
        delay = 0.05
        while True:
            try:
                return open_session(config)
            except BadInput:
                if give_up is not None and time.monotonic() > give_up:
                    raise
                time.sleep(delay)
                delay = min(1.0, delay * 2)

    def close(self) -> None:
        if self._task is not None:
            self._task.close()
        self.session.close()

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drop(self, what: str, err: Exception) -> None:
        self.stats.dropped_messages += 1
        log.warning("dropped %s: %s", what, err)

    def _request(self, key: str, payload: bytes) -> Any:
        """Send a request; the replies are collected later (the get does not block)."""
        # the reply (the job) travels with the query's QoS: BLOCK, never dropped under load
        return self.session.get(
            key,
            payload=payload,
            timeout=self.get_timeout_s,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def _receive(self, replies: Any, kinds: frozenset[str]) -> tuple[str, Any] | None:
        """The first acceptable reply; None when nobody answered in time."""
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                return decode(reply.ok.payload.to_bytes(), self.keys.run_id, kinds)
            except WireError as err:
                self._drop("reply", err)
        return None

    def _ask(self, key: str, kinds: frozenset[str], payload: bytes) -> tuple[str, Any] | None:
        return self._receive(self._request(key, payload), kinds)

    def _ensure_task(self) -> bool:
        if self._task is not None:
            return True
        hello = encode("hello", self.keys.run_id, {"worker": self.worker_id})
        answer = self._ask(self.keys.config, frozenset({"config"}), hello)
        if answer is None:
            return False
        spec = answer[1]
        try:
            self._stopping = Stopping.parse(spec["stopping"])
            self._seed = int(spec["config"]["seed"])
            task_name, config = str(spec["task"]), spec["config"]
        except (BadInput, KeyError, TypeError, ValueError) as err:
            self._drop("config", err)
            return False
        try:
            self._task = load_task_class(task_name)(config)
        except BadInput as err:  # this worker cannot run this task: say so and stop
            self._report_failure(None, str(err))
            raise BadInput(f"worker {self.worker_id} cannot run task {task_name}: {err}") from None
        self._spec = spec
        log.info("worker %s: task %s, stopping %s", self.worker_id, spec["task"], spec["stopping"])
        return True

    # ---------------------------------------------------------------------- loop
    def run(self, max_jobs: int = 0) -> int:
        """Work until the master says the run is done (returns jobs evaluated)."""
        idle_since = time.perf_counter()
        backoff = 0.05
        prefetched: Any = None
        while True:
            if not self._ensure_task():
                if self.max_idle_s and time.perf_counter() - idle_since > self.max_idle_s:
                    return self.stats.jobs
                time.sleep(backoff)
                backoff = min(1.0, backoff * 2)
                continue
            hello = encode("hello", self.keys.run_id, {"worker": self.worker_id})
            # with prefetch the request for the next job is on its way while this one runs,
            # so the master's round trip hides behind the evaluation
            pending = prefetched if prefetched is not None else self._request(self.keys.next, hello)
            prefetched = None
            answer = self._receive(pending, REPLY_KINDS)
            if answer is None or answer[0] == "idle":
                if self.max_idle_s and time.perf_counter() - idle_since > self.max_idle_s:
                    return self.stats.jobs
                if answer is None:
                    time.sleep(backoff)
                    backoff = min(1.0, backoff * 2)
                continue
            backoff = 0.05
            kind, body = answer
            if kind == "done":
                return self.stats.jobs
            assert self._task is not None
            try:
                job = job_from_wire(body, self._task.decode_genome)
            except WireError as err:
                self._drop("job", err)
                continue
            last = bool(max_jobs) and self.stats.jobs + 1 >= max_jobs
            if self.prefetch and not last:
                prefetched = self._request(self.keys.next, hello)
            self._evaluate(job)
            idle_since = time.perf_counter()
            if last:
                return self.stats.jobs

    def _report_failure(self, job: Job | None, error: str) -> None:
        """Tell the master, and wait for its ack (or the timeout) so the report is delivered."""
        body = {
            "worker": self.worker_id,
            "job_id": None if job is None else job.job_id,
            "attempt": None if job is None else job.attempt,
            "genome_id": None if job is None else job.genome_id,
            "error": error,
        }
        payload = encode("failure", self.keys.run_id, body)
        if self._ask(self.keys.failure, frozenset({"ack"}), payload) is None:
            log.warning("the master did not acknowledge the failure report")

    def _evaluate(self, job: Job) -> None:
        assert self._task is not None
        t0 = time.perf_counter()
        try:
            result = evaluate(
                self._task,
                job,
                self._seed,
                self._stopping,
                self._bar_source(job),
                self.worker_id,
                on_step=self._heartbeat(job),
            )
        except Exception as exc:  # the task's code raised: the master decides what follows
            error = f"{type(exc).__name__}: {' '.join(str(exc).split()) or 'no message'}"
            log.error("job %d (genome %d) failed: %s", job.job_id, job.genome_id, error)
            self.stats.failed_jobs += 1
            self._report_failure(job, error)
            return
        payload = encode("result", self.keys.run_id, result_to_wire(result))
        self.session.put(
            self.keys.result, payload, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.stats.jobs += 1
        t1 = time.perf_counter()
        self.stats.busy_s += t1 - t0
        if self.stats.first_job == 0.0:
            self.stats.first_job = t0
        self.stats.last_job = t1

    def _heartbeat(self, job: Job) -> StepHook:
        """Called after every step: at most every ``heartbeat_s`` tell the master this worker
        is alive and busy (it extends the leases of all of this worker's jobs)."""
        next_beat = time.monotonic() + self.heartbeat_s
        beat = encode(
            "heartbeat",
            self.keys.run_id,
            {"worker": self.worker_id, "job_id": job.job_id, "attempt": job.attempt},
        )
        session, key, every = self.session, self.keys.heartbeat, self.heartbeat_s

        def tick(_env: int, _h: Sequence[float]) -> None:
            nonlocal next_beat
            now = time.monotonic()
            if now >= next_beat:
                session.put(key, beat)
                next_beat = now + every

        return tick

    def _bar_source(self, job: Job) -> Callable[[], np.ndarray | None]:
        """Polled after every step: a front newer than the job's bar, of the job's epoch and
        base, or None. Within one (epoch, base) the front only grows its dominated region."""
        seen = job.front_version
        try_recv = self._front.try_recv

        def poll() -> np.ndarray | None:
            nonlocal seen
            sample = try_recv()
            if sample is None:
                return None
            try:
                _, body = decode(sample.payload.to_bytes(), self.keys.run_id, {"front"})
                epoch, base, version = int(body["epoch"]), int(body["base"]), int(body["version"])
                matrix = np.asarray(body["matrix"], dtype=np.float64)
            except (WireError, KeyError, TypeError, ValueError) as err:
                self._drop("front", err)
                return None
            if epoch != job.epoch or base != job.base or version <= seen:
                return None  # another epoch's, base's, or an older front is never used
            seen = version
            return matrix

        return poll
