"""Master and workers over real Zenoh sessions, in process, on 127.0.0.1 (multicast off)."""

from __future__ import annotations

import contextlib
import json
import threading
import time

import msgpack
import numpy as np
import pytest
import zenoh
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.jobs import Job, Result
from evo_iupg.common.transport import session
from evo_iupg.common.transport.membership import Members
from evo_iupg.common.transport.session import CampaignKeys, Keys, open_session, session_config
from evo_iupg.common.transport.wire import SCHEMA_VERSION, decode, encode, results_to_wire
from evo_iupg.master import dispatcher, roster, service
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.run import resolve_spec
from evo_iupg.master.rundir import read_events
from evo_iupg.master.service import MasterService
from evo_iupg.worker import service as worker_service
from evo_iupg.worker.service import MAX_BATCH, REPLY_KINDS, CampaignFollower, Worker
from harness import drive, refused_a_link

TASK = "synthetic:SyntheticTask"


def serve(tmp_path, sets, n_workers=3, run_id="t1", before_run=None, task=TASK, **worker_kw):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(task, "tiny", "both", None, sets, seed=3)
    keys = Keys(run_id)
    master = MasterService(
        spec, tmp_path / "run", keys, session_config("peer", [endpoint], []), show_progress=False
    )
    workers = [
        Worker(
            keys, session_config("client", [], [endpoint]), f"w{i}", get_timeout_s=3.0, **worker_kw
        )
        for i in range(n_workers)
    ]
    hook = None if before_run is None else (lambda: before_run(endpoint, keys))
    return drive(master, workers, hook), workers


def test_every_job_is_evaluated_exactly_once(tmp_path):
    summary, workers = serve(tmp_path, {"budget.evaluations": "150", "threshold": "0.99"})
    assert summary["evaluations"] == 150
    events = read_events(tmp_path / "run")
    accepted = [e["job_id"] for e in events if e["type"] == "evaluation"]
    assert len(accepted) == len(set(accepted)) == 150
    assert summary["requeued_jobs"] == 0 and summary["dropped_messages"] == 0
    # beyond the accepted ones, workers only did re-evaluations of void stops, results the
    # search dropped, and at most two batches each (one running, one prefetched) at the end
    done = sum(w.stats.jobs for w in workers)
    extra = summary["void_stops"] + summary["dropped_results"] + 2 * MAX_BATCH * len(workers)
    assert 150 <= done <= 150 + extra
    assert sum(1 for w in workers if w.stats.jobs > 0) >= 2  # the work was shared
    assert summary["workers_seen"] == 3 and summary["jobs_sent"] >= 150


def test_bad_messages_on_every_key_are_dropped_and_counted(tmp_path):
    an_array = {"__nd__": ["<i8", [2], bytes(16)]}  # decoded as a numpy array of two
    bad = [
        b"\x00garbage",
        msgpack.packb({"v": SCHEMA_VERSION + 7, "run": "t2", "kind": "results", "body": {}}),
        encode("results", "someone-else", {"results": [{"job_id": 1}]}),
        encode("results", "t2", {"results": [{"job_id": "not a result"}]}),
        encode("hello", "t2", {"worker": "rogue", "want": "many"}),
        # an infinity where an integer belongs, and envelopes whose fields are not plain values
        encode("hello", "t2", {"worker": "rogue", "want": float("inf")}),
        encode("heartbeat", "t2", {"worker": "rogue", "job_id": float("inf"), "attempt": 0}),
        encode("results", "t2", {"results": [{"job_id": float("inf")}]}),
        msgpack.packb({"v": SCHEMA_VERSION, "run": "t2", "kind": ["results"], "body": {}}),
        msgpack.packb({"v": an_array, "run": "t2", "kind": "results", "body": {}}),
    ]

    def rogue(endpoint, keys):
        session = open_session(session_config("client", [], [endpoint]))
        try:
            time.sleep(0.3)
            for data in bad:
                for key in (keys.result, keys.heartbeat, keys.front):
                    session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
                list(session.get(keys.next, payload=data, timeout=1.0))
        finally:
            session.close()

    summary, workers = serve(
        tmp_path, {"budget.evaluations": "120", "threshold": "0.99"}, run_id="t2", before_run=rogue
    )
    assert summary["evaluations"] == 120  # the run went on
    # results (4), heartbeats (4) and job requests (4) at the master
    assert summary["dropped_messages"] >= 12, summary["drop_reasons"]
    assert set(summary["drop_reasons"]) >= {"result", "heartbeat", "hello"}
    saved = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert saved["dropped_messages"] == summary["dropped_messages"]
    # each worker saw the bad fronts while it was evaluating, or never polled: either way alive
    assert all(w.stats.jobs > 0 for w in workers)


