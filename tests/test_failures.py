"""A run that cannot go on says so and ends, instead of waiting forever (real processes)."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_runner import command, evo
from evo_iupg.master.embedded import free_loopback_port

pytestmark = pytest.mark.slow  # real master and worker processes

HERE = Path(__file__).parent
# a real interpreter in which gymnasium cannot be imported: a worker without the [gym] extra
WORKER_WITHOUT_GYM = (
    "import sys; sys.modules['gymnasium'] = None; "
    "from evo_iupg.master.cli import worker_main; sys.argv[0] = 'evo-worker'; "
    "sys.exit(worker_main())"
)


def test_worker_without_the_extra_says_so_and_the_master_ends(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    out = tmp_path / "run"
    master = subprocess.Popen(
        [*command("evo-master"), "gym", "--preset", "tiny", "--set", "env_id=CartPole-v1",
         "--set", "reward_bounds=0,1", "--run-id", "nogym", "--listen", endpoint,
         "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        worker = subprocess.run(
            [sys.executable, "-c", WORKER_WITHOUT_GYM, "--run-id", "nogym", "--connect",
             endpoint, "--id", "w-nogym"],
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        _, err = master.communicate(timeout=60)
    finally:
        master.kill()
        master.wait()
    assert worker.returncode == 2, worker.stderr
    lines = worker.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot run task gym" in lines[0] and "[gym]" in lines[0]
    assert master.returncode == 1, err
    # the worker's report as it comes, then the run's end, once no worker that can has come
    # for a few seconds
    first, last = err.strip().splitlines()
    assert "worker w-nogym cannot run task gym" in first and "[gym]" in first
    assert "no worker can run task gym" in last and "w-nogym" in last and "[gym]" in last
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "failed" and summary["failures"] == 1
    assert (out / "checkpoint.pkl").exists()  # resumable once a worker that can run it exists


def failed_run_with_two_workers(task: str, out: Path) -> str:
    """``evo run TASK`` with 2 local workers, which must fail (exit 1): its last line."""
    res = evo(
        "run", task, "--preset", "tiny", "--workers", "2", "--quiet", "--out", str(out),
        cwd=HERE, timeout=120,
    )  # fmt: skip
    assert res.returncode == 1, (res.stdout, res.stderr)
    return res.stderr.strip().splitlines()[-1]


def test_a_job_that_always_raises_ends_the_run_with_its_error(tmp_path):
    out = tmp_path / "run"
    last = failed_run_with_two_workers("failing_tasks:RaisingTask", out)
    assert (
        "failed 3 times" in last
        and "genome" in last
        and "ZeroDivisionError: a bug in the task" in last
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "failed" and summary["failures"] >= 3
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert sum(e["type"] == "failure" for e in events) == summary["failures"]
    # the workers' own error lines went to the run directory, not across the terminal
    assert "a bug in the task" in (out / "workers.log").read_text()


def test_a_run_whose_local_workers_have_all_exited_ends_in_one_line(tmp_path):
    """A genome that kills its worker is taken again by the next one: the embedded run ends,
    resumable, once none of its workers is left, instead of waiting for ever."""
    out = tmp_path / "run"
    last = failed_run_with_two_workers("failing_tasks:KillsItsWorker", out)
    assert "every local worker has exited (exit codes [3, 3]" in last
    assert (out / "checkpoint.pkl").exists()
    assert json.loads((out / "summary.json").read_text())["stop_reason"] == "failed"


def test_a_genome_that_kills_every_worker_that_takes_it_ends_the_run(tmp_path):
    """Remote workers restarted as they die (a supervisor, a restart policy) each take the
    genome again: the third death while evaluating it ends the run, in one line naming the
    genome. Before, workers died and came back for ever."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    out = tmp_path / "run"
    master = subprocess.Popen(
        [*command("evo-master"), "failing_tasks:KillsItsWorker", "--preset", "tiny",
         "--run-id", "killer", "--listen", endpoint, "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE,
    )  # fmt: skip
    codes = []
    try:
        for i in range(6):  # a supervisor that restarts each worker that dies
            if master.poll() is not None:
                break
            worker = subprocess.run(
                [*command("evo-worker"), "--run-id", "killer", "--connect", endpoint,
                 "--id", f"w{i}", "--max-idle-s", "20"],
                capture_output=True, text=True, timeout=60, check=False, cwd=HERE,
            )  # fmt: skip
            codes.append(worker.returncode)
            # a master that has just ended the run says "done" for a second more: a worker
            # started after that would wait out its --max-idle-s for nobody
            with contextlib.suppress(subprocess.TimeoutExpired):
                master.wait(timeout=1.5)
        _, err = master.communicate(timeout=60)
    finally:
        master.kill()
        master.wait()
    assert master.returncode == 1, err
    last = err.strip().splitlines()[-1]
    assert "failed 3 times" in last and "its worker was lost while evaluating it" in last
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "failed" and summary["evaluations"] == 0
    # each death counts against the genome its worker was evaluating: the first worker's
    # two jobs take turns, so the third death of one of them comes by the fifth worker
    deaths = codes.count(3)
    assert summary["workers_lost"] == deaths and 3 <= deaths <= 5, (codes, err)


def test_a_worker_whose_task_cannot_start_there_says_why_and_the_run_ends_with_it(tmp_path):
    """Not only a missing extra: whatever a worker's task raises as it is built reaches the
    master, which ends the run with it once no worker can run the task."""
    last = failed_run_with_two_workers("failing_tasks:CannotStartHere", tmp_path / "run")
    assert "no worker can run task failing_tasks:CannotStartHere" in last
    assert "RuntimeError: no display to open the environment on" in last


@pytest.mark.parametrize("workers", ["0", "2"])
def test_a_run_that_discards_failing_genomes_goes_on_without_them(tmp_path, workers):
    """on_failure = discard: a genome whose evaluation keeps failing (3 times with workers,
    once serially: there it is deterministic) leaves the population and the run goes on to
    its budget; the default stops the run at the first such genome."""
    out = tmp_path / "run"
    res = evo(
        "run", "failing_tasks:BlowsUpOnSome", "--preset", "tiny", "--workers", workers,
        "--quiet", "--set", "on_failure=discard", "--set", "budget.evaluations=60",
        "--out", str(out), cwd=HERE, timeout=180,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "budget.evaluations" and summary["evaluations"] == 60
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    discarded = [e for e in events if e["type"] == "discarded_genome"]
    assert discarded and len(discarded) == summary["discarded_genomes"]
    assert all("the simulation blew up" in e["error"] for e in discarded)
    failures = sum(e["type"] == "failure" for e in events)
    tries = 1 if workers == "0" else 3
    assert failures >= tries * len(discarded)
    # no discarded genome was ever accepted, nor is one on the final front
    gone = {e["genome_id"] for e in discarded}
    assert not gone & {e["genome_id"] for e in events if e["type"] == "evaluation"}
    best = json.loads((out / "best.json").read_text())
    assert best and not gone & {b["genome_id"] for b in best}
    # the default: the first such genome stops the run
    stopped = evo(
        "run", "failing_tasks:BlowsUpOnSome", "--preset", "tiny", "--workers", workers,
        "--quiet", "--set", "budget.evaluations=60", "--out", str(tmp_path / "stop"),
        cwd=HERE, timeout=180,
    )  # fmt: skip
    assert stopped.returncode == 1 and "the simulation blew up" in stopped.stderr


def test_a_run_whose_every_genome_is_discarded_ends_in_one_line(tmp_path):
    out = tmp_path / "run"
    res = evo(
        "run", "failing_tasks:RaisingTask", "--preset", "tiny", "--workers", "0", "--quiet",
        "--set", "on_failure=discard", "--out", str(out), cwd=HERE, timeout=120,
    )  # fmt: skip
    assert res.returncode == 1, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert "no genome is left to carry the search on" in last and "4 genomes discarded" in last
    assert json.loads((out / "summary.json").read_text())["discarded_genomes"] == 4
