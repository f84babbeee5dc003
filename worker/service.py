"""``evo-worker``: pull jobs from a master over Zenoh, evaluate them, send results back.

The worker is a Zenoh client: it holds a liveliness token (the master requeues its jobs when
the token goes), pulls jobs with ``get`` on the master's queryable (so each job reaches
exactly one worker; a batch of about ``BATCH_S`` of work, one job when jobs are slower than
that), and while evaluating polls a depth-1 ring channel for the newest
front of the job's epoch and base, between steps and without blocking: stopping uses the live
front. A heartbeat at most every ``heartbeat_s`` keeps the job's lease alive. When the master
goes away the worker keeps asking; Zenoh reconnects by itself when it comes back.

Failures are the master's to judge, so the worker tells it (a ``failure`` query, answered with
an ``ack``: delivered before the worker goes on or exits): a task this worker cannot build (a
missing optional extra, say) ends the worker with a one-line error; a job that raises is
reported and the worker takes the next one.

``evo-worker --campaign C`` follows a campaign (:class:`CampaignFollower`): on one session it
asks the campaign master's ``current`` queryable which run is being served, serves that run
with a :class:`Worker` until its master says "done" (or stops answering while the campaign has
moved on), and asks again, until the campaign says it is finished.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zenoh
from evo_iupg.common.core.errors import BadInput, one_line
from evo_iupg.common.core.evaluator import StepHook, evaluate
from evo_iupg.common.core.jobs import Job, Result
from evo_iupg.common.core.task import Task, load_task_class
from evo_iupg.common.transport.membership import claim_worker_id, new_claim
from evo_iupg.common.transport.session import (
    NO_LINK_ADVICE,
    CampaignKeys,
    Keys,
    Patience,
    checked_id,
    open_session,
)
from evo_iupg.common.transport.wire import (
    Ack,
    CampaignState,
    Config,
    Done,
    Failure,
    Front,
    Heartbeat,
    Hello,
    Idle,
    Jobs,
    Leaving,
    M,
    Results,
    WireError,
    pack,
    unpack,
)

log = logging.getLogger("evo.worker")
#: the line naming the run a worker joined: said at INFO, and shown where the program's logging
#: shows only warnings (evo-worker without --verbose), so that a container's log names its run
joined_log = logging.getLogger("evo.worker.joined")
joined_log.setLevel(logging.INFO)

REPLY_KINDS = (Jobs, Idle, Done)  # what a job request is answered with
# A worker asks for as many jobs as it evaluates in about BATCH_S (its running mean), at most
# MAX_BATCH: cheap jobs then cost the master one request per batch, while jobs that take
# longer than BATCH_S (every robot job) still go one at a time, so the load stays balanced.
BATCH_S = 0.01
MAX_BATCH = 16
WAIT_SAMPLES = 100_000  # per-job waits kept for the percentiles (the first ones)
GONE_AFTER_LAST_S = 60.0  # a campaign's last run served: leave after this long of silence
#: a worker id held by another worker of the run is waited for this long (a worker of that id
#: that has just died holds it until its link lease runs out), then refused
ID_FREE_WAIT_S = 15.0
#: how long a stopped worker waits for the master to hear that it leaves (s): within the
#: 10 s that docker stop grants before its SIGKILL
LEAVING_WAIT_S = 2.0


@dataclass
class WorkerStats:
    jobs: int = 0
    dropped_messages: int = 0
    busy_s: float = 0.0
    started: float = 0.0
    failed_jobs: int = 0
    result_messages: int = 0  # one per batch of cheap jobs, one per job otherwise
    job_batches: int = 0  # replies from the master that held jobs
    first_job: float = 0.0  # perf_counter when the first job started evaluating
    #: the process's CPU seconds (every thread's) then: its start-up, imports and session
    cpu_before_first_job: float = 0.0
    last_job: float = 0.0  # ... and when the last one finished
    #: seconds each job was waited for: from being ready for it to holding it (0 for the
    #: later jobs of a batch, and when the prefetched reply was already there)
    waits: list[float] = field(default_factory=list)

    def wait_percentiles(self) -> tuple[float, float]:
        """p50 and p99 of the waits, in seconds (0, 0 before any job)."""
        if not self.waits:
            return 0.0, 0.0
        p50, p99 = np.percentile(self.waits, [50, 99])
        return float(p50), float(p99)

    @property
    def active_s(self) -> float:
        return self.last_job - self.first_job


def default_worker_id(hostname: str | None = None, pid: int | None = None) -> str:
    """``<hostname>-<pid>-<6 hex digits>``: the host and process say where a worker runs, and
    the random suffix keeps two processes apart that share both, as containers on one host's
    network do (one hostname) when each runs the worker as the same pid (``init: true``)."""
    host = socket.gethostname() if hostname is None else hostname
    return f"{host}-{os.getpid() if pid is None else pid}-{secrets.token_hex(3)}"


def open_waiting(config: zenoh.Config, max_idle_s: float = 0.0) -> zenoh.Session:
    """Open the client session, waiting for the master to come up if it is not yet (at most
    ``max_idle_s``; 0: for ever, saying so now and then)."""
    give_up = time.monotonic() + max_idle_s if max_idle_s else None
    delay = 0.05
    patience = Patience()
    while True:
        try:
            return open_session(config)
        except BadInput as exc:
            if give_up is not None and time.monotonic() > give_up:
                raise BadInput(
                    f"no master reached within --max-idle-s {max_idle_s:g} s ({exc})"
                ) from None
            if patience.due():
                log.warning(
                    "no link to %s after %.0f s (%s); still trying. %s",
                    ", ".join(json.loads(config.get_json("connect/endpoints"))),
                    patience.waited_s(),
                    exc,
                    NO_LINK_ADVICE,
                )
            time.sleep(delay)
            delay = min(1.0, delay * 2)


class Worker:
    def __init__(
        self,
        keys: Keys,
        config: zenoh.Config | None,
        worker_id: str | None = None,
        get_timeout_s: float = 10.0,
        heartbeat_s: float = 1.0,
        max_idle_s: float = 0.0,
        prefetch: bool = True,
        session: zenoh.Session | None = None,
        max_batch: int = MAX_BATCH,
    ) -> None:
        """``session``: an open session to work on (a campaign follower serves run after run
        on one); it stays open on :meth:`close`, which then only undeclares this run's token
        and subscriber. Without it the worker opens its own from ``config`` and closes it."""
        if (session is None) == (config is None):
            raise ValueError("give exactly one of config and session")
        if max_batch < 1:
            raise BadInput(f"max_batch must be at least 1, not {max_batch}")
        self.keys = keys
        self.prefetch = prefetch
        self.max_batch = max_batch
        self._mean_eval_s = 0.0  # running mean of this worker's evaluation times
        self.worker_id = default_worker_id() if worker_id is None else worker_id
        checked_id("--id", self.worker_id)  # it names a key: evo/RUN/workers/ID/CLAIM
        self.get_timeout_s = get_timeout_s
        self.heartbeat_s = heartbeat_s
        self.max_idle_s = max_idle_s
        self._owns_session = session is None
        self.session = self._open(config) if session is None else session
        #: why :meth:`run` returned: "done" (the master said so), "idle" (``max_idle_s``),
        #: "max_jobs", or "left" (its ``leave`` callback said the run is no longer served)
        self.ended = ""
        self.stats = WorkerStats(started=time.perf_counter())
        token = None
        try:  # a refused id, or Ctrl-C or SIGTERM while it starts, leaves nothing declared
            # the master tells workers apart by id: two of one id would take each other's
            # results as proof that jobs sent to them were lost, and one dying would go unseen
            token = claim_worker_id(self.session, keys, self.worker_id, ID_FREE_WAIT_S)
            self._front = self.session.declare_subscriber(keys.front, zenoh.handlers.RingChannel(1))
        except BaseException:
            if self._owns_session:
                self.session.close()
            elif token is not None:
                token.undeclare()
            raise
        self._token = token
        self._task: Task | None = None
        self._unsent: list[Result] = []  # results finished, not yet sent

    @property
    def joined(self) -> bool:
        """A master of this run answered: the worker has its task."""
        return self._task is not None

    # ------------------------------------------------------------------ plumbing
    def _open(self, config: zenoh.Config) -> zenoh.Session:
        return open_waiting(config, self.max_idle_s)

    def close(self) -> None:
        try:
            if self._task is not None:
                self._task.close()
        finally:
            if self._owns_session:
                self.session.close()
            else:
                self._front.undeclare()
                self._token.undeclare()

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

    def _receive(self, replies: Any, *expect: type[M]) -> M | None:
        """The first acceptable reply; None when nobody answered in time."""
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                return unpack(reply.ok.payload.to_bytes(), self.keys.run_id, *expect)
            except WireError as err:
                self._drop("reply", err)
        return None

    def _ask(self, key: str, payload: bytes, *expect: type[M]) -> M | None:
        return self._receive(self._request(key, payload), *expect)

    def _ensure_task(self) -> bool:
        if self._task is not None:
            return True
        hello = pack(Hello(self.worker_id), self.keys.run_id)
        answer = self._ask(self.keys.config, hello, Config)
        if answer is None:
            return False
        spec = answer.spec
        self._stopping, self._seed = spec.stopping, spec.seed
        task_name = spec.task_name
        try:
            self._task = load_task_class(task_name)(spec.config)
        except Exception as exc:  # this worker cannot run this task: say so and stop
            # (a missing extra is BadInput; a simulator or an environment that cannot start
            # here raises its own errors, which the master must hear of as well)
            error = str(exc) if isinstance(exc, BadInput) else one_line(exc)
            self._report_failure(None, error)
            why = f"worker {self.worker_id} cannot run task {task_name}: {error}"
            raise BadInput(why) from None
        joined_log.info(
            "worker %s joined run %s (task %s, stopping %s)",
            self.worker_id,
            self.keys.run_id,
            task_name,
            spec.stopping.name,
        )
        return True

    # ---------------------------------------------------------------------- loop
    def run(self, max_jobs: int = 0, leave: Callable[[], bool] | None = None) -> int:
        """Work until the master says the run is done (returns jobs evaluated). ``leave`` is
        asked whenever the run's master did not answer: True ends the loop (a campaign has
        moved on to another run, whose master will never answer for this one). Stopped by
        Ctrl-C or SIGTERM, the worker says so before it goes (see :meth:`_say_leaving`)."""
        try:
            return self._work(max_jobs, leave)
        except KeyboardInterrupt:
            self._say_leaving()
            raise

    def _say_leaving(self) -> None:
        """Tell the master this worker was stopped (docker stop, a preempted node, Ctrl-C),
        so that the genome it was evaluating goes out again without a failure counted
        against it: only a worker lost without a word may have been killed by its genome."""
        if self._task is None:  # never joined: no job of this run can be out with it
            return
        if self._unsent:  # finished before the stop: the master need not give them out again
            self._send_unsent()
        payload = pack(Leaving(self.worker_id), self.keys.run_id)
        replies = self.session.get(self.keys.failure, payload=payload, timeout=LEAVING_WAIT_S)
        if self._receive(replies, Ack) is None:
            log.warning("the master did not hear that this worker is leaving")

    def _work(self, max_jobs: int, leave: Callable[[], bool] | None) -> int:
        idle_since = time.perf_counter()
        backoff = 0.05
        prefetched: Any = None
        unanswered, silent = Patience(), Patience()  # no master yet; one that went quiet
        while True:
            if not self._ensure_task():
                if unanswered.due():
                    log.warning(
                        "no master answers for run %r after %.0f s; still asking (its master "
                        "may not be up yet, or it serves another --run-id)",
                        self.keys.run_id,
                        unanswered.waited_s(),
                    )
                if leave is not None and leave():
                    self.ended = "left"
                    return self.stats.jobs
                if self.max_idle_s and time.perf_counter() - idle_since > self.max_idle_s:
                    self.ended = "idle"
                    return self.stats.jobs
                time.sleep(backoff)
                backoff = min(1.0, backoff * 2)
                continue
            # with prefetch the request for the next jobs is on its way while these run,
            # so the master's round trip hides behind the evaluation
            ready = time.perf_counter()
            if prefetched is not None:
                pending = prefetched
            else:
                pending = self._request(self.keys.next, self._hello(max_jobs))
            prefetched = None
            answer = self._receive(pending, *REPLY_KINDS)
            if answer is None and leave is not None and leave():
                self.ended = "left"
                return self.stats.jobs
            if answer is None or isinstance(answer, Idle):
                if self.max_idle_s and time.perf_counter() - idle_since > self.max_idle_s:
                    self.ended = "idle"
                    return self.stats.jobs
                if answer is None:
                    if silent.due():
                        log.warning(
                            "the master of run %r has not answered for %.0f s; still asking "
                            "(it may be restarting)",
                            self.keys.run_id,
                            silent.waited_s(),
                        )
                    time.sleep(backoff)
                    backoff = min(1.0, backoff * 2)
                continue
            backoff = 0.05
            silent = Patience()
            if isinstance(answer, Done):
                self.ended = "done"
                return self.stats.jobs
            jobs = self._jobs_of(answer)
            self.stats.job_batches += bool(jobs)
            waited = time.perf_counter() - ready
            last = bool(max_jobs) and self.stats.jobs + len(jobs) >= max_jobs
            if self.prefetch and not last:
                prefetched = self._request(self.keys.next, self._hello(max_jobs, len(jobs)))
            since = time.perf_counter()
            for i, job in enumerate(jobs):
                if len(self.stats.waits) < WAIT_SAMPLES:
                    self.stats.waits.append(waited if i == 0 else 0.0)
                result = self._evaluate(job)
                if result is not None:
                    self._unsent.append(result)
                # a batch's results go in one message; one that outlasts a batch's worth of
                # time does not hold back what is finished
                if self._unsent and time.perf_counter() - since >= BATCH_S:
                    self._send_unsent()
                    since = time.perf_counter()
            if self._unsent:
                self._send_unsent()
            idle_since = time.perf_counter()
            if last:
                self.ended = "max_jobs"
                return self.stats.jobs

    def _want(self, max_jobs: int, held: int = 0) -> int:
        """How many jobs to ask for: about BATCH_S of work, never past ``max_jobs``."""
        want = 1
        if self._mean_eval_s > 0.0:
            want = int(BATCH_S / self._mean_eval_s)
        want = max(1, min(self.max_batch, want))
        if max_jobs:
            want = max(1, min(want, max_jobs - self.stats.jobs - held))
        return want

    def _hello(self, max_jobs: int, held: int = 0) -> bytes:
        return pack(Hello(self.worker_id, self._want(max_jobs, held)), self.keys.run_id)

    def _jobs_of(self, message: Jobs) -> list[Job]:
        """The jobs of a reply; a malformed one is dropped and counted (its lease requeues it)."""
        assert self._task is not None
        jobs, errors = message.read(self._task.decode_genome)
        for err in errors:
            self._drop("job", err)
        return jobs

    def _report_failure(self, job: Job | None, error: str) -> None:
        """Tell the master, and wait for its ack (or the timeout) so the report is delivered."""
        payload = pack(Failure.of(self.worker_id, job, error), self.keys.run_id)
        if self._ask(self.keys.failure, payload, Ack) is None:
            log.warning("the master did not acknowledge the failure report")

    def _send_unsent(self) -> None:
        results, self._unsent = self._unsent, []
        self._send(results)

    def _send(self, results: list[Result]) -> None:
        payload = pack(Results.of(results), self.keys.run_id)
        self.session.put(
            self.keys.result, payload, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.stats.result_messages += 1

    def _evaluate(self, job: Job) -> Result | None:
        """The job's result (not yet sent), or None when the task raised (reported)."""
        assert self._task is not None
        if self.stats.first_job == 0.0:
            self.stats.cpu_before_first_job = time.process_time()  # read once per run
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
            error = one_line(exc)
            log.error("job %d (genome %d) failed: %s", job.job_id, job.genome_id, error)
            self.stats.failed_jobs += 1
            self._report_failure(job, error)
            return None
        self.stats.jobs += 1
        t1 = time.perf_counter()
        self.stats.busy_s += t1 - t0
        # the mean over the last ~20 jobs: follows a task whose jobs get cheaper or dearer
        m = self._mean_eval_s
        self._mean_eval_s = t1 - t0 if m == 0.0 else m + 0.05 * (t1 - t0 - m)
        if self.stats.first_job == 0.0:
            self.stats.first_job = t0
        self.stats.last_job = t1
        return result

    def _heartbeat(self, job: Job) -> StepHook:
        """Called after every step: at most every ``heartbeat_s`` tell the master this worker
        is alive and busy (it extends the leases of all of this worker's jobs)."""
        next_beat = time.monotonic() + self.heartbeat_s
        session, key, every = self.session, self.keys.heartbeat, self.heartbeat_s
        beat = Heartbeat(self.worker_id, job.job_id, job.attempt)

        def tick(_env: int, _h: Sequence[float]) -> None:
            nonlocal next_beat
            now = time.monotonic()
            if now >= next_beat:
                # encoded only when due: most cheap jobs end before their first beat
                session.put(key, pack(beat, self.keys.run_id))
                next_beat = now + every

        return tick

    def _bar_source(self, job: Job) -> Callable[[], np.ndarray | None]:
        """Polled after every step: a front newer than the job's bar, of the job's master, epoch
        and base, or None. Within one (epoch, base) the front only grows its dominated region."""
        seen = job.front_version
        try_recv = self._front.try_recv

        def poll() -> np.ndarray | None:
            nonlocal seen
            sample = try_recv()
            if sample is None:
                return None
            try:
                front = unpack(sample.payload.to_bytes(), self.keys.run_id, Front)
            except WireError as err:
                self._drop("front", err)
                return None
            if (front.issuer, front.epoch, front.base) != (job.issuer, job.epoch, job.base):
                return None  # another master's (a dead predecessor's), epoch's or base's
            if front.version <= seen:
                return None  # an older front is never used
            seen = front.version
            return front.matrix

        return poll


