"""``evo-master``: the search driven by results arriving asynchronously over Zenoh.

One thread owns all state. Zenoh callbacks (:class:`~evo_iupg.master.endpoints.RunEndpoints`)
only put what arrives (job requests, results, heartbeats, workers joining and leaving) into an
inbox; the loop takes it from there and hands each message to the
:class:`~evo_iupg.master.dispatcher.Dispatcher` (the lease book, the roster, the parked
requests, the failure policy), then does the chores: the jobs of vanished workers and of
expired leases requeued, parked requests served, the front published whenever it changes, and
a checkpoint every ``checkpoint_s``. This class owns the session, the run directory, the
checkpoint and the summary.

A run that cannot go on ends with :class:`RunFailed` (checkpoint and summary written) instead of
waiting forever: when every worker still there has reported that it cannot build the task, or
when one genome's evaluation has failed ``MAX_JOB_FAILURES`` times (a task that raises on a
genome raises on every attempt; a worker lost while evaluating it counts as a failure).
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh
from evo_iupg.common.core.errors import BadInput, ForcedStop, RunFailed
from evo_iupg.common.core.task import Task
from evo_iupg.common.transport.session import Keys, open_session
from evo_iupg.common.transport.wire import Ack, Config, Done, pack
from evo_iupg.master.dispatcher import Dispatcher, ServiceCounters
from evo_iupg.master.endpoints import RunEndpoints
from evo_iupg.master.leases import Lease
from evo_iupg.master.progress import Progress
from evo_iupg.master.roster import UNABLE_GRACE_S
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

DONE_GRACE_S = 1.0  # after the run ends, keep telling askers "done" at least this long,
DONE_WAIT_S = 5.0  # and until every worker still there has left, at most this long
STEP_S = 0.05  # the longest the loop handles messages before its chores (see _step)
#: the names these had before they moved: a checkpoint pickles its ServiceCounters by the
#: name of the module it was defined in, which an older checkpoint says was this one
__all__ = ["InFlight", "MasterService", "ServiceCounters"]
InFlight = Lease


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
        self.checkpoint_s = float(spec.config["checkpoint_s"])
        self.inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        #: entered once this master holds the run directory, until :meth:`close`: from then
        #: on a stop signal only asks the run to stop (its first step writes the checkpoint,
        #: summary and best genome), so that no interrupt leaves the directory half written
        self._stop = StopRequest()
        state = None
        if resume:
            self._take_rundir(resume=True)
            try:
                self.task, self.search, state = self._restore()
            except BaseException:
                self._let_rundir_go()
                raise
        else:
            self.task, self.search = build(spec)  # bad config fails before the run directory
        self.dispatcher = _dispatcher_for(spec, keys, self.task, self.search, state)
        self.progress = Progress(spec, enabled=show_progress, run_id=keys.run_id)
        #: asked about once a second, if set: why nobody is left to serve the run (a runner
        #: that started its own workers knows when they have all exited), or None
        self.unserved: Callable[[], str | None] | None = None
        self._next_unserved_check = 0.0
        self._next_checkpoint = time.perf_counter() + self.checkpoint_s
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
        config_reply, ack = pack(Config(spec), keys.run_id), pack(Ack(), keys.run_id)
        self.endpoints = RunEndpoints(self.session, keys, self.inbox, config_reply, ack)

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

    def close(self) -> None:
        try:
            if self._owns_session:
                self.session.close()
            else:  # the session goes on serving other runs: take this run's keys off it
                self.dispatcher.drop_all_parked()
                self.endpoints.undeclare()
        finally:
            try:
                self.task.close()
            finally:
                self._let_rundir_go()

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
                    if self.dispatcher.failure is not None:
                        self.search.stop_reason = "failed"
                        break
                    self._step(timeout=0.02)
                    alive = len(self.dispatcher.roster.alive)
                    self.progress.update(self.search, workers_alive=alive)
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
        if self.dispatcher.failure is not None:
            raise RunFailed(f"{self.dispatcher.failure} (checkpoint in {self.out})")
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
        counters, dispatcher = self.dispatcher.counters, self.dispatcher
        result = summary(self.spec, self.search, counters.dropped_messages)
        result["drop_reasons"] = dict(counters.drop_reasons)
        for name in ("lease_expired", "passed_over", "workers_lost", "workers_left"):
            result[name] = getattr(counters, name)
        result["workers_seen"] = len(dispatcher.roster.everyone())
        for name in ("jobs_sent", "failures", "idle_replies", "peak_jobs_out"):
            result[name] = getattr(counters, name)
        if dispatcher.failure is not None:
            result["failure"] = dispatcher.failure
        result["run_id"] = self.keys.run_id
        return result

    def _step(self, timeout: float) -> None:
        dispatcher = self.dispatcher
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
            if dispatcher.parked:
                # a worker waits: answer it before the next results are told, or a steady
                # stream of results would keep it waiting while its core sits idle
                dispatcher.dispatch(time.perf_counter())
            if time.perf_counter() >= until:
                break
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                item = None
        now = time.perf_counter()
        self.search.check_budget()
        self._check_served(now)
        dispatcher.expire_leases(now)
        # jobs first (a worker is waiting); a job's bar is the current front and it names the
        # version, so publishing after it cannot let a worker use an older front
        dispatcher.dispatch(now)
        front = dispatcher.new_front()
        if front is not None:
            self.endpoints.publish_front(front)
        self.rundir.log(self.search.drain_events())
        if now >= self._next_checkpoint:
            self.checkpoint()
            self._next_checkpoint = now + self.checkpoint_s

    def _check_served(self, now: float) -> None:
        """Fail the run when no worker is left that can serve it."""
        unserved = None
        if self.unserved is not None and now >= self._next_unserved_check:
            self._next_unserved_check = now + 1.0
            unserved = self.unserved()
        # no worker is coming: one that said why it cannot is the better reason
        self.dispatcher.check_workers_can_run(now, grace_s=0.0 if unserved else UNABLE_GRACE_S)
        if unserved is not None and self.dispatcher.failure is None:
            self.dispatcher.failure = unserved

    def _handle(self, kind: str, data: Any) -> None:
        dispatcher = self.dispatcher
        if kind == "query":
            dispatcher.on_job_request(data)
        elif kind == "result":
            dispatcher.on_results(data)
        elif kind == "heartbeat":
            dispatcher.on_heartbeat(data)
        elif kind == "joined":
            dispatcher.roster.join(data)
        elif kind == "gone":
            dispatcher.on_worker_gone(data)
        elif kind == "failure":
            dispatcher.on_failure(data)

    def _say_done(self) -> None:
        """Answer "done" to every job request until the workers have left: a worker whose
        request crosses a slow, lossy link, or who is still finishing its last job, would
        otherwise ask a master that is gone and wait for it for ever."""
        done = pack(Done(self.search.stop_reason), self.keys.run_id)
        dispatcher = self.dispatcher
        start = time.perf_counter()
        while True:
            dispatcher.answer_parked(done)
            waited = time.perf_counter() - start
            if (
                waited >= DONE_WAIT_S
                or (waited >= DONE_GRACE_S and not dispatcher.roster.alive)
                or self._stop.requested  # the run has ended: its summary is what is left
            ):
                break
            try:
                kind, data = self.inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            if kind == "query":
                dispatcher.on_job_request(data)
            elif kind == "gone":  # told, and left (its jobs no longer matter)
                dispatcher.roster.lose(data)
            elif kind == "joined":
                self._handle(kind, data)

    # ------------------------------------------------------------- checkpoint
    def checkpoint(self) -> None:
        """The whole search state and where the event log stood."""
        dispatcher = self.dispatcher
        self.rundir.write_checkpoint(
            {
                "spec": self.spec.to_json(),
                "run_id": self.keys.run_id,
                "search": self.search,
                "events_offset": self.rundir.events_size(),
                "counters": dispatcher.counters,
                # who held which job when the checkpoint was taken: a resumed master issues
                # these jobs again and names their holders in its requeue events
                "holders": dispatcher.leases.holders(),
                # what a resumed master goes on counting (see _dispatcher_for)
                "workers_seen": dispatcher.roster.everyone(),
                "job_failures": dict(dispatcher.job_failures),
            }
        )

    def _restore(self) -> tuple[Task, Search, dict[str, Any]]:
        state = read_checkpoint(self.out)
        if state["run_id"] and state["run_id"] != self.keys.run_id:  # "": a serial run's
            raise BadInput(
                f"--resume {self.out}: checkpoint is of run {state['run_id']!r}, "
                f"not {self.keys.run_id!r}"
            )
        task, search = restore_search(self.spec, state, self.rundir, run_id=self.keys.run_id)
        return task, search, state


def _dispatcher_for(
    spec: RunSpec, keys: Keys, task: Task, search: Search, state: dict[str, Any] | None
) -> Dispatcher:
    """The protocol's state: fresh, or what a checkpoint goes on counting (the workers of the
    run so far; each genome's failed evaluations, so MAX_JOB_FAILURES holds across a
    restart)."""
    counters = None if state is None else state["counters"]
    dispatcher = Dispatcher(spec, keys, task, search, discards_failed_genomes(spec), counters)
    if state is not None:
        dispatcher.roster.before = set(state.get("workers_seen") or ())
        dispatcher.job_failures = dict(state.get("job_failures") or {})
    return dispatcher