def test_a_result_of_a_dead_masters_job_is_dropped_counted_and_its_cpu_kept(tmp_path):
    """A resumed master reuses its dead predecessor's job ids: a late result of one of those
    jobs names the old issuer and is dropped, whatever job now has its id."""
    late = Result(0, 0, 0, 0, 0, (0,), {0: [0.9, 0.9]}, {0: 4}, None, None, 4, cpu_s=1000.0,
                  worker="ghost", issuer="dead-master")  # fmt: skip

    def predecessor(endpoint, keys):
        session = open_session(session_config("client", [], [endpoint]))
        try:
            time.sleep(0.3)
            data = encode("results", keys.run_id, results_to_wire([late]))
            session.put(keys.result, data, congestion_control=zenoh.CongestionControl.BLOCK)
        finally:
            session.close()

    summary, _ = serve(
        tmp_path, {"budget.evaluations": "60", "threshold": "0.99"}, before_run=predecessor
    )
    assert summary["evaluations"] == 60 and summary["dropped_messages"] == 0
    drops = [e for e in read_events(tmp_path / "run") if e["type"] == "dropped_result"]
    assert [(e["reason"], e["worker"], e["job_id"]) for e in drops if e["worker"] == "ghost"] == [
        ("other master", "ghost", 0)
    ]
    assert summary["dropped_results"] >= 1
    assert summary["cpu_s"] >= 1000.0  # the CPU the dropped result cost counts for the budget


def test_a_flooded_inbox_does_not_keep_the_master_from_its_chores(tmp_path):
    """A master that cannot keep up still checkpoints (and reads Ctrl-C, expires leases,
    publishes the front) between bounded slices of what arrives."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {"budget.evaluations": "30"}, seed=3)
    keys = Keys("flood")
    master = MasterService(
        spec, tmp_path / "run", keys, session_config("peer", [endpoint], []), show_progress=False
    )
    try:
        beat = encode("heartbeat", "flood", {"worker": "w", "job_id": 0, "attempt": 0})
        for _ in range(200_000):  # seconds of work, more than one slice
            master.inbox.put(("heartbeat", beat))
        master._next_checkpoint = 0.0  # due
        master._step(timeout=0.0)
        assert (tmp_path / "run" / "checkpoint.pkl").exists()
        assert master.inbox.qsize() > 0  # it did not wait for the inbox to empty
    finally:
        master.close()


def test_a_worker_that_cannot_run_the_task_fails_the_run_only_while_no_able_one_is_there(
    tmp_path,
):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {"budget.evaluations": "30"}, seed=3)
    master = MasterService(
        spec, tmp_path / "run", Keys("un"), session_config("peer", [endpoint], []),
        show_progress=False,
    )  # fmt: skip
    body = {"worker": "x", "job_id": None, "attempt": None, "genome_id": None, "error": "no gym"}
    cannot = encode("failure", "un", body)
    grace, lately = roster.UNABLE_GRACE_S, roster.UNABLE_LATELY_S
    try:
        t0 = time.perf_counter()
        master._handle("joined", "x")
        master._handle("failure", cannot)
        master.dispatcher.check_workers_can_run(t0)
        master._handle("joined", "able")  # a fresh start: the able worker joins a bit later
        master.dispatcher.check_workers_can_run(t0 + grace + 1)
        assert master.dispatcher.failure is None
        # long after the report, every worker away for a moment (a restart, a blip)
        master._handle("gone", "x")
        master._handle("gone", "able")
        for dt in (0.0, grace + 1):
            master.dispatcher.check_workers_can_run(t0 + lately + 1 + dt)
        assert master.dispatcher.failure is None
        master._handle("joined", "x")  # restarted under its id, perhaps mended: asked again
        assert "x" not in master.dispatcher.roster.unable
        master._handle("failure", cannot)  # still unable, and nobody else there
        now = time.perf_counter()
        master.dispatcher.check_workers_can_run(now)
        assert master.dispatcher.failure is None  # not yet: an able worker may be joining
        master.dispatcher.check_workers_can_run(now + grace)
        assert (
            master.dispatcher.failure
            == "no worker can run task synthetic:SyntheticTask (x: no gym)"
        )
    finally:
        master.close()


def test_a_wall_budget_ends_a_run_that_has_no_worker_left(tmp_path):
    """Budgets were checked only when a result came: a run whose workers had all gone
    outlived its wall budget for as long as none came back."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    sets = {"budget.evaluations": "0", "budget.wall_s": "1"}
    spec = resolve_spec(TASK, "tiny", "both", None, sets, seed=3)
    master = MasterService(
        spec, tmp_path / "run", Keys("alone"), session_config("peer", [endpoint], []),
        show_progress=False,
    )  # fmt: skip
    ended: list[dict] = []
    runner = threading.Thread(target=lambda: ended.append(master.run()), daemon=True)
    try:
        runner.start()
        runner.join(timeout=30)
        if runner.is_alive():  # the bug: end it so that the session can close
            master.search.done = True
            runner.join(timeout=30)
        assert ended and ended[0]["stop_reason"] == "budget.wall_s", ended
        assert ended[0]["evaluations"] == 0
    finally:
        master.close()


