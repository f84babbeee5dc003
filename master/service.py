"""``evo-master``: the search driven by results arriving asynchronously over Zenoh.

One thread owns all state. Zenoh callbacks only put what arrives (job requests, results,
heartbeats, workers joining and leaving) into an inbox; the loop takes it from there, asks the
search for jobs while requests are parked, requeues the jobs of vanished workers and of expired
leases, publishes the front whenever it changes, and checkpoints every ``checkpoint_s``.

Exactly once: a job goes to the one worker whose ``get`` it answers; every job has an id and
an attempt; the search accepts one result per job and drops duplicate and stale-epoch ones
(counted). A requeued job goes out again as its next attempt; the first attempt to answer
wins, the lost one included (a step longer than the lease, a worker cut off for a while).

A run that cannot go on ends with :class:`RunFailed` (checkpoint and summary written) instead of
waiting forever: when every worker still there has reported that it cannot build the task, or
when one genome's evaluation has failed ``MAX_JOB_FAILURES`` times (a task that raises on a
genome raises on every attempt; a worker lost while evaluating it counts as a failure).
"""

from __future__ import annotations

import logging
import queue
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from evo_iupg.common.core.errors import BadInput, ForcedStop, RunFailed
from evo_iupg.common.core.jobs import Job, Result
from evo_iupg.common.core.task import Task
from evo_iupg.common.transport.membership import Members
from evo_iupg.common.transport.session import Keys, open_session
from evo_iupg.common.transport.wire import (
    MALFORMED,
    WireError,
    decode,
    encode,
    job_to_wire,
    results_from_wire,
)
from evo_iupg.master.progress import Progress
from evo_iupg.master.run import (
    RunSpec,
    StopRequest,
    build,
    discards_failed_genomes,
    restore_search,
    summary,
)
from evo_iupg.master.rundir import RunDir, read_checkpoint
from evo_iupg.master.search import Search

log = logging.getLogger("evo.master")

PARK_S = 2.0  # a parked job request is answered "idle" after this long (workers ask again)
MAX_BATCH = 64  # jobs in one reply, whatever a worker asks for
CAPACITY_S = 5.0  # workers kept waiting by the population this long on end: say so
DONE_GRACE_S = 1.0  # after the run ends, keep telling askers "done" at least this long,
DONE_WAIT_S = 5.0  # and until every worker still there has left, at most this long
MAX_JOB_FAILURES = 3  # a genome whose evaluation raised this often ends the run
STEP_S = 0.05  # the longest the loop handles messages before its chores (see _step)
UNABLE_GRACE_S = 5.0  # no able worker this long, after one said it cannot: the run fails,
UNABLE_LATELY_S = 60.0  # if one said so this recently (see _check_workers_can_run)


@dataclass
class InFlight:
    job: Job
    worker: str
    deadline: float


@dataclass
class ServiceCounters:
    dropped_messages: int = 0
    drop_reasons: dict[str, int] = field(default_factory=dict)
    lease_expired: int = 0
    #: jobs requeued because their worker sent the result of a job sent to it after them
    passed_over: int = 0
    workers_lost: int = 0  # gone without a word while holding jobs
    workers_left: int = 0  # stopped (Ctrl-C, SIGTERM) while holding jobs, and said so
    jobs_sent: int = 0
    failures: int = 0  # failure reports: workers that cannot build the task, jobs that raised
    #: job requests answered "idle" while jobs were out: the search had nothing to hand out
    #: until results came back (more workers than it can keep busy, or a shaping step)
    idle_replies: int = 0
    peak_jobs_out: int = 0  # the most jobs out at once


