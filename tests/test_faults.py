"""Fault tolerance with real processes: evo-master and evo-worker on 127.0.0.1."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from cli_runner import command, wait_for
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.rundir import EVALUATION_MARK, read_checkpoint

pytestmark = pytest.mark.slow  # real processes killed and restarted; still in the default suite
HERE = Path(__file__).parent


def evaluations_logged(run_dir: Path) -> int:
    path = run_dir / "events.jsonl"
    if not path.exists():
        return 0
    return path.read_bytes().count(EVALUATION_MARK)


class Cluster:
    def __init__(self, tmp_path: Path, run_id: str, sets: list[str]) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self.run_id = run_id
        self.out = tmp_path / run_id
        self.sets = sets
        self.procs: list[subprocess.Popen] = []
        self.master: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []

    def start_master(self, resume: bool = False) -> subprocess.Popen:
        args = [*command("evo-master"), "quadruped", "--run-id", self.run_id]
        args += ["--listen", self.endpoint, "--quiet"]
        if resume:
            args += ["--resume", str(self.out)]
        else:
            args += ["--preset", "tiny", "--seed", "5", "--out", str(self.out)]
            for s in self.sets:
                args += ["--set", s]
        self.master = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.procs.append(self.master)
        return self.master

    def start_worker(self, i: int) -> subprocess.Popen:
        args = [*command("evo-worker"), "--run-id", self.run_id, "--connect", self.endpoint]
        args += ["--id", f"w{i}"]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self.procs.append(proc)
        self.workers.append(proc)
        return proc

    def finish(self, timeout: float = 120) -> dict:
        assert self.master is not None
        _, err = self.master.communicate(timeout=timeout)
        assert self.master.returncode == 0, err.decode()[-2000:]
        return json.loads((self.out / "summary.json").read_text())

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGCONT)
                proc.kill()
            proc.wait(timeout=10)


@pytest.fixture
def cluster_factory(tmp_path):
    made: list[Cluster] = []

    def make(run_id: str, sets: list[str]) -> Cluster:
        c = Cluster(tmp_path, run_id, sets)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


EVALUATIONS = 100  # each test's faults come within its first 60
BUDGET = [f"budget.evaluations={EVALUATIONS}", "checkpoint_s=1", "steps_per_env=100",
          "thresholds=0.9,0.9,0.9"]  # fmt: skip


def test_sigkill_of_a_worker_requeues_its_job(cluster_factory):
    c = cluster_factory("kill-worker", BUDGET)
    c.start_master()
    victim = c.start_worker(0)
    c.start_worker(1)
    wait_for(lambda: evaluations_logged(c.out) >= 30, 60, "30 evaluations")
    victim.kill()
    summary = c.finish()
    assert summary["evaluations"] >= EVALUATIONS
    assert summary["requeued_jobs"] >= 1 and summary["workers_lost"] >= 1
    assert summary["workers_left"] == 0  # killed without a word: it cannot have said so


def test_a_worker_stopped_by_sigterm_says_so_and_its_genome_is_charged_nothing(cluster_factory):
    # docker stop, a preempted node: unlike a worker killed without a word, one that was
    # stopped cannot have been killed by the genome it was evaluating
    c = cluster_factory("stop-worker", ["budget.evaluations=60", *BUDGET[1:]])
    c.start_master()
    victim = c.start_worker(0)
    c.start_worker(1)
    wait_for(lambda: evaluations_logged(c.out) >= 15, 60, "15 evaluations")
    victim.terminate()
    assert victim.wait(timeout=30) == 143
    summary = c.finish()
    rows = [json.loads(e) for e in (c.out / "events.jsonl").read_text().splitlines()]
    left = [e for e in rows if e["type"] == "requeue" and e["why"] == "worker left"]
    assert left and {e["worker"] for e in left} == {"w0"}
    assert not [e for e in rows if e["type"] == "requeue" and e["why"] == "worker gone"]
    assert summary["workers_left"] == 1 and summary["workers_lost"] == 0
    assert summary["evaluations"] >= 60
    assert read_checkpoint(c.out)["job_failures"] == {}


def test_a_hung_worker_is_detected_by_its_lease(cluster_factory):
    # the run must outlast the lease after the hang on a fast machine too: 190 evaluations
    # or more for the other worker alone, at 15 ms or more each, against a lease of 1.5 s
    budget = [*BUDGET, "budget.evaluations=200", "lease_s=1.5"]
    c = cluster_factory("hung-worker", budget)
    c.start_master()
    victim = c.start_worker(0)
    c.start_worker(1)
    wait_for(lambda: evaluations_logged(c.out) >= 10, 60, "10 evaluations")
    os.kill(victim.pid, signal.SIGSTOP)
    summary = c.finish()
    assert summary["evaluations"] >= 200
    assert summary["lease_expired"] >= 1 and summary["requeued_jobs"] >= 1


def test_sigkill_of_the_master_then_resume(cluster_factory):
    c = cluster_factory("kill-master", BUDGET)
    first = c.start_master()
    c.start_worker(0)
    c.start_worker(1)
    wait_for(lambda: (c.out / "checkpoint.pkl").exists(), 60, "a checkpoint")
    wait_for(lambda: evaluations_logged(c.out) >= 60, 60, "60 evaluations")
    first.kill()
    first.wait(timeout=10)
    before = evaluations_logged(c.out)
    state = read_checkpoint(c.out)  # the one the resumed master starts from
    out_then = {jid: (job.attempt, job.genome_id) for jid, job in state["search"].jobs.items()}
    c.start_master(resume=True)
    summary = c.finish()
    assert summary["evaluations"] >= EVALUATIONS
    rows = [json.loads(e) for e in (c.out / "events.jsonl").read_text().splitlines()]
    resumed = [e for e in rows if e["type"] == "resume"]
    assert len(resumed) == 1 and 0 < resumed[0]["evaluations"] <= before
    # every job out at the checkpoint is issued again, and the log says so, naming its holder
    again = [e for e in rows if e["type"] == "requeue" and e["why"] == "resumed"]
    assert out_then and {e["job_id"]: (e["attempt"], e["genome_id"]) for e in again} == out_then
    assert all(e["worker"] == state["holders"][e["job_id"]] for e in again)
    assert sum(e["type"] == "requeue" for e in rows) == summary["requeued_jobs"]
    # the log holds each accepted evaluation once: cut back to the checkpoint, then continued
    assert sum(e["type"] == "evaluation" for e in rows) == summary["evaluations"]
    # workers reconnected by themselves and were told the run is over
    for w in c.workers:
        out, _ = w.communicate(timeout=30)
        assert w.returncode == 0
        # their last line: the CPU they spent, and how much of it went on start-up
        cpu = re.search(rb"CPU ([\d.]+) s \(([\d.]+) s before its first job\)", out)
        assert cpu and 0 < float(cpu[2]) < float(cpu[1]), out[-300:]


def test_embedded_runs_end_with_a_summary_and_symreg_matches_serial(tmp_path):
    common = ["--preset", "tiny", "--seed", "11", "--quiet"]
    runs = {
        "quadruped-2": ["run", "quadruped", *common, "--workers", "2"],
        "symreg-2": ["run", "symreg", *common, "--workers", "2"],
        "symreg-serial": ["run", "symreg", *common, "--workers", "0", "--deterministic"],
    }
    summaries = {}
    for name, args in runs.items():
        res = subprocess.run(
            [*command("evo"), *args, "--out", str(tmp_path / name)],
            capture_output=True,
            text=True,
            timeout=180,
            check=False,
        )
        assert res.returncode == 0, res.stderr[-2000:]
        summaries[name] = json.loads((tmp_path / name / "summary.json").read_text())
    quad = summaries["quadruped-2"]
    assert quad["stop_reason"] in ("success", "budget.evaluations") and quad["evaluations"] > 0
    # a generation's children are independent jobs: distributed crowding equals serial
    assert (
        summaries["symreg-2"]["front_history_sha256"]
        == summaries["symreg-serial"]["front_history_sha256"]
    )


@pytest.mark.parametrize(
    ("signum", "workers"),
    [(signal.SIGINT, 2), (signal.SIGTERM, 2), (signal.SIGTERM, 0)],
    ids=["ctrl-c", "sigterm", "sigterm-serial"],
)
def test_ctrl_c_or_sigterm_leaves_a_checkpoint_a_summary_and_no_workers(tmp_path, signum, workers):
    out = tmp_path / "interrupted"
    args = ["run", "quadruped", "--preset", "tiny", "--workers", str(workers), "--quiet"]
    args += ["--set", "budget.evaluations=0", "--set", "thresholds=0.9,0.9,0.9"]
    args += ["--set", "checkpoint_s=0.5", "--out", str(out)]
    proc = subprocess.Popen(
        [*command("evo"), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        wait_for(lambda: evaluations_logged(out) >= 8, 60, "8 evaluations")
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signum, err.decode()[-2000:]  # 130 or 143, as a shell says
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted" and summary["evaluations"] >= 8
    assert (out / "checkpoint.pkl").exists() and (out / "best.json").exists()
    if workers:
        ps = subprocess.run(
            ["pgrep", "-f", "--", f"--run-id {summary['run_id']}"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert ps.returncode == 1 and ps.stdout.strip() == "", (
            "workers outlived the interrupted run"
        )


def test_a_second_ctrl_c_stops_a_serial_run_stuck_in_an_episode(tmp_path):
    """The first Ctrl-C waits for the step to end; an episode that never returns would make
    the run deaf to it. The second stops the run at once, keeping the last checkpoint."""
    out = tmp_path / "stuck"
    args = ["run", "failing_tasks:HangsInAnEpisode", "--preset", "tiny", "--workers", "0",
            "--quiet", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(
        [*command("evo"), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=HERE
    )
    try:
        wait_for(lambda: (out / "events.jsonl").exists(), 60, "the run to start")
        time.sleep(1.0)  # inside its first episode by now
        proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert proc.poll() is None  # the first waits for the step, which never ends
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "interrupted again: stopped at once" in err.decode().strip().splitlines()[-1]