def test_a_resumed_master_goes_on_counting_the_runs_workers_and_failures(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {"budget.evaluations": "30"}, seed=3)
    config = session_config("peer", [endpoint], [])
    first = MasterService(spec, tmp_path / "run", Keys("again"), config, show_progress=False)
    body = {"worker": "w1", "job_id": 5, "attempt": 0, "genome_id": 7, "error": "boom"}
    try:
        for worker in ("w1", "w2"):
            first._handle("joined", worker)
        for _ in range(2):
            first._handle("failure", encode("failure", "again", body))
        first.checkpoint()
    finally:
        first.close()
    config = session_config("peer", [endpoint], [])
    resumed = MasterService(
        spec, tmp_path / "run", Keys("again"), config, resume=True, show_progress=False
    )
    try:
        resumed._handle("joined", "w3")
        assert resumed.summary()["workers_seen"] == 3
        # a third failure of genome 7 ends the run, as it would have without the restart
        resumed._handle("failure", encode("failure", "again", body))
        assert (
            resumed.dispatcher.failure is not None
            and "genome 7 failed 3 times" in resumed.dispatcher.failure
        )
    finally:
        resumed.close()


def test_a_worker_with_a_wrong_password_receives_no_job(tmp_path):
    creds = tmp_path / "credentials.txt"
    creds.write_text("worker:right-password\n")
    master_cfg = tmp_path / "master.json5"
    master_cfg.write_text(
        json.dumps({"transport": {"auth": {"usrpwd": {"dictionary_file": str(creds)}}}})
    )

    def worker_cfg(password: str) -> object:
        path = tmp_path / f"worker-{password}.json5"
        auth = {"usrpwd": {"user": "worker", "password": password}}
        path.write_text(json.dumps({"transport": {"auth": auth}}))
        return path

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {"budget.evaluations": "30"}, seed=3)
    keys = Keys("auth")
    master = MasterService(
        spec,
        tmp_path / "run",
        keys,
        session_config("peer", [endpoint], [], master_cfg),
        show_progress=False,
    )
    wrong = session_config("client", [], [endpoint], worker_cfg("wrong-password"))
    assert refused_a_link(keys, wrong)
    right = session_config("client", [], [endpoint], worker_cfg("right-password"))
    assert not refused_a_link(keys, right)  # the control: the right one links
    good = Worker(
        keys, session_config("client", [], [endpoint], worker_cfg("right-password")), "ok"
    )
    summary = drive(master, [good])
    assert summary["evaluations"] == 30 and good.stats.jobs >= 30


