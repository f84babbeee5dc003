"""Network partitions with real processes: a worker in its own network namespace.

The master listens on loopback and on the root end of a link into a network namespace
(:mod:`netns`); one worker connects over loopback, the other from inside the namespace over
that link. The tests cut the link (every packet dropped, both ways) while the namespaced worker
holds a job, or make it slow and lossy for a whole run, and check what the master promises: a
job whose worker went silent is requeued and finished by the other worker, the silent worker
comes back and goes on working, a result that arrives after its job was requeued is dropped
and counted, and the log holds every accepted evaluation exactly once.

Three cases: over a veth pair, a cut longer than the run's lease but shorter than Zenoh's link
lease (the TCP connection and the liveliness token survive: the job is requeued by its lease,
and the worker's result, queued in the socket during the cut, arrives late and is dropped);
over a veth pair, a cut longer than Zenoh's link lease (the link closes, the liveliness token
goes, the job is requeued at once as the lost worker's, and the worker's session reconnects by
itself); and a whole run over a link with 100 ms delay and 5 % loss each way (a TUN pair and a
forwarder that delays and drops: ``tc netem`` is not in every kernel, this sandbox's included).

The task is :class:`SleepyTask` below, loaded by the processes as ``test_partition:SleepyTask``
(cwd is this directory): every step sleeps, so jobs take a known wall time without loading the
machine, and no genome can meet its threshold, so the run never shapes (one epoch, no
re-evaluations) and each genome is evaluated exactly once.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, ClassVar

import netns
import numpy as np
import pytest
from cli_runner import command
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task

pytestmark = pytest.mark.slow  # real processes and a network namespace; still in the default suite

HERE = Path(__file__).parent
TASK = "test_partition:SleepyTask"


class SleepyTask(Task):
    """Two environments, one objective; each step sleeps ``step_s``. A genome's value in an
    environment peaks at 0.9 inside the box (so genomes clipped to its bounds do not tie);
    the threshold is 1.0: nothing is ever conquered."""

    name: ClassVar[str] = "sleepy"
    fields: ClassVar[dict[str, Field]] = {
        "step_s": Field(float, 0.03, 0.0, 10.0, "seconds each step sleeps"),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {"population": 8, "steps_per_env": 10, "mutation_rate": 0.5},
        "small": {"population": 8, "steps_per_env": 10, "mutation_rate": 0.5},
        "tiny": {"population": 8, "steps_per_env": 10, "mutation_rate": 0.5},
    }
    space = BoxSpace.of([GeneBlock("x", 6, 0.0, 1.0)])

    @property
    def objectives(self) -> tuple[Objective, ...]:
        return (Objective("f", 1.0, 1.0),)

    @property
    def environments(self) -> tuple[int, ...]:
        return (0, 1)

    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        centre = 0.6 if env_id == 0 else 0.4
        level = 0.9 * float(np.mean(1.0 - (np.asarray(genome) - centre) ** 2))
        step_s = float(self.config["step_s"])
        for _ in range(self.steps_per_env):
            time.sleep(step_s)
            yield (level,)


# ---------------------------------------------------------------------------------- harness
def free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def tail(path: Path, n: int = 25) -> str:
    if not path.exists():
        return f"({path.name}: missing)"
    lines = path.read_text(errors="replace").splitlines()
    return "\n".join(lines[-n:]) or f"({path.name}: empty)"


class Partition:
    """A master on loopback and on the veth link, worker ``wlo`` on loopback, ``wns`` in the
    namespace. Every process writes its output to a file in the run's parent directory."""

    def __init__(self, tmp_path: Path, link: netns.Link, name: str) -> None:
        self.link = link
        self.run_id = f"part-{name}-{os.getpid()}"
        self.tmp = tmp_path
        self.out = tmp_path / name
        self.loopback = f"tcp/127.0.0.1:{free_port('127.0.0.1')}"
        self.remote = f"tcp/{link.root_ip}:{free_port(link.root_ip)}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.t0 = time.monotonic()
        self.marks: list[str] = []

    def mark(self, what: str) -> None:
        self.marks.append(f"{time.monotonic() - self.t0:6.2f}s {what}")

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        with open(self.tmp / f"{name}.log", "wb") as log:
            proc = subprocess.Popen(
                args, cwd=HERE, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT
            )
        self.procs[name] = proc
        return proc

    def start(
        self,
        sets: list[str],
        stopping: str = "both",
        lease_ms: int | None = None,
        wns_lease_ms: int | None = None,
    ) -> None:
        """``lease_ms``: the master's Zenoh link lease; ``wns_lease_ms``: the namespaced
        worker's (each side announces its own: the other closes the link after that long
        without hearing from it)."""
        args = [*command("evo-master"), TASK, "--run-id", self.run_id, "--quiet"]
        args += ["--stopping", stopping]
        args += ["--listen", self.loopback, "--listen", self.remote]
        args += ["--preset", "tiny", "--seed", "3", "--out", str(self.out)]
        if lease_ms is not None:
            args += ["--lease-ms", str(lease_ms)]
        for s in sets:
            args += ["--set", s]
        self._spawn("master", args)
        worker = [*command("evo-worker"), "--run-id", self.run_id]
        self._spawn("wlo", [*worker, "--connect", self.loopback, "--id", "wlo"])
        ns_args = [*self.link.exec_prefix(), *worker, "--connect", self.remote, "--id", "wns"]
        if wns_lease_ms is not None:
            ns_args += ["--lease-ms", str(wns_lease_ms)]
        self._spawn("wns", ns_args)
        self.mark("started master, wlo, wns")

    # ------------------------------------------------------------------ reading the run
    def events(self) -> list[dict[str, Any]]:
        """The complete lines of events.jsonl (flushed at every checkpoint)."""
        path = self.out / "events.jsonl"
        if not path.exists():
            return []
        text = path.read_text()
        return [json.loads(line) for line in text[: text.rfind("\n") + 1].splitlines()]

    def evaluations(self, worker: str | None = None, since: int = 0) -> list[dict[str, Any]]:
        return [
            e
            for e in self.events()[since:]
            if e["type"] == "evaluation" and (worker is None or e["worker"] == worker)
        ]

    def diagnostics(self) -> str:
        parts = ["timeline:\n  " + "\n  ".join(self.marks)]
        for name, proc in self.procs.items():
            log = tail(self.tmp / f"{name}.log")
            parts.append(f"--- {name} (rc {proc.poll()}), log tail:\n{log}")
        events = self.out / "events.jsonl"
        parts.append(f"--- events.jsonl tail:\n{tail(events, 15)}")
        summary = self.out / "summary.json"
        if summary.exists():
            parts.append(f"--- summary.json:\n{summary.read_text()[:3000]}")
        with contextlib.suppress(Exception):
            parts.append(f"--- link {self.link.name}:\n{self.link.describe()}")
        return "\n".join(parts)

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                self.mark(what)
                return
            master = self.procs["master"]
            if master.poll() is not None:
                raise AssertionError(f"the master exited ({master.returncode}) before {what}")
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout:.0f}s waiting for {what}")

    def finish(self, timeout: float) -> dict[str, Any]:
        master = self.procs["master"]
        try:
            master.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the master did not finish within {timeout:.0f}s") from None
        self.mark(f"master exited {master.returncode}")
        assert master.returncode == 0, f"master exit code {master.returncode}"
        for name in ("wlo", "wns"):  # told "done", they leave by themselves
            try:
                self.procs[name].wait(timeout=20)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"worker {name} did not leave after the run") from None
        return json.loads((self.out / "summary.json").read_text())

    def close(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=10)


