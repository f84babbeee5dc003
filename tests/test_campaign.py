"""`evo campaign PLAN.toml` with the real console scripts: the plan's validation, the index and
run directories, resume (skip finished runs, continue a killed one), and workers that follow a
campaign from run to run in one process."""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from cli_runner import command, evo
from evo_iupg.common.transport.wire import (
    CampaignState,
    WireError,
    campaign_state_from_wire,
    campaign_state_to_wire,
    decode,
    encode,
)
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.rundir import EVALUATION_MARK

TIMEOUT = 180  # seconds for any one command of these tests
HERE = Path(__file__).parent  # failing_tasks is imported from here


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def index(out: Path) -> dict:
    return json.loads((out / "campaign.json").read_text())


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def evaluations(run_dir: Path) -> list[dict]:
    return [e for e in events(run_dir) if e["type"] == "evaluation"]


def resumes(run_dir: Path) -> int:
    return sum(1 for e in events(run_dir) if e["type"] == "resume")


def files_state(root: Path) -> dict[str, tuple[int, str]]:
    """Every file under ``root``: (mtime in ns, SHA-256 of its content)."""
    return {
        str(p.relative_to(root)): (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def one_error_line(result: subprocess.CompletedProcess) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


# ------------------------------------------------------------------------------ the plan
GOOD_ENTRY = '[[runs]]\ntask = "symreg"\npreset = "tiny"\n'


@pytest.mark.parametrize(
    ("plan", "needle"),
    [
        ("seeds = [1]\nspeed = 3\n" + GOOD_ENTRY, "unknown key 'speed'"),
        ("seeds = [1]\n" + GOOD_ENTRY + "sed = 3\n", "[[runs]] #1 (symreg): unknown key 'sed'"),
        ('seeds = [1]\n[[runs]]\ntask = "quadrupd"\npreset = "tiny"\n', "unknown task 'quadrupd'"),
        ('seeds = [1]\n[[runs]]\ntask = "quadruped"\npreset = "huge"\n', "unknown preset 'huge'"),
        (
            'seeds = [1]\n[[runs]]\ntask = "arm"\npreset = "tiny"\nset = { objectives = "112" }\n',
            "config key 'objectives': '112'",
        ),
        (
            'seeds = [1]\n[[runs]]\ntask = "arm"\npreset = "tiny"\nset = { objectivs = "111" }\n',
            "unknown config key 'objectivs'",
        ),
        (
            "seeds = [1]\n" + GOOD_ENTRY + "set = { budget = { evaluations = -1 } }\n",
            "config key 'budget.evaluations': -1 is below the minimum",
        ),
        ("seeds = []\n" + GOOD_ENTRY, "seeds is empty"),
        ("seeds = [1]\n" + GOOD_ENTRY + "seeds = []\n", "[[runs]] #1 (symreg): seeds is empty"),
        (GOOD_ENTRY, "no seeds"),
        ('seeds = [1]\nstopping = ["both", "fast"]\n' + GOOD_ENTRY, "stopping: 'fast'"),
        ("seeds = [1]\nstopping = []\n" + GOOD_ENTRY, "stopping is empty"),
        (
            "seeds = [1]\n" + GOOD_ENTRY + GOOD_ENTRY + "seeds = [2, 1]\n",
            "[[runs]] #2 (symreg): run symreg-tiny-s1-both is already in the plan",
        ),
        (
            "seeds = [1]\n" + GOOD_ENTRY + GOOD_ENTRY + "set = { population = 40 }\n",
            "is the same run as symreg-tiny-s1-both",  # the tiny preset's population is 40
        ),
        ("seeds = [1]\n" + GOOD_ENTRY + "set = { seed = 4 }\n", "the seed is chosen by seeds"),
        # refused by the task or its search, not by the config's fields: still before any run
        (
            "seeds = [1]\n" + GOOD_ENTRY + GOOD_ENTRY + "set = { population = 41 }\n",
            "[[runs]] #2 (symreg): config key 'population': deterministic crowding needs an even",
        ),
        (
            'seeds = [1]\n[[runs]]\ntask = "quadruped"\npreset = "tiny"\n'
            "set = { thresholds = [0.1, 0.1] }\n",
            "config key 'thresholds': the quadruped needs 3 values",
        ),
        ("seeds = [1]\n", "no [[runs]] entries"),
        ("seeds = [1\n", "malformed plan"),
    ],
)
def test_a_bad_plan_exits_2_with_one_line_naming_the_problem_and_runs_nothing(
    tmp_path, plan, needle
):
    path = write(tmp_path / "plan.toml", plan)
    out = tmp_path / "camp"
    result = evo("campaign", str(path), "--out", str(out), "--workers", "0", timeout=TIMEOUT)
    assert result.returncode == 2, result.stderr
    line = one_error_line(result)
    assert needle in line and str(path) in line, line
    assert not out.exists()


# ------------------------------------------------------------------- a finished campaign
PLAN = """
seeds = [1, 2]
stopping = ["both"]
[[runs]]
task = "symreg"
preset = "tiny"
[[runs]]
task = "quadruped"
preset = "tiny"
seeds = [1]
stopping = ["both", "none"]
set = { budget = { evaluations = 16 } }
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaign")
    plan = write(root / "plan.toml", PLAN)
    out = root / "camp"
    args = ("campaign", str(plan), "--out", str(out), "--workers", "0", "--quiet")
    first = evo(*args, timeout=TIMEOUT)
    assert first.returncode == 0, first.stderr
    return plan, out, args, first


def test_a_campaign_runs_every_entry_once_per_seed_and_stopping_and_indexes_them(finished):
    plan, out, _, first = finished
    data = index(out)
    names = [r["name"] for r in data["runs"]]
    assert names[:2] == ["symreg-tiny-s1-both", "symreg-tiny-s2-both"]
    # the overrides are in the name as a short hash, the same for both stopping variants
    q_both, q_none = names[2:]
    assert q_both.startswith("quadruped-tiny-s1-both-") and q_none.startswith(
        "quadruped-tiny-s1-none-"
    )
    assert q_both.rsplit("-", 1)[1] == q_none.rsplit("-", 1)[1] and len(names) == 4
    assert (out / "plan.toml").read_bytes() == plan.read_bytes()
    assert len(data["plan_sha256"]) == 64 and data["plan"]["seeds"] == [1, 2]
    for run in data["runs"]:
        run_dir = out / run["dir"]
        assert run["dir"] == f"runs/{run['name']}" and run["status"] == "done", run
        summary = json.loads((run_dir / "summary.json").read_text())
        assert run["summary"] == summary
        assert (summary["task"], summary["seed"], summary["stopping"]) == (
            run["task"],
            run["seed"],
            run["stopping"],
        )
        assert len(evaluations(run_dir)) == summary["evaluations"] and resumes(run_dir) == 0
        # each finished run leaves the compact table the campaign report reads
        cost = json.loads((run_dir / "cost.json").read_text())
        assert cost["front_history_sha256"] == summary["front_history_sha256"]
        if run["task"] == "quadruped":  # and a Pareto run its front's hypervolume history
            kept = json.loads((run_dir / "hypervolume.json").read_text())
            assert kept["front_history_sha256"] == summary["front_history_sha256"]
    quadruped = data["runs"][2]
    assert quadruped["set"] == {"budget.evaluations": 16}
    assert quadruped["summary"]["evaluations"] == 16  # the override reached the run
    assert data["runs"][0]["set"] == {}
    assert first.stdout.strip().splitlines()[-1] == (
        f"{out / 'campaign.json'}: 4 runs: 4 done, 0 failed"
    )


def test_running_the_same_command_again_skips_every_finished_run(finished):
    _, out, args, _ = finished
    before = files_state(out)
    again = evo(*args, timeout=TIMEOUT)
    assert again.returncode == 0, again.stderr
    assert files_state(out) == before  # no run directory, summary or index touched
    assert "4 runs: 4 done, 0 failed" in again.stdout


def test_another_plan_against_the_campaign_directory_is_refused(finished, tmp_path):
    plan, out, _, _ = finished
    before = files_state(out)
    other = write(
        tmp_path / "plan.toml", plan.read_text().replace("seeds = [1, 2]", "seeds = [1, 3]")
    )
    result = evo("campaign", str(other), "--out", str(out), "--workers", "0", timeout=TIMEOUT)
    assert result.returncode == 2
    line = one_error_line(result)
    assert "another plan" in line and "plan.seeds #2 is 3, it was 2" in line, line
    assert files_state(out) == before


def two_finished_symreg_runs(tmp_path):
    """A finished campaign of two symreg runs: its directory, command, second run, summary."""
    plan = write(tmp_path / "plan.toml", "seeds = [1, 2]\n" + GOOD_ENTRY)
    out = tmp_path / "camp"
    args = ("campaign", str(plan), "--out", str(out), "--workers", "0", "--quiet")
    assert evo(*args, timeout=TIMEOUT).returncode == 0
    run_dir = out / "runs" / "symreg-tiny-s2-both"
    return out, args, run_dir, json.loads((run_dir / "summary.json").read_text())


def test_a_plan_that_only_adds_runs_grows_its_campaign_and_keeps_what_is_done(tmp_path):
    out, args, _, _ = two_finished_symreg_runs(tmp_path)
    plan = Path(args[1])
    done_before = files_state(out / "runs")
    plan.write_text(plan.read_text().replace("seeds = [1, 2]", "seeds = [1, 2, 3]"))
    grown = evo(*(a for a in args if a != "--quiet"), timeout=TIMEOUT)
    assert grown.returncode == 0, grown.stderr
    assert "the plan adds 1 run after the 2 it had: symreg-tiny-s3-both" in grown.stderr
    data = index(out)
    assert [r["name"] for r in data["runs"]] == [f"symreg-tiny-s{s}-both" for s in (1, 2, 3)]
    assert [r["status"] for r in data["runs"]] == ["done"] * 3
    assert data["runs"][2]["run_id"] == f"{data['campaign_id']}-3"
    assert data["plan"]["seeds"] == [1, 2, 3] and (out / "plan.toml").read_bytes() == (
        plan.read_bytes()
    )
    after = files_state(out / "runs")
    assert {k: after[k] for k in done_before} == done_before  # the done runs untouched
    assert any(k.startswith("symreg-tiny-s3-both/") for k in after)
    again = evo(*args, timeout=TIMEOUT)  # the grown plan is the campaign's plan now
    assert again.returncode == 0 and "3 runs: 3 done, 0 failed" in again.stdout, again.stderr
    assert files_state(out / "runs") == after
    # a grown plan with a --rerun that names no run is refused before anything is written
    before = files_state(out)
    plan.write_text(plan.read_text().replace("seeds = [1, 2, 3]", "seeds = [1, 2, 3, 4]"))
    misspelt = evo(*args, "--rerun", "symreg-tiny-s9-both", timeout=TIMEOUT)
    assert misspelt.returncode == 2 and "--rerun symreg-tiny-s9-both" in misspelt.stderr
    assert files_state(out) == before
    # runs put before or between the ones it has are another plan: refused, nothing touched
    plan.write_text(plan.read_text().replace("seeds = [1, 2, 3, 4]", "seeds = [0, 1, 2, 3]"))
    refused = evo(*args, timeout=TIMEOUT)
    assert refused.returncode == 2
    line = one_error_line(refused)
    assert "another plan" in line and "only add runs after the ones it has" in line, line
    assert files_state(out) == before


def test_a_run_directory_without_a_checkpoint_is_started_afresh(tmp_path):
    out, args, run_dir, whole = two_finished_symreg_runs(tmp_path)
    # as if killed before its first checkpoint: running, a config and a torn log
    data = index(out)
    data["runs"][1].update(status="running", summary=None)
    (out / "campaign.json").write_text(json.dumps(data))
    for name in ("checkpoint.pkl", "checkpoint.prev.pkl", "summary.json", "best.json"):
        (run_dir / name).unlink(missing_ok=True)
    with open(run_dir / "events.jsonl", "a") as fh:
        fh.write('{"type": "evaluation", "torn')
    first_run = files_state(out / "runs" / "symreg-tiny-s1-both")
    again = evo(*args, timeout=TIMEOUT)
    assert again.returncode == 0, again.stderr
    redone = json.loads((run_dir / "summary.json").read_text())
    assert redone["front_history_sha256"] == whole["front_history_sha256"]
    assert len(evaluations(run_dir)) == redone["evaluations"] == whole["evaluations"]
    assert resumes(run_dir) == 0
    assert [r["status"] for r in index(out)["runs"]] == ["done", "done"]
    assert files_state(out / "runs" / "symreg-tiny-s1-both") == first_run


def test_rerun_runs_one_finished_run_again_from_scratch_and_leaves_the_others(tmp_path):
    out, args, run_dir, whole = two_finished_symreg_runs(tmp_path)
    (run_dir / "stale-marker").write_text("from the first run")
    first_run = files_state(out / "runs" / "symreg-tiny-s1-both")
    bad = evo(*args, "--rerun", "symreg-tiny-s9-both", timeout=TIMEOUT)
    assert bad.returncode == 2 and "--rerun symreg-tiny-s9-both: not a run" in one_error_line(bad)
    assert (run_dir / "stale-marker").exists()  # a bad name clears nothing
    again = evo(*args, "--rerun", "symreg-tiny-s2-both", timeout=TIMEOUT)
    assert again.returncode == 0, again.stderr
    assert not (run_dir / "stale-marker").exists()  # the directory was made afresh
    redone = json.loads((run_dir / "summary.json").read_text())
    assert redone["front_history_sha256"] == whole["front_history_sha256"]
    assert len(evaluations(run_dir)) == redone["evaluations"] and resumes(run_dir) == 0
    assert [r["status"] for r in index(out)["runs"]] == ["done", "done"]
    assert files_state(out / "runs" / "symreg-tiny-s1-both") == first_run


def test_a_failed_run_is_recorded_and_the_campaign_goes_on(tmp_path):
    # a task with a bug: every episode raises (tests/failing_tasks.py)
    plan = write(
        tmp_path / "plan.toml",
        'seeds = [1]\n[[runs]]\ntask = "failing_tasks:RaisingTask"\npreset = "tiny"\n' + GOOD_ENTRY,
    )
    out = tmp_path / "camp"
    result = evo(
        "campaign", str(plan), "--out", str(out), "--workers", "0", cwd=HERE, timeout=TIMEOUT
    )
    assert result.returncode == 1, result.stderr
    bad, good = index(out)["runs"]
    assert bad["status"] == "failed" and "a bug in the task" in bad["error"]
    assert bad["summary"] is None
    assert good["status"] == "done" and good["summary"]["success"] is True
    # the campaign's progress: which run of how many, and how many are done
    assert f"campaign camp: run 2/2 {good['name']} (starting; 0 done, 1 failed" in result.stderr
    failed_lines = [line for line in result.stderr.splitlines() if "failed:" in line]
    assert len(failed_lines) == 1 and bad["name"] in failed_lines[0], result.stderr
    assert result.stdout.strip().splitlines()[-1].endswith("2 runs: 1 done, 1 failed")


def test_a_symreg_run_its_budget_ends_before_a_generation_is_done_and_reported(tmp_path):
    plan = write(
        tmp_path / "plan.toml",
        "seeds = [1]\n" + GOOD_ENTRY + "set = { budget = { evaluations = 50 } }\n",
    )
    out = tmp_path / "camp"
    args = ("campaign", str(plan), "--out", str(out), "--workers", "0", "--quiet")
    for _ in range(2):  # and running it again finds nothing left to do
        result = evo(*args, timeout=TIMEOUT)
        assert result.returncode == 0, result.stderr
        (run,) = index(out)["runs"]
        assert run["status"] == "done" and run["summary"]["evaluations"] == 50
    report = evo("report", str(out), timeout=TIMEOUT)
    assert report.returncode == 0, report.stderr
    assert "symreg: 1 run left out of Fig. 7" in report.stdout
    assert f"{run['name']} (0 generations)" in report.stdout


def test_the_campaign_state_message_round_trips_and_bad_ones_are_rejected():
    state = CampaignState("c-2", False, "abc", 2, 5)
    kind, body = decode(encode("current", "c", campaign_state_to_wire(state)), "c", {"current"})
    assert kind == "current" and campaign_state_from_wire(body) == state
    finished = CampaignState(None, True, "abc", 0, 5)
    assert campaign_state_from_wire(campaign_state_to_wire(finished)) == finished
    for bad in (
        {**campaign_state_to_wire(state), "run_id": "a/b"},  # not a usable run id
        {**campaign_state_to_wire(state), "finished": True},  # finished, yet a run
        {**campaign_state_to_wire(state), "finished": "no"},
        {"run_id": "c-1"},
        ["c-1"],
    ):
        with pytest.raises(WireError, match="malformed campaign state"):
            campaign_state_from_wire(bad)
    with pytest.raises(WireError, match="run"):  # another campaign's message
        decode(encode("current", "c", campaign_state_to_wire(state)), "d", {"current"})


# ------------------------------------------------------------------------- kill and resume
@pytest.mark.slow
def test_a_killed_campaign_resumes_its_interrupted_run_and_runs_nothing_twice(tmp_path):
    sets = "set = { generations = 20, checkpoint_s = 0.2 }\n"
    plan = write(tmp_path / "plan.toml", "seeds = [1, 2]\n" + GOOD_ENTRY + sets)
    out = tmp_path / "camp"
    args = [*command("evo"), "campaign", str(plan), "--out", str(out), "--workers", "0", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            runs = (
                sorted((out / "runs").glob("*/checkpoint.pkl")) if (out / "runs").exists() else []
            )
            if runs:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the campaign ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    cut = index(out)
    assert [r["status"] for r in cut["runs"]] == ["running", "pending"]
    first = out / cut["runs"][0]["dir"]
    assert not (first / "summary.json").exists()

    again = evo(*args[1:], timeout=TIMEOUT)
    assert again.returncode == 0, again.stderr
    data = index(out)
    assert [r["status"] for r in data["runs"]] == ["done", "done"]
    second = out / data["runs"][1]["dir"]
    assert resumes(first) == 1 and resumes(second) == 0
    for run in data["runs"]:  # every evaluation logged exactly once
        run_dir = out / run["dir"]
        assert len(evaluations(run_dir)) == run["summary"]["evaluations"]
    # the resumed run ends with the history of an uninterrupted one
    whole = tmp_path / "whole"
    single = evo(
        "run", "symreg", "--preset", "tiny", "--seed", "1", "--workers", "0", "--quiet",
        "--set", "generations=20", "--out", str(whole), timeout=TIMEOUT,
    )  # fmt: skip
    assert single.returncode == 0, single.stderr
    uninterrupted = json.loads((whole / "summary.json").read_text())
    assert (
        data["runs"][0]["summary"]["front_history_sha256"]
        == (uninterrupted["front_history_sha256"])
    )


# ------------------------------------------------------------------- workers that follow
FOLLOW_PLAN = """
seeds = [1]
preset = "tiny"
[[runs]]
task = "symreg"
[[runs]]
task = "quadruped"
set = { budget = { evaluations = 16 } }
"""


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)


@pytest.mark.slow
def test_one_remote_worker_follows_a_two_run_campaign_without_restarting(tmp_path):
    plan = write(tmp_path / "plan.toml", FOLLOW_PLAN)
    out = tmp_path / "remote"  # the campaign id defaults to the directory's name
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    # the worker comes first: it waits for the campaign to appear
    worker = subprocess.Popen(
        [*command("evo-worker"), "--campaign", "remote", "--connect", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(1.0)
        assert worker.poll() is None
        result = evo(
            "campaign", str(plan), "--out", str(out), "--listen", endpoint, "--quiet",
            timeout=TIMEOUT,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        # told the campaign is finished, the worker leaves by itself
        w_out, w_err = worker.communicate(timeout=30)
    finally:
        stop(worker)
    assert worker.returncode == 0, w_err
    data = index(out)
    assert data["campaign_id"] == "remote"
    assert [r["status"] for r in data["runs"]] == ["done", "done"]
    assert [r["run_id"] for r in data["runs"]] == ["remote-1", "remote-2"]
    # the same worker process (its id carries its host and pid) evaluated every job of both runs
    me = f"{socket.gethostname()}-{worker.pid}-"
    ids: set[str] = set()
    for run in data["runs"]:
        run_dir = out / run["dir"]
        jobs = evaluations(run_dir)
        ids |= {e["worker"] for e in jobs}
        assert jobs and len(ids) == 1 and next(iter(ids)).startswith(me), (run["name"], ids)
        assert run["summary"]["workers_seen"] == 1 and run["summary"]["run_id"] == run["run_id"]
    assert "in 2 runs (remote-1, remote-2)" in w_out, w_out


@pytest.mark.slow
def test_local_workers_serve_every_run_of_a_campaign(tmp_path):
    plan = write(tmp_path / "plan.toml", FOLLOW_PLAN)
    out = tmp_path / "local"
    result = evo(
        "campaign", str(plan), "--out", str(out), "--workers", "2", "--quiet", timeout=TIMEOUT
    )
    assert result.returncode == 0, result.stderr
    data = index(out)
    assert [r["status"] for r in data["runs"]] == ["done", "done"]
    for run in data["runs"]:
        workers = {e["worker"] for e in evaluations(out / run["dir"])}
        assert workers and all(w.startswith(("local0-", "local1-")) for w in workers), workers
        assert run["summary"]["workers_seen"] == 2


@pytest.mark.slow
def test_a_follower_of_the_last_run_leaves_when_the_campaign_master_is_gone(tmp_path):
    """A worker still busy when the campaign ended never hears "finished": having served the
    campaign's last run, it leaves after gone_after_last_s of silence instead of waiting on."""
    from evo_iupg.common.transport.session import CampaignKeys, session_config
    from evo_iupg.worker.service import CampaignFollower

    plan = write(
        tmp_path / "plan.toml",
        'seeds = [1]\npreset = "tiny"\n[[runs]]\ntask = "symreg"\nset = { generations = 100000 }\n',
    )
    out = tmp_path / "gone"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    master = subprocess.Popen(
        [*command("evo"), "campaign", str(plan), "--out", str(out), "--listen", endpoint,
         "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    result: dict[str, object] = {}
    try:
        config = session_config("client", [], [endpoint])
        with CampaignFollower(
            CampaignKeys("gone"), config, get_timeout_s=0.5, gone_after_last_s=1.0
        ) as follower:

            def follow() -> None:
                result["jobs"] = follower.run()

            thread = threading.Thread(target=follow, daemon=True)
            thread.start()

            def evaluated() -> bool:  # the follower's results are in the run's log
                logs = (out / "runs").glob("*/events.jsonl") if (out / "runs").exists() else []
                return any(EVALUATION_MARK in p.read_bytes() for p in logs)

            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not evaluated():
                time.sleep(0.05)
            assert evaluated(), "no job was served"
            master.send_signal(signal.SIGKILL)  # the master dies without a word
            master.wait(timeout=10)
            gone_at = time.monotonic()
            thread.join(timeout=30)
            assert not thread.is_alive(), "the follower still waits for a master that is gone"
            assert time.monotonic() - gone_at >= 1.0  # it waited out the silence first
            assert follower.served == ["gone-1"] and result["jobs"] > 0
    finally:
        stop(master)


def test_a_follower_counts_a_run_it_serves_again_once(tmp_path):
    """A campaign master killed and resumed names the run it was serving again: the follower
    serves it again, and its summary still counts it as one run."""
    from evo_iupg.common.transport.session import CampaignKeys, open_session, session_config
    from evo_iupg.worker.service import CampaignFollower

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with open_session(session_config("peer", [endpoint], [])):  # a site with no master on it
        config = session_config("client", [], [endpoint])
        with CampaignFollower(
            CampaignKeys("again"), config, get_timeout_s=0.3, gone_after_last_s=0.0
        ) as follower:
            for _ in range(2):  # the run's master is silent: the follower leaves it each time
                assert follower._serve("again-1", 1, 1) == "left"
            assert follower.served == ["again-1"]  # the summary line counts len(served) runs


def test_an_interrupted_campaign_marks_its_run_interrupted(tmp_path):
    """campaign.json says what a monitor should read after Ctrl-C: the run is interrupted
    (the same command resumes it), not still running."""
    plan = write(
        tmp_path / "plan.toml",
        'seeds = [1]\n[[runs]]\ntask = "quadruped"\npreset = "tiny"\n'
        'set = { "budget.evaluations" = 100000, thresholds = [0.95, 0.95, 0.95] }\n',
    )
    out = tmp_path / "camp"
    proc = subprocess.Popen(
        [*command("evo"), "campaign", str(plan), "--out", str(out), "--workers", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=HERE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not any(
            (run / "events.jsonl").exists() and (run / "events.jsonl").read_bytes().count(
                EVALUATION_MARK) >= 3 for run in (out / "runs").glob("*")
        ):  # fmt: skip
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    assert [r["status"] for r in index(out)["runs"]] == ["interrupted"]