class MasterService:
    def __init__(
        self,
        spec: RunSpec,
        out: Path,
        keys: Keys,
        config: zenoh.Config | None,
        resume: bool = False,
        show_progress: bool = True,
        session: zenoh.Session | None = None,
    ) -> None:
        """``session``: an open session to serve the run on (a campaign serves its runs one
        after another on one session); it stays open on :meth:`close`, which then only
        undeclares what this run declared. Without it the service opens its own from
        ``config`` and closes it."""
        if (session is None) == (config is None):
            raise ValueError("give exactly one of config and session")
        self.spec = spec
        self.keys = keys
        self.out = Path(out)
        self.lease_s = float(spec.config["lease_s"])
        self.checkpoint_s = float(spec.config["checkpoint_s"])
        self.counters = ServiceCounters()
        self.in_flight: dict[int, InFlight] = {}
        #: per worker, the (job id, attempt) it was sent, in the order sent: a worker evaluates
        #: its jobs in that order, so a result means the jobs sent to it before were lost
        self.sent_to: dict[str, deque[tuple[int, int]]] = {}
        self.parked: deque[tuple[float, Any, str, int]] = deque()  # (since, query, worker, want)
        self.inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.workers_seen: set[str] = set()  # every worker that ever joined, for the summary
        self.workers_before: set[str] = set()  # ... and those of the masters before a resume
        # this master incarnation: a resumed master ignores results of jobs its dead
        # predecessor issued, whose ids it reuses
        self.issuer = uuid.uuid4().hex[:12]
        # the worker ids that hold a liveliness token: "joined" and "gone" into the inbox
        self.members = Members(lambda kind, worker: self.inbox.put((kind, worker)))
        self.gone: set[str] = set()  # workers whose liveliness token went away
        self.leaving: set[str] = set()  # workers that said they were stopped, not yet gone
        #: worker -> why it cannot build the task, and when it said so
        self.unable: dict[str, tuple[str, float]] = {}
        self._unable_since: float | None = None  # see _check_workers_can_run
        self.job_failures: dict[int, int] = {}  # genome -> failed evaluations
        self.failure: str | None = None  # set when the run cannot go on
        self._said_capacity = False  # see _check_capacity
        self._said_late = False  # see _on_result
        self._discards = discards_failed_genomes(spec)
        self._starved_since: float | None = None
        #: entered once this master holds the run directory, until :meth:`close`: from then
        #: on a stop signal only asks the run to stop (its first step writes the checkpoint,
        #: summary and best genome), so that no interrupt leaves the directory half written
        self._stop = StopRequest()
        if resume:
            self._take_rundir(resume=True)
            try:
                self.task, self.search = self._restore()
            except BaseException:
                self._let_rundir_go()
                raise
        else:
            self.task, self.search = build(spec)  # bad config fails before the run directory
        self.progress = Progress(spec, enabled=show_progress)
        self._published_version = -1
        #: asked about once a second, if set: why nobody is left to serve the run (a runner
        #: that started its own workers knows when they have all exited), or None
        self.unserved: Callable[[], str | None] | None = None
        self._next_unserved_check = 0.0
        self._next_checkpoint = time.perf_counter() + self.checkpoint_s
        self._config_reply = encode("config", keys.run_id, spec.to_json())
        self._ack = encode("ack", keys.run_id, {})
        self._idle = encode("idle", keys.run_id, {})
        self._owns_session = session is None
        # an endpoint that cannot be opened fails before it too: a new run's directory is made once
        # the session is open, so that the same command, mended, can simply be run again
        try:
            self.session = open_session(config) if session is None else session
        except BaseException:
            self._close_built()
            raise
        if not resume:
            try:
                self._take_rundir(resume=False)
                self.rundir.write_config(spec.to_json())
            except BaseException:
                if self._owns_session:
                    self.session.close()
                self._close_built()
                raise
        self._declare()

    def _take_rundir(self, resume: bool) -> None:
        """Hold the run directory (its lock: RunDirBusy if another process writes it), stop
        signals deferred from now on."""
        self._stop.__enter__()
        try:
            self.rundir = RunDir(self.out, resume=resume)
        except BaseException:
            self._stop.__exit__(None, None, None)
            raise

    def _let_rundir_go(self) -> None:
        """Close the run directory (its log, its lock) and give the stop signals back."""
        try:
            rundir = getattr(self, "rundir", None)
            if rundir is not None:
                rundir.close()
        finally:
            self._stop.__exit__(None, None, None)

    def _close_built(self) -> None:
        """What the constructor made before it failed: the task (simulator clients,
        environments) and the run directory (its open log, its lock)."""
        try:
            self.task.close()
        finally:
            self._let_rundir_go()

    # ------------------------------------------------------------------ zenoh side
    def _declare(self) -> None:
        s, k = self.session, self.keys
        inbox = self.inbox
        self._entities = [
            s.declare_queryable(k.next, lambda q: inbox.put(("query", q))),
            s.declare_queryable(k.config, self._on_config),
            s.declare_queryable(k.failure, self._on_failure_query),
            s.declare_subscriber(
                k.result, lambda smp: inbox.put(("result", smp.payload.to_bytes()))
            ),
            s.declare_subscriber(
                k.heartbeat, lambda smp: inbox.put(("heartbeat", smp.payload.to_bytes()))
            ),
            s.liveliness().declare_subscriber(k.workers, self._on_liveliness, history=True),
        ]
        # fronts may be dropped under congestion: only the newest matters, and a missed one
        # is only more lenient; never let a slow subscriber block the master
        self._front_pub = s.declare_publisher(
            k.front, congestion_control=zenoh.CongestionControl.DROP
        )

    def _on_config(self, query: zenoh.Query) -> None:
        # answered at once from the callback thread: immutable bytes, no shared state
        with query:
            query.reply(query.key_expr, self._config_reply)

    def _on_failure_query(self, query: zenoh.Query) -> None:
        # acknowledged at once (the worker may be about to exit); judged in the loop
        payload = query.payload
        self.inbox.put(("failure", b"" if payload is None else payload.to_bytes()))
        with query:
            query.reply(query.key_expr, self._ack)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self.members.update(str(sample.key_expr), sample.kind != zenoh.SampleKind.DELETE)

    def close(self) -> None:
        try:
            if self._owns_session:
                self.session.close()
            else:  # the session goes on serving other runs: take this run's keys off it
                for entity in [*self._entities, self._front_pub]:
                    entity.undeclare()
                self._drop_pending_queries()
        finally:
            try:
                self.task.close()
            finally:
                self._let_rundir_go()

    def _drop_pending_queries(self) -> None:
        """Finish every job request still held (parked or in the inbox) without a reply: the
        asker's get ends at once instead of at its timeout."""
        while self.parked:
            self.parked.popleft()[1].drop()
        while True:
            try:
                kind, data = self.inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "query":
                data.drop()

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict[str, Any]:
        interrupted = False
        stop = self._stop
        try:
            with self.progress:
                while not self.search.done:
                    if stop.requested:
                        interrupted = True
                        self.search.stop_reason = "interrupted"
                        break
                    if self.failure is not None:
                        self.search.stop_reason = "failed"
                        break
                    self._step(timeout=0.02)
                    self.progress.update(
                        self.search, workers_alive=len(self.workers_seen - self.gone)
                    )
        except RunFailed:  # a write that failed: the state is whole
            self._end(interrupted)
            raise
        except Exception:
            # a bug met mid-step may have left the state half changed: the last periodic
            # checkpoint (taken between steps) is kept, and the workers are not told the run
            # is done, so that they wait for the master --resume brings back
            log.error(
                "the run stopped on an unexpected error; its last checkpoint in %s is kept "
                "(--resume continues from it) and its workers wait for a master",
                self.out,
            )
            raise
        except ForcedStop:  # the state may be torn: the last checkpoint stays as it is
            raise
        except BaseException:  # Ctrl-C where no signal handler could be set (not the main thread)
            self._end(interrupted=True)
            raise
        self._end(interrupted)
        if interrupted:
            raise KeyboardInterrupt
        if self.failure is not None:
            raise RunFailed(f"{self.failure} (checkpoint in {self.out})")
        return self._result

    def _end(self, interrupted: bool) -> None:
        """The run's files as it ends, and the workers told (unless it was interrupted: a
        resumed master will want them)."""
        try:
            self.rundir.log(self.search.drain_events())
            self.checkpoint()
        finally:  # a disk that filled up at the end must not strand the workers
            if not interrupted:
                self._say_done()
        self._result = self.summary()
        self.rundir.write_summary(self._result)
        self.rundir.write_best(self.search.best())

    def summary(self) -> dict[str, Any]:
        result = summary(self.spec, self.search, self.counters.dropped_messages)
        result["drop_reasons"] = dict(self.counters.drop_reasons)
        result["lease_expired"] = self.counters.lease_expired
        result["passed_over"] = self.counters.passed_over
        result["workers_lost"] = self.counters.workers_lost
        result["workers_left"] = self.counters.workers_left
        result["workers_seen"] = len(self.workers_seen | self.workers_before)
        result["jobs_sent"] = self.counters.jobs_sent
        result["failures"] = self.counters.failures
        result["idle_replies"] = self.counters.idle_replies
        result["peak_jobs_out"] = self.counters.peak_jobs_out
        if self.failure is not None:
            result["failure"] = self.failure
        result["run_id"] = self.keys.run_id
        return result

    def _step(self, timeout: float) -> None:
        try:
            item = self.inbox.get(timeout=timeout)
        except queue.Empty:
            item = None
        # what arrives is handled for at most STEP_S before the chores below: a master that
        # cannot keep up would otherwise never get to them (no checkpoint, no Ctrl-C, no
        # lease expiry, no front) while its inbox never empties
        until = time.perf_counter() + STEP_S
        while item is not None:
            self._handle(*item)
            if self.search.done:
                break
            if self.parked:
                # a worker waits: answer it before the next results are told, or a steady
                # stream of results would keep it waiting while its core sits idle
                self._dispatch(time.perf_counter())
            if time.perf_counter() >= until:
                break
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        now = time.perf_counter()
        self.search.check_budget()
        unserved = None
        if self.unserved is not None and now >= self._next_unserved_check:
            self._next_unserved_check = now + 1.0
            unserved = self.unserved()
        # no worker is coming: one that said why it cannot is the better reason
        self._check_workers_can_run(now, grace_s=0.0 if unserved else UNABLE_GRACE_S)
        if unserved is not None and self.failure is None:
            self.failure = unserved
        self._expire_leases(now)
        # jobs first (a worker is waiting); a job's bar is the current front and it names the
        # version, so publishing after it cannot let a worker use an older front
        self._dispatch(now)
        self._publish_front()
        self.rundir.log(self.search.drain_events())
        if now >= self._next_checkpoint:
            self.checkpoint()
            self._next_checkpoint = now + self.checkpoint_s

    def _handle(self, kind: str, data: Any) -> None:
        if kind == "query":
            self._on_job_request(data)
        elif kind == "result":
            self._on_results(data)
        elif kind == "heartbeat":
            self._on_heartbeat(data)
        elif kind == "joined":
            self.workers_seen.add(data)
            self.gone.discard(data)
            self.leaving.discard(data)
            self.unable.pop(data, None)  # a worker restarted under its id (mended?) asks again
        elif kind == "gone":
            self._on_worker_gone(data)
        elif kind == "failure":
            self._on_failure(data)

    def _drop(self, reason: str, err: Exception | str) -> None:
        self.counters.dropped_messages += 1
        self.counters.drop_reasons[reason] = self.counters.drop_reasons.get(reason, 0) + 1
        log.warning("dropped %s message: %s", reason, err)
        self.search.events.append({"type": "dropped_message", "what": reason, "why": str(err)})

    # ---------------------------------------------------------------- messages
    def _on_job_request(self, query: zenoh.Query) -> None:
        payload = query.payload
        try:
            if payload is None:
                raise WireError("empty job request")
            _, body = decode(payload.to_bytes(), self.keys.run_id, {"hello"})
            worker = str(body["worker"])
            want = max(1, min(MAX_BATCH, int(body.get("want", 1))))
        except (WireError, *MALFORMED) as err:
            self._drop("hello", err)
            query.drop()
            return
        if worker in self.gone or worker in self.leaving:
            query.drop()
            return
        self.parked.append((time.perf_counter(), query, worker, want))

    def _on_results(self, data: bytes) -> None:
        try:
            _, body = decode(data, self.keys.run_id, {"results"})
        except WireError as err:
            self._drop("result", err)
            return
        results, errors = results_from_wire(body)
        for err in errors:
            self._drop("result", err)
        for result in results:
            if self.search.done:
                break  # as _step leaves the rest of its inbox once the search is done
            self._on_result(result)

    def _on_result(self, result: Result) -> None:
        if result.issuer != self.issuer:
            # a job of a dead predecessor: its id may now name another job
            self.search.drop_unknown(result, "other master")
            return
        entry = self.in_flight.get(result.job_id)
        if entry is not None and entry.job.attempt == result.attempt:
            del self.in_flight[result.job_id]
            self._requeue_passed_over(entry.worker, (result.job_id, result.attempt))
            entry = None
        late = self.search.counters.late_results_taken
        self.search.tell(result)
        if self.search.counters.late_results_taken > late:
            # an attempt given up for lost answered first: the one still out is not awaited
            if entry is not None:
                del self.in_flight[result.job_id]
            if not self._said_late:
                self._said_late = True
                log.warning(
                    "job %d's result came from worker %s after its lease had run out and the "
                    "job had gone out again: taken, the other attempt's work is lost. A worker "
                    "is heard from between steps only: if one step can take longer than "
                    "lease_s (%.3g s), raise lease_s",
                    result.job_id,
                    result.worker,
                    self.lease_s,
                )

    def _requeue_passed_over(self, worker: str, key: tuple[int, int]) -> None:
        """Requeue the jobs sent to ``worker`` before the one whose result arrived and still
        out with it: their reply never reached it (it came after the worker's wait for it
        ended), or their result was lost. The worker's heartbeats would otherwise keep their
        leases alive for as long as it works."""
        sent = self.sent_to.get(worker)
        if not sent or key not in sent:
            return
        while sent:
            job_id, attempt = sent.popleft()
            if (job_id, attempt) == key:
                return
            if self._out_with(worker, job_id, attempt):
                del self.in_flight[job_id]
                self.counters.passed_over += 1
                self.search.requeue(job_id, "passed over", worker)

    def _out_with(self, worker: str, job_id: int, attempt: int) -> bool:
        entry = self.in_flight.get(job_id)
        return entry is not None and entry.worker == worker and entry.job.attempt == attempt

    def _send_out(self, batch: list[Job], worker: str, deadline: float) -> None:
        """Hold ``batch`` as out with ``worker`` until ``deadline``. What is remembered of
        what was sent to it first forgets the jobs no longer out with it (requeued when their
        lease ran out, failed): a worker whose every lease runs out never sends a result
        that would, and for days the list would only grow."""
        sent = self.sent_to.setdefault(worker, deque())
        while sent and not self._out_with(worker, *sent[0]):
            sent.popleft()
        for job in batch:
            self.in_flight[job.job_id] = InFlight(job, worker, deadline)
            sent.append((job.job_id, job.attempt))

    def _on_heartbeat(self, data: bytes) -> None:
        try:
            _, body = decode(data, self.keys.run_id, {"heartbeat"})
            worker = str(body["worker"])
            int(body["job_id"]), int(body["attempt"])
        except (WireError, *MALFORMED) as err:
            self._drop("heartbeat", err)
            return
        # a busy worker keeps all its leases alive, the prefetched job's too
        deadline = time.perf_counter() + self.lease_s
        for entry in self.in_flight.values():
            if entry.worker == worker:
                entry.deadline = deadline

    def _on_failure(self, data: bytes) -> None:
        try:
            kind, body = decode(data, self.keys.run_id, {"failure", "leaving"})
            if kind == "leaving":
                self._on_leaving(str(body["worker"]))
                return
            worker, error = str(body["worker"]), str(body["error"])
            job_id = None if body["job_id"] is None else int(body["job_id"])
            attempt = None if body["attempt"] is None else int(body["attempt"])
            genome_id = None if body["genome_id"] is None else int(body["genome_id"])
        except (WireError, *MALFORMED) as err:
            self._drop("failure", err)
            return
        self.counters.failures += 1
        event = {"type": "failure", "worker": worker, "job_id": job_id, "error": error}
        self.search.events.append(event)
        if job_id is None:
            self.unable[worker] = (error, time.perf_counter())
            log.warning(
                "worker %s cannot run task %s: %s (the run goes on with the workers that can)",
                worker,
                self.spec.task_name,
                error,
            )
            return
        log.error("job %d failed on worker %s: %s", job_id, worker, error)
        entry = self.in_flight.get(job_id)
        if entry is not None and entry.job.attempt == attempt:
            del self.in_flight[job_id]
            self.search.requeue(job_id, "failed", worker)
        self._count_failure(job_id if genome_id is None else genome_id, job_id, worker, error)

    def _on_leaving(self, worker: str) -> None:
        """A worker said it was stopped: no more jobs for it (its requests still parked would
        hand them to a worker on its way out); its token going says when its jobs go out."""
        if worker in self.gone:  # gone before it could say so (no ack came back to it)
            return
        self.leaving.add(worker)
        self._drop_parked(worker)

    def _drop_parked(self, worker: str) -> None:
        """Finish ``worker``'s parked job requests unanswered: jobs for them would reach no one."""
        kept = deque()
        for entry in self.parked:
            if entry[2] == worker:
                entry[1].drop()
            else:
                kept.append(entry)
        self.parked = kept

    def _count_failure(self, genome_id: int, job_id: int, worker: str, error: str) -> None:
        """One more failed evaluation of ``genome_id`` (by genome: its retries are its own
        jobs); at MAX_JOB_FAILURES the run cannot go on, or (``on_failure`` = ``discard``)
        goes on without the genome."""
        failures = self.job_failures[genome_id] = self.job_failures.get(genome_id, 0) + 1
        if failures < MAX_JOB_FAILURES or self.failure is not None:
            return
        said = (
            f"the evaluation of genome {genome_id} failed {failures} times, last as job "
            f"{job_id} on worker {worker}: {error}"
        )
        if not self._discards:
            self.failure = said
            return
        if self.search.discard(job_id, error):
            log.warning("%s; the genome is discarded (on_failure = discard)", said)
        self.failure = self.search.stuck() or None

    def _check_workers_can_run(self, now: float, grace_s: float = UNABLE_GRACE_S) -> None:
        """Fail the run once, for UNABLE_GRACE_S on end, no worker that can build the task was
        there while one that cannot has said so lately (or is still there). The grace lets
        the able workers of a fresh start join; "lately" keeps a report of long ago from
        failing a run whose workers are all away for a moment."""
        if not self.unable or self.failure is not None:
            return
        alive = self.workers_seen - self.gone
        lately = [
            w for w, (_, when) in self.unable.items() if w in alive or now - when < UNABLE_LATELY_S
        ]
        if alive - self.unable.keys() or not lately:
            self._unable_since = None
            return
        if self._unable_since is None:
            self._unable_since = now
        if now - self._unable_since >= grace_s:
            worker = lately[-1]
            self.failure = (
                f"no worker can run task {self.spec.task_name} ({worker}: {self.unable[worker][0]})"
            )

    def _on_worker_gone(self, worker: str) -> None:
        self.gone.add(worker)
        # a worker evaluates its jobs in the order sent: the first still out with it is the
        # one it was evaluating (or about to), which may be what ended it
        running = next(
            (
                self.in_flight[k[0]].job
                for k in self.sent_to.pop(worker, ())
                if self._out_with(worker, *k)
            ),
            None,
        )
        self._drop_parked(worker)
        lost = [jid for jid, f in self.in_flight.items() if f.worker == worker]
        stopped = worker in self.leaving  # it said it was stopped: its genome did nothing
        self.leaving.discard(worker)
        if lost:
            if stopped:
                self.counters.workers_left += 1
            else:
                self.counters.workers_lost += 1
            log.warning(
                "worker %s %s; its %d jobs go out again",
                worker,
                "was stopped" if stopped else "is gone",
                len(lost),
            )
        why = "worker left" if stopped else "worker gone"
        for job_id in lost:
            self.search.requeue(job_id, why, self.in_flight.pop(job_id).worker)
        if running is not None and not stopped:
            # a genome that crashes its simulator kills each worker that takes it: counted as
            # a failed evaluation, so that it ends the run rather than every worker in turn
            # (a worker killed without a word for another reason, SIGKILL or a lost node,
            # costs an innocent genome one count)
            self._count_failure(
                running.genome_id,
                running.job_id,
                worker,
                "its worker was lost while evaluating it (killed, crashed, or cut off)",
            )

    def _expire_leases(self, now: float) -> None:
        expired = [jid for jid, f in self.in_flight.items() if f.deadline < now]
        if expired:
            log.warning(
                "%d leases ran out (worker %s not heard from for %.0f s); their jobs go out again",
                len(expired),
                self.in_flight[expired[0]].worker,
                self.lease_s,
            )
        for job_id in expired:
            self.counters.lease_expired += 1
            self.search.requeue(job_id, "lease expired", self.in_flight.pop(job_id).worker)

    def _dispatch(self, now: float) -> None:
        while self.parked and not self.search.done:
            job = self.search.ask()
            if job is None:
                self._check_capacity(now)
                break
            _, query, worker, want = self.parked.popleft()
            batch = [job]
            while len(batch) < want and (job := self.search.ask()) is not None:
                batch.append(job)
            for job in batch:
                job.issuer = self.issuer
            message = encode(
                "jobs",
                self.keys.run_id,
                {"jobs": [job_to_wire(j, self.task.encode_genome(j.genome)) for j in batch]},
            )
            if not _answer(query, message):  # the asker is gone: requeue at once
                log.warning("%d jobs requeued: their reply failed", len(batch))
                for job in batch:
                    self.search.requeue(job.job_id, "reply failed", worker)
                continue
            self._send_out(batch, worker, now + self.lease_s)
            self.counters.jobs_sent += len(batch)
            self.counters.peak_jobs_out = max(self.counters.peak_jobs_out, len(self.in_flight))
        if not self.parked:
            self._starved_since = None  # every request served: nobody waits
        while self.parked and now - self.parked[0][0] > PARK_S:
            _answer(self.parked.popleft()[1], self._idle)
            if self.search.jobs and not self.search.done:
                self.counters.idle_replies += 1

    def _check_capacity(self, now: float) -> None:
        """Say once when, for CAPACITY_S on end, the search had nothing to hand out while
        fewer jobs were out than workers are alive: the population, not the wire, is what
        keeps workers waiting then."""
        alive = len(self.workers_seen - self.gone)
        starved = (
            bool(self.in_flight)
            and len(self.in_flight) < alive
            and self.search.live_front() is not None  # not a brief re-evaluation step
        )
        if not starved:
            self._starved_since = None
            return
        if self._starved_since is None:
            self._starved_since = now
        if self._said_capacity or now - self._starved_since < CAPACITY_S:
            return
        self._said_capacity = True
        log.warning(
            "%d workers, but for %.0f s the search had only %d jobs to hand out (population %s);"
            " the others wait. A larger population keeps more workers busy.",
            alive,
            CAPACITY_S,
            len(self.in_flight),
            self.spec.config.get("population", "?"),
        )
        self.search.events.append(
            {"type": "capacity", "workers": alive, "jobs_out": len(self.in_flight)}
        )

    def _publish_front(self) -> None:
        live = self.search.live_front()
        if live is None:
            return
        epoch, base, version, matrix = live
        if version == self._published_version:
            return
        # the issuer: a worker that outlived this master's dead predecessor may still hold its
        # last front, of the same epoch and base and a higher version, which may dominate what
        # this master's history never reached
        body = {
            "epoch": epoch,
            "base": base,
            "version": version,
            "matrix": matrix,
            "issuer": self.issuer,
        }
        self._front_pub.put(encode("front", self.keys.run_id, body))
        self._published_version = version

    def _say_done(self) -> None:
        """Answer "done" to every job request until the workers have left: a worker whose
        request crosses a slow, lossy link, or who is still finishing its last job, would
        otherwise ask a master that is gone and wait for it for ever."""
        done = encode("done", self.keys.run_id, {"stop_reason": self.search.stop_reason})
        start = time.perf_counter()
        while True:
            while self.parked:
                _answer(self.parked.popleft()[1], done)
            waited = time.perf_counter() - start
            if (
                waited >= DONE_WAIT_S
                or (waited >= DONE_GRACE_S and not self.workers_seen - self.gone)
                or self._stop.requested  # the run has ended: its summary is what is left
            ):
                break
            try:
                kind, data = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            if kind == "query":
                self._on_job_request(data)
            elif kind == "gone":  # told, and left (its jobs no longer matter)
                self.gone.add(data)
            elif kind == "joined":
                self._handle(kind, data)

    # ------------------------------------------------------------- checkpoint
    def checkpoint(self) -> None:
        """The whole search state and where the event log stood."""
        self.rundir.write_checkpoint(
            {
                "spec": self.spec.to_json(),
                "run_id": self.keys.run_id,
                "search": self.search,
                "events_offset": self.rundir.events_size(),
                "counters": self.counters,
                # who held which job when the checkpoint was taken: a resumed master issues
                # these jobs again and names their holders in its requeue events
                "holders": {jid: f.worker for jid, f in self.in_flight.items()},
                # what a resumed master goes on counting: the workers of the run so far, and
                # each genome's failed evaluations (MAX_JOB_FAILURES holds across a restart)
                "workers_seen": self.workers_seen | self.workers_before,
                "job_failures": dict(self.job_failures),
            }
        )

    def _restore(self) -> tuple[Task, Search]:
        state = read_checkpoint(self.out)
        if state["run_id"] and state["run_id"] != self.keys.run_id:  # "": a serial run's
            raise BadInput(
                f"--resume {self.out}: checkpoint is of run {state['run_id']!r}, "
                f"not {self.keys.run_id!r}"
            )
        task, search = restore_search(self.spec, state, self.rundir, run_id=self.keys.run_id)
        self.counters = state["counters"] or ServiceCounters()
        self.workers_before = set(state.get("workers_seen") or ())
        self.job_failures = dict(state.get("job_failures") or {})
        return task, search


def _answer(query: zenoh.Query, payload: bytes) -> bool:
    """Reply to a job request and finish it; False (said) if that failed: the asker is gone."""
    try:
        with query:
            query.reply(query.key_expr, payload)
    except Exception as err:
        log.warning("a reply to a job request failed (%s)", err)
        return False
    return True