@pytest.fixture
def partition(tmp_path):
    """``make(name, kind)``: a :class:`Partition` over a new ``kind`` link ("veth" or
    "emulated"), or a skip naming why there is none. On the way out its processes are killed
    before its namespace goes, and its diagnostics are printed (pytest shows them on failure)."""
    made: list[Partition] = []
    links = contextlib.ExitStack()

    def make(name: str, kind: str) -> Partition:
        reason = netns.unavailable(kind)
        if reason is not None:
            pytest.skip(f"network namespaces unavailable: {reason}")
        link = links.enter_context(netns.veth_link() if kind == "veth" else netns.emulated_link())
        made.append(Partition(tmp_path, link, name))
        return made[-1]

    try:
        yield make
    finally:
        for p in made:
            p.close()
        for p in made:
            print(p.diagnostics())
        links.close()


# ------------------------------------------------------------------------------- the checks
def check_exact(p: Partition, summary: dict[str, Any]) -> dict[str, Any]:
    """The invariants every run keeps, whatever the network did; returns what it counted.

    - every accepted evaluation is logged once: as many evaluation events as the summary's
      ``evaluations``, numbered 1..N in order, no job id twice (a job is accepted once) and no
      genome twice (one epoch: a genome's job, retried or not, is accepted once);
    - every dropped result is counted: the summary's ``dropped_results`` equals the
      ``dropped_result`` events;
    - every requeue is accounted for: a requeued job is retried with attempt + 1 (as is a void
      stop), so the attempts of the accepted evaluations plus those of the jobs still out at
      the end (the final checkpoint) add up to the requeues plus the void stops.
    """
    from evo_iupg.master.rundir import read_checkpoint

    events = p.events()
    evals = [e for e in events if e["type"] == "evaluation"]
    assert summary["training_set"] == summary["training_set"][:1], "the run shaped"
    assert len(evals) == summary["evaluations"], "evaluation events != summary evaluations"
    assert [e["evaluations"] for e in evals] == list(range(1, len(evals) + 1))
    twice = [k for k, n in Counter(e["job_id"] for e in evals).items() if n > 1]
    assert not twice, f"job ids accepted twice: {twice}"
    twice = [k for k, n in Counter((e["genome_id"], e["kind"]) for e in evals).items() if n > 1]
    assert not twice, f"(genome_id, kind) evaluated twice: {twice}"
    assert {e["worker"] for e in evals} <= {"wlo", "wns"}
    dropped = [e for e in events if e["type"] == "dropped_result"]
    assert summary["dropped_results"] == len(dropped), "dropped results not all counted"
    requeues = [e for e in events if e["type"] == "requeue"]
    void_stops = [e for e in events if e["type"] == "void_stop"]
    assert summary["requeued_jobs"] == len(requeues), "requeued_jobs != requeue events"
    assert summary["void_stops"] == len(void_stops)
    search = read_checkpoint(p.out)["search"]
    out_at_end = sum(j.attempt for j in search.jobs.values())
    out_at_end += sum(j.attempt + 1 for j in getattr(search, "_retry_queue", ()))
    attempts = sum(e["attempt"] for e in evals)
    assert attempts + out_at_end == len(requeues) + len(void_stops), (
        f"retries do not add up: accepted attempts {attempts} + still out {out_at_end} "
        f"!= requeues {len(requeues)} + void stops {len(void_stops)}"
    )
    return {"evals": evals, "requeues": requeues, "dropped": dropped, "out_at_end": out_at_end}