@dataclass
class FollowStats(WorkerStats):
    def add(self, run: WorkerStats) -> None:
        self.jobs += run.jobs
        self.dropped_messages += run.dropped_messages
        self.busy_s += run.busy_s
        self.failed_jobs += run.failed_jobs
        self.result_messages += run.result_messages
        self.job_batches += run.job_batches
        if run.first_job and (not self.first_job or run.first_job < self.first_job):
            self.first_job = run.first_job
        self.last_job = max(self.last_job, run.last_job)


class CampaignFollower:
    """A worker that follows a campaign from run to run in one process and one session.

    Each run is served by a :class:`Worker` on the shared session, re-targeted only by its
    :class:`Keys`; between runs the follower asks ``current`` again. A run it saw end (by
    master incarnation and run id) is not joined again, so the moment between a run's "done"
    and the campaign naming the next one costs a poll, not a second pass. A run whose task this
    worker cannot build is reported to that run's master (as a single-run worker does) and
    skipped; the follower goes on with the next run.

    A follower waits for a silent campaign master (it may be restarting), except after the
    campaign's last run: a worker still busy when the master said "finished" and left would
    otherwise wait forever, so once it has served the last run it leaves after
    ``gone_after_last_s`` of silence.
    """

    def __init__(
        self,
        keys: CampaignKeys,
        config: zenoh.Config,
        worker_id: str | None = None,
        max_idle_s: float = 0.0,
        prefetch: bool = True,
        get_timeout_s: float = 10.0,
        poll_s: float = 0.2,
        max_batch: int = MAX_BATCH,
        gone_after_last_s: float = GONE_AFTER_LAST_S,
    ) -> None:
        self.keys = keys
        self.gone_after_last_s = gone_after_last_s
        self._served_last = False  # served the campaign's last run (position == total)
        self._silent_since: float | None = None  # the campaign master's silence began
        self.worker_id = default_worker_id() if worker_id is None else worker_id
        checked_id("--id", self.worker_id)  # before its token names it
        self.max_idle_s = max_idle_s
        self.prefetch = prefetch
        self.max_batch = max_batch
        self.get_timeout_s = get_timeout_s
        self.poll_s = poll_s
        self.session = open_waiting(config, max_idle_s)
        self.stats = FollowStats(started=time.perf_counter())
        self.served: list[str] = []  # run ids, in the order this worker joined them
        self._hello = pack(Hello(self.worker_id), keys.campaign_id)
        # the run's Worker claims the id; this token only says the follower is there
        self._token = self.session.liveliness().declare_token(
            keys.worker(self.worker_id, new_claim())
        )

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> CampaignFollower:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def current(self) -> CampaignState | None:
        """The campaign master's answer, or None when nobody answered."""
        replies = self.session.get(
            self.keys.current, payload=self._hello, timeout=self.get_timeout_s
        )
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                state = unpack(reply.ok.payload.to_bytes(), self.keys.campaign_id, CampaignState)
            except WireError as err:
                self.stats.dropped_messages += 1
                log.warning("dropped campaign state: %s", err)
                continue
            self._silent_since = None
            return state
        if self._silent_since is None:
            self._silent_since = time.perf_counter()
        return None

    def _gone_after_last_run(self) -> bool:
        """The campaign master has been silent for ``gone_after_last_s`` since this worker
        served the campaign's last run: it finished (and left) while this worker was busy."""
        if not self._served_last or self._silent_since is None:
            return False
        if time.perf_counter() - self._silent_since < self.gone_after_last_s:
            return False
        log.warning(
            "worker %s: the campaign master is silent %.0f s after the campaign's last run: "
            "leaving",
            self.worker_id,
            self.gone_after_last_s,
        )
        return True

    def run(self) -> int:
        """Serve runs until the campaign is finished (or ``max_idle_s`` without work); returns
        the jobs evaluated over all runs."""
        seen: set[tuple[str, str]] = set()  # (incarnation, run id) of runs seen to end
        idle_since = time.perf_counter()
        backoff = 0.05
        while True:
            state = self.current()
            if state is not None and state.finished:
                return self.stats.jobs
            if state is None and self._gone_after_last_run():
                return self.stats.jobs
            if state is None or state.run_id is None or (state.incarnation, state.run_id) in seen:
                # no campaign master (yet, or again), or between runs
                if self.max_idle_s and time.perf_counter() - idle_since > self.max_idle_s:
                    return self.stats.jobs
                time.sleep(backoff if state is None else self.poll_s)
                backoff = min(1.0, backoff * 2) if state is None else 0.05
                continue
            backoff = 0.05
            ended = self._serve(state.run_id, state.position, state.total)
            seen.add((state.incarnation, state.run_id))
            if ended == "idle":  # max_idle_s passed inside the run
                return self.stats.jobs
            idle_since = time.perf_counter()

    def _serve(self, run_id: str, position: int, total: int) -> str:
        log.info("worker %s: run %s (%d/%d)", self.worker_id, run_id, position, total)

        def leave() -> bool:
            # the run's master is silent: leave only once the campaign names another run (or
            # is finished); between runs, or with the campaign master away, it may come back
            now = self.current()
            if now is None:
                return self._gone_after_last_run()
            return now.finished or (now.run_id is not None and now.run_id != run_id)

        worker = Worker(
            Keys(run_id),
            None,
            self.worker_id,
            get_timeout_s=self.get_timeout_s,
            max_idle_s=self.max_idle_s,
            prefetch=self.prefetch,
            max_batch=self.max_batch,
            session=self.session,
        )
        if run_id not in self.served:  # a restarted campaign master names its run again
            self.served.append(run_id)
        self._served_last = position >= total
        try:
            worker.run(leave=leave)
            ended = worker.ended
        except BadInput as err:  # reported to the run's master already; the next run may do
            log.error("%s; skipping run %s", err, run_id)
            ended = "unable"
        finally:
            worker.close()
            self.stats.add(worker.stats)
        return ended