def test_more_workers_than_the_population_keeps_busy_finish_the_run_and_it_is_said(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(dispatcher, "CAPACITY_S", 0.1)  # the run is short
    sets = {"budget.evaluations": "400", "threshold": "0.99", "population": "6"}
    summary, _ = serve(tmp_path, sets, n_workers=12)
    assert summary["evaluations"] == 400  # no deadlock, nothing lost
    events = read_events(tmp_path / "run")
    accepted = [e["job_id"] for e in events if e["type"] == "evaluation"]
    assert len(accepted) == len(set(accepted)) == 400
    assert summary["peak_jobs_out"] <= 6 < summary["workers_seen"] == 12
    said = [e for e in events if e["type"] == "capacity"]
    assert len(said) == 1 and said[0]["workers"] > said[0]["jobs_out"]


def test_cheap_jobs_results_travel_one_message_per_batch(tmp_path, monkeypatch):
    """A worker holding a batch of cheap jobs sends their results together (one put, one
    decode at the master); with batches of one, every job is its own message."""
    # a batch's worth of work is 1 s here: no batch of these jobs outlasts it, however loaded
    # the machine, so none has its results split in two messages by the clock
    monkeypatch.setattr(worker_service, "BATCH_S", 1.0)
    summary, workers = serve(tmp_path / "a", {"budget.evaluations": "150", "threshold": "0.99"})
    assert summary["evaluations"] == 150 and summary["dropped_messages"] == 0
    jobs = sum(w.stats.jobs for w in workers)
    messages = sum(w.stats.result_messages for w in workers)
    batches = sum(w.stats.job_batches for w in workers)
    assert messages == batches < jobs, (messages, batches, jobs)
    monkeypatch.undo()
    summary, workers = serve(
        tmp_path / "b", {"budget.evaluations": "60", "threshold": "0.99"}, max_batch=1
    )
    assert summary["evaluations"] == 60
    assert all(w.stats.result_messages == w.stats.jobs for w in workers)


def test_a_batch_that_outlasts_its_time_sends_each_result_as_it_is_finished(tmp_path, monkeypatch):
    """Results of a batch wait for its later jobs only for BATCH_S: with none to spare, every
    job of a batch of eight goes back in its own message, and the master gets them all."""
    monkeypatch.setattr(worker_service, "BATCH_S", 0.0)
    monkeypatch.setattr(Worker, "_want", lambda self, max_jobs, held=0: 8)
    summary, workers = serve(tmp_path, {"budget.evaluations": "60", "threshold": "0.99"})
    assert summary["evaluations"] == 60 and summary["dropped_messages"] == 0
    jobs = sum(w.stats.jobs for w in workers)
    batches = sum(w.stats.job_batches for w in workers)
    assert sum(w.stats.result_messages for w in workers) == jobs > batches, (jobs, batches)


class _LosesAReply(Worker):
    """Drops the jobs of its first batch as if their reply had come after its wait for it
    ended: it still holds its liveliness token and goes on working."""

    lost: list[int]

    def _jobs_of(self, body):
        jobs = super()._jobs_of(body)
        if not hasattr(self, "lost"):
            self.lost = [job.job_id for job in jobs]
            return []
        return jobs


def test_jobs_a_worker_passed_over_are_requeued_when_a_later_ones_result_arrives(tmp_path):
    """The worker's next result shows the jobs sent before it never reached it; they are
    handed out again at once, not after a lease its heartbeats could keep alive for ever."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    sets = {"budget.evaluations": "80", "threshold": "0.99", "lease_s": "600"}
    spec = resolve_spec(TASK, "tiny", "both", None, sets, seed=3)
    keys = Keys("t-lost")
    master = MasterService(
        spec, tmp_path / "run", keys, session_config("peer", [endpoint], []), show_progress=False
    )
    worker = _LosesAReply(keys, session_config("client", [], [endpoint]), "w0", get_timeout_s=3.0)
    summary = drive(master, [worker])
    assert worker.lost, "the first batch held no job"
    events = read_events(tmp_path / "run")
    requeues = [e for e in events if e["type"] == "requeue"]
    assert sorted(e["job_id"] for e in requeues) == sorted(worker.lost)
    assert {e["why"] for e in requeues} == {"passed over"}
    assert summary["passed_over"] == len(worker.lost) and summary["lease_expired"] == 0
    # each lost job's genome was evaluated afterwards, once, in its next attempt
    evaluated = [e for e in events if e["type"] == "evaluation"]
    lost_genomes = {e["genome_id"] for e in requeues}
    assert all(sum(e["genome_id"] == g for e in evaluated) == 1 for g in lost_genomes)
    assert summary["evaluations"] == 80 and summary["wall_s"] < 60


def test_steps_longer_than_the_lease_still_get_their_jobs_done_and_it_is_said(tmp_path, caplog):
    """A worker is heard from between steps only: with every step longer than the lease each
    attempt is given up for lost before it ends. Its result, coming before the retry's,
    answers the job; before, every attempt's result came too late and the run never moved."""
    sets = {
        "budget.evaluations": "6",
        "budget.wall_s": "60",  # a run that never moves ends here, and fails the test
        "steps_per_env": "2",
        "step_s": "0.4",
        "lease_s": "0.3",
    }
    with caplog.at_level("WARNING", logger="evo.master"):
        summary, _ = serve(tmp_path, sets, n_workers=2, task="synthetic:SlowStepTask")
    assert summary["stop_reason"] == "budget.evaluations"
    assert summary["evaluations"] == 6
    assert summary["lease_expired"] >= 1 and summary["late_results_taken"] >= 1
    events = read_events(tmp_path / "run")
    late = [e for e in events if e["type"] == "late_result"]
    assert len(late) == summary["late_results_taken"]
    accepted = [e["job_id"] for e in events if e["type"] == "evaluation"]
    assert len(accepted) == len(set(accepted)) == 6
    said = [r.getMessage() for r in caplog.records if "raise lease_s" in r.getMessage()]
    assert len(said) == 1, said


def test_a_worker_that_asks_after_the_grace_still_hears_done(tmp_path):
    # a worker whose request crosses a slow, lossy link, or that is still on its last job,
    # asks after the run has ended: the master keeps answering while such a worker is there
    heard: list[object] = []
    threads: list[threading.Thread] = []

    def late(endpoint, keys):
        def ask_late() -> None:
            session = open_session(session_config("client", [], [endpoint]))
            token = session.liveliness().declare_token(keys.worker("late", "c1"))
            try:
                run_dir = tmp_path / "run"
                deadline = time.monotonic() + 60
                while time.monotonic() < deadline:  # the run's end is logged
                    if any(e["type"] == "budget" for e in read_events(run_dir)):
                        break
                    time.sleep(0.05)
                time.sleep(service.DONE_GRACE_S + 0.5)
                hello = encode("hello", keys.run_id, {"worker": "late", "want": 1})
                for reply in session.get(keys.next, payload=hello, timeout=3.0):
                    if reply.ok is not None:
                        heard.append(decode(reply.ok.payload.to_bytes(), keys.run_id)[0])
            finally:
                token.undeclare()
                session.close()

        thread = threading.Thread(target=ask_late, daemon=True)
        thread.start()
        threads.append(thread)

    summary, _ = serve(
        tmp_path, {"budget.evaluations": "40", "threshold": "0.99"}, run_id="t9", before_run=late
    )
    threads[0].join(timeout=30)
    assert summary["evaluations"] == 40
    assert heard == ["done"]


def test_a_worker_without_a_link_or_without_a_master_says_so_while_it_waits(monkeypatch, caplog):
    """A wrong endpoint, certificate, password or run id looks like a master not up yet:
    a waiting worker says which it is waiting for (after NOTE_AFTER_S, then now and then)."""
    import logging

    monkeypatch.setattr(session, "NOTE_AFTER_S", 0.0)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with caplog.at_level(logging.WARNING, logger="evo.worker"):
        with pytest.raises(BadInput, match="no master reached within --max-idle-s 1 s"):
            worker_service.open_waiting(session_config("client", [], [endpoint]), 1.0)
        assert f"no link to {endpoint} after" in caplog.text and "password" in caplog.text
        caplog.clear()
        with open_session(session_config("peer", [endpoint], [])):  # a network, no master
            config = session_config("client", [], [endpoint])
            with Worker(Keys("nobody"), config, "w", get_timeout_s=0.3, max_idle_s=1.0) as w:
                assert w.run() == 0
        assert w.ended == "idle" and not w.joined
        assert "no master answers for run 'nobody' after" in caplog.text


def test_a_second_worker_with_the_id_of_a_live_one_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(worker_service, "ID_FREE_WAIT_S", 0.5)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys = Keys("twins")
    with open_session(session_config("peer", [endpoint], [])):
        with Worker(keys, session_config("client", [], [endpoint]), "twin"):
            with pytest.raises(BadInput, match="worker id 'twin' is in use by another worker"):
                Worker(keys, session_config("client", [], [endpoint]), "twin")
            # another id, or the same id in another run, is free
            Worker(keys, session_config("client", [], [endpoint]), "twin-2").close()
            Worker(Keys("other"), session_config("client", [], [endpoint]), "twin").close()
            with pytest.raises(BadInput, match="--id"):  # it names a key: no wildcards
                Worker(keys, session_config("client", [], [endpoint]), "*")
        # once the first has left, its id is free again
        Worker(keys, session_config("client", [], [endpoint]), "twin").close()


def _claim_together(
    keys: Keys, endpoints: tuple[str, str], worker_id: str
) -> tuple[list, list[str]]:
    """Two workers of one id on sessions opened first (one linked to each endpoint), claiming
    it at one moment: the kept workers (closed) and the refusals."""
    sessions = [open_session(session_config("client", [], [e])) for e in endpoints]
    start = threading.Barrier(2, timeout=20)
    kept: list[Worker] = []
    refused: list[str] = []

    def claim(s: zenoh.Session) -> None:
        start.wait()
        try:
            kept.append(Worker(keys, None, worker_id, session=s))
        except BadInput as err:
            refused.append(str(err))

    threads = [threading.Thread(target=claim, args=(s,)) for s in sessions]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    for w in kept:
        w.close()
    for s in sessions:
        s.close()
    return kept, refused


@pytest.mark.parametrize("route", ["one router", "two routers"])
def test_of_two_workers_started_together_with_one_id_exactly_one_keeps_it(monkeypatch, route):
    # two routers: one twin on the master's own, the other on a site router linked to it
    monkeypatch.setattr(worker_service, "ID_FREE_WAIT_S", 1.5)  # how long the refused one tries
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    site = f"tcp/127.0.0.1:{free_loopback_port()}"
    with contextlib.ExitStack() as stack:
        stack.enter_context(open_session(session_config("peer", [endpoint], [])))
        endpoints = (endpoint, endpoint)
        if route == "two routers":
            stack.enter_context(open_session(session_config("router", [site], [endpoint])))
            endpoints = (endpoint, site)
        for round_ in range(4):
            kept, refused = _claim_together(Keys("race"), endpoints, "twin")
            assert len(kept) == 1 and len(refused) == 1, (round_, refused)
            assert "worker id 'twin' is in use" in refused[0]


def test_an_id_is_held_by_its_oldest_claim_and_a_replacement_takes_it_over():
    told: list[tuple[str, str]] = []
    members = Members(lambda kind, worker: told.append((kind, worker)))
    keys = Keys("m")
    members.update(keys.worker("w", "c1"), alive=True)
    members.update(keys.worker("w", "c2"), alive=True)  # a twin, refused: nothing to tell
    members.update(keys.worker("w", "c2"), alive=False)
    members.update(keys.worker("v", "c3"), alive=True)
    assert told == [("joined", "w"), ("joined", "v")] and len(members) == 2
    told.clear()
    # a replacement started before the old one stopped: the old one's going is heard
    members.update(keys.worker("w", "c4"), alive=True)
    members.update(keys.worker("w", "c1"), alive=False)
    assert told == [("gone", "w"), ("joined", "w")]
    told.clear()
    members.update(keys.worker("w", "c4"), alive=False)
    members.update(keys.worker("w", "c4"), alive=False)  # told twice
    assert told == [("gone", "w")] and len(members) == 1


def test_a_twin_refused_mid_run_costs_the_worker_holding_the_id_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(worker_service, "ID_FREE_WAIT_S", 0.5)
    refused: list[str] = []

    def twin_mid_run(endpoint, keys):
        def attempt() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:  # the run is under way, w0 holds jobs
                if sum(e["type"] == "evaluation" for e in read_events(tmp_path / "run")) >= 20:
                    break
                time.sleep(0.05)
            try:
                Worker(keys, session_config("client", [], [endpoint]), "w0").close()
            except BadInput as err:
                refused.append(str(err))

        threading.Thread(target=attempt, daemon=True).start()

    sets = {"budget.evaluations": "200", "threshold": "0.99", "step_s": "0.002"}
    summary, _ = serve(tmp_path, sets, before_run=twin_mid_run, task="synthetic:SlowStepTask")
    assert len(refused) == 1 and "worker id 'w0' is in use" in refused[0]
    assert summary["evaluations"] == 200 and summary["workers_seen"] == 3
    assert summary["workers_lost"] == 0 and summary["requeued_jobs"] == 0


def _until(predicate, timeout_s=10.0, tick=None):
    """Wait (calling ``tick`` meanwhile) until ``predicate()``; its last value."""
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        if tick is not None:
            tick()
        time.sleep(0.01)
    return predicate()


def test_a_malformed_message_of_each_kind_the_master_reads_is_one_counted_drop(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(TASK, "tiny", "both", None, {}, seed=3)
    keys = Keys("drops")
    master = MasterService(
        spec, tmp_path / "run", keys, session_config("peer", [endpoint], []), show_progress=False
    )
    rogue = open_session(session_config("client", [], [endpoint]))
    try:
        time.sleep(0.3)
        put = {"congestion_control": zenoh.CongestionControl.BLOCK}
        rogue.put(keys.result, encode("results", "drops", {"results": "none"}), **put)
        rogue.put(keys.heartbeat, encode("heartbeat", "drops", {"worker": "w", "job_id": 1}), **put)
        asks = [
            (keys.next, encode("hello", "drops", {"worker": "w", "want": 2.5})),
            (keys.failure, encode("failure", "drops", {"worker": "w", "error": "e"})),
            (keys.failure, encode("leaving", "drops", {"worker": None})),
        ]
        for key, data in asks:
            rogue.get(key, payload=data, timeout=2.0)  # the replies are not waited for
        want = {"result": 1, "heartbeat": 1, "hello": 1, "failure": 2}
        assert _until(
            lambda: master.dispatcher.counters.drop_reasons == want, tick=lambda: master._step(0.01)
        )
        for _ in range(20):  # nothing more comes of them
            master._step(0.01)
        assert (
            master.dispatcher.counters.drop_reasons == want
            and master.dispatcher.counters.dropped_messages == 5
        )
        assert (
            not master.dispatcher.parked
            and not master.dispatcher.roster.leaving
            and not master.dispatcher.roster.unable
        )
    finally:
        rogue.close()
        master.close()


def test_a_malformed_message_of_each_kind_a_worker_reads_is_one_counted_drop():
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys, campaign = Keys("wdrops"), CampaignKeys("cdrops")
    site = open_session(session_config("peer", [endpoint], []))
    replies = {
        keys.config: [encode("config", "wdrops", {"task": TASK, "stopping": "both"})],
        # what a job request is answered with, one bad body of each kind in turn
        keys.next: [
            encode("jobs", "wdrops", {"jobs": {"job_id": 1}}),
            encode("idle", "wdrops", ["idle"]),
            encode("done", "wdrops", {"stop_reason": 7}),
        ],
        keys.failure: [encode("ack", "wdrops", None)],
        campaign.current: [encode("current", "cdrops", {"run_id": "a/b", "finished": False})],
    }

    def answer(key):
        def reply(query):
            with query:
                query.reply(query.key_expr, replies[key].pop(0))

        return reply

    queryables = [site.declare_queryable(key, answer(key)) for key in replies]
    front = site.declare_publisher(keys.front, congestion_control=zenoh.CongestionControl.BLOCK)
    worker = Worker(keys, session_config("client", [], [endpoint]), "w", get_timeout_s=2.0)
    follower = CampaignFollower(
        campaign, session_config("client", [], [endpoint]), "f", get_timeout_s=2.0
    )
    try:
        time.sleep(0.3)
        drops = worker.stats
        assert not worker._ensure_task() and drops.dropped_messages == 1  # config
        for seen in (2, 3, 4):  # jobs, idle, done
            reply = worker._receive(worker._request(keys.next, worker._hello(0)), *REPLY_KINDS)
            assert reply is None and drops.dropped_messages == seen
        worker._report_failure(None, "cannot")  # ack
        assert drops.dropped_messages == 5
        poll = worker._bar_source(Job(1, 1, None, 0, 0, (0,), (0,)))
        bad_front = {"epoch": 0, "base": 0, "version": 9, "matrix": np.ones(2)}  # not a matrix
        front.put(encode("front", "wdrops", bad_front))
        assert _until(lambda: poll() is None and drops.dropped_messages == 6)
        assert follower.current() is None and follower.stats.dropped_messages == 1  # current
        assert not any(replies.values())  # every bad message was read once, and only once
    finally:
        follower.close()
        worker.close()
        for queryable in queryables:
            queryable.undeclare()
        site.close()