def cut_while_busy(p: Partition, cut_s: float) -> tuple[int, int]:
    """Wait until wns is working, cut its link for ``cut_s`` and restore it; returns the event
    log's length at the cut and at the restore."""
    p.wait_for(lambda: len(p.evaluations("wns")) >= 2, 60, "wns has 2 evaluations")
    # wns just sent a result and started its next (prefetched) job: cut it mid-job
    cut_at = len(p.events())
    p.link.cut()
    p.mark("link cut")
    time.sleep(cut_s)
    restore_at = len(p.events())
    p.link.restore()
    p.mark("link restored")
    return cut_at, restore_at


# ---------------------------------------------------------------------------------- the tests
# The cut tests run without early stopping: then only a requeue retries a job (no void
# stops), so an evaluation with attempt >= 1 is exactly a requeued job finished.
CUT_SETS = ["budget.evaluations=70", "checkpoint_s=0.2", "step_s=0.03"]


def connect_time(link: netns.Link) -> float:
    """Seconds a TCP handshake from the namespace to the root end takes (one round trip)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind((link.root_ip, 0))
        server.listen()
        address = (link.root_ip, server.getsockname()[1])
        code = (
            "import socket, time; t = time.monotonic(); "
            f"socket.create_connection({address!r}, 10).close(); print(time.monotonic() - t)"
        )
        res = subprocess.run(
            [*link.exec_prefix(), sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
    assert res.returncode == 0, res.stderr
    return float(res.stdout)


def retried_by(events: list[dict[str, Any]], worker: str, start: int, end: int) -> list[dict]:
    """Evaluations of requeued jobs (attempt >= 1) by ``worker`` logged in ``[start, end)``."""
    return [
        e
        for e in events[start:end]
        if e["type"] == "evaluation" and e["attempt"] >= 1 and e["worker"] == worker
    ]


def test_a_cut_longer_than_the_lease_requeues_and_drops_the_late_result(partition):
    """lease_s 1.5 s < cut 5 s < Zenoh link lease 30 s: the job is requeued by its lease while
    the connection survives, so the result wns finishes during the cut arrives afterwards."""
    p = partition("short-cut", "veth")
    p.start([*CUT_SETS, "lease_s=1.5"], stopping="none", lease_ms=30_000, wns_lease_ms=30_000)
    cut_at, restore_at = cut_while_busy(p, cut_s=5.0)
    p.wait_for(lambda: len(p.evaluations("wns", since=restore_at)) >= 3, 40, "wns works again")
    summary = p.finish(timeout=90)
    seen = check_exact(p, summary)
    events = p.events()

    requeued = [e for e in seen["requeues"] if e["worker"] == "wns"]
    assert requeued, "no job of the cut worker was requeued"
    assert {e["why"] for e in requeued} == {"lease expired"}
    assert summary["lease_expired"] >= len(requeued)
    assert summary["workers_lost"] == 0, "the link lease outlasts the cut: no worker is lost"
    first = events.index(requeued[0])
    assert cut_at <= first < restore_at, "the requeue did not happen during the cut"
    # the requeued jobs went to wlo while wns was cut off, and every one was finished
    assert retried_by(events, "wlo", first, restore_at), "wlo finished no requeued job"
    assert sum(e["attempt"] for e in seen["evals"]) == len(seen["requeues"])
    # wns finished its job during the cut: the result arrived late, was dropped and counted
    late = [e for e in seen["dropped"] if e["job_id"] in {r["job_id"] for r in requeued}]
    assert late, "the cut worker's late result was not dropped"
    assert all(events.index(e) >= restore_at for e in late)
    assert summary["dropped_results"] >= len(late)
    # and wns came back and kept working
    assert len(p.evaluations("wns", since=restore_at)) >= 3
    assert summary["stop_reason"] == "budget.evaluations"


def test_a_cut_longer_than_the_link_lease_loses_the_worker_and_it_reconnects(partition):
    """Zenoh link lease 2 s < cut 6 s < lease_s 10 s: the link closes, the worker's liveliness
    token goes and its jobs are requeued as a lost worker's; its session reconnects."""
    p = partition("long-cut", "veth")
    p.start([*CUT_SETS, "lease_s=10"], stopping="none", lease_ms=2_000, wns_lease_ms=2_000)
    cut_at, restore_at = cut_while_busy(p, cut_s=6.0)
    p.wait_for(lambda: len(p.evaluations("wns", since=restore_at)) >= 3, 45, "wns works again")
    summary = p.finish(timeout=90)
    seen = check_exact(p, summary)
    events = p.events()

    requeued = [e for e in seen["requeues"] if e["worker"] == "wns"]
    assert requeued, "no job of the cut worker was requeued"
    assert {e["why"] for e in requeued} == {"worker gone"}
    assert summary["workers_lost"] >= 1 and summary["lease_expired"] == 0
    first = events.index(requeued[0])
    assert cut_at <= first < restore_at, "the requeue did not happen during the cut"
    assert retried_by(events, "wlo", first, restore_at), "wlo finished no requeued job"
    assert sum(e["attempt"] for e in seen["evals"]) == len(seen["requeues"])
    # a result sent while the link was down dies with it; one that got through anyway came
    # after the retry's and was dropped (counted by check_exact): each requeued job was
    # answered by its retry, on wlo
    ids = {e["job_id"] for e in requeued}
    answers = [e for e in seen["evals"] if e["job_id"] in ids]
    assert {e["worker"] for e in answers} == {"wlo"} and summary["late_results_taken"] == 0
    # the worker's session reconnected by itself and it went on working
    assert len(p.evaluations("wns", since=restore_at)) >= 3
    assert summary["stop_reason"] == "budget.evaluations"


def test_a_slow_lossy_link_for_the_whole_run_keeps_exact_counts(partition):
    """100 ms delay and 5 % loss each way on the namespaced worker's link, start to end."""
    p = partition("lossy", "emulated")
    p.link.impair(delay_s=0.1, loss=0.05)
    rtt = connect_time(p.link)
    assert rtt >= 0.19, f"a TCP handshake across the link took {rtt:.3f} s, not >= 0.2 s"
    p.mark(f"TCP handshake across the link: {rtt:.3f} s")
    sets = ["budget.evaluations=50", "lease_s=5", "checkpoint_s=0.2", "step_s=0.03"]
    p.start(sets)
    summary = p.finish(timeout=120)
    seen = check_exact(p, summary)
    assert summary["stop_reason"] == "budget.evaluations"
    # the lossy worker did its share through the slow link, and the link did lose packets
    by_worker = Counter(e["worker"] for e in seen["evals"])
    assert by_worker["wns"] >= 8, f"wns evaluated only {by_worker['wns']}: {dict(by_worker)}"
    carried = p.link.stats()
    assert carried["dropped"] > 0 and carried["forwarded"] > 0, carried
    # every requeue was resolved: no retry still out when the run ended
    assert seen["out_at_end"] == 0, "a requeued job was still unfinished at the end"
