"""One writer per run directory (its OS lock), through the real commands: a second writer of
any kind is refused in one line naming the holder and changes nothing, the first run ends as
if alone, a killed holder never blocks a resume; an interrupt says what it wrote; a report
refuses a finished run's log that disagrees with its summary."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from cli_runner import command, evo, wait_for
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.rundir import (
    EVALUATION_MARK,
    LOCK,
    DirLock,
    RunDir,
    RunDirBusy,
    holder_of,
    log_disagreement,
)

pytestmark = pytest.mark.slow  # real runs raced, interrupted and killed

#: a symreg run of about 15 s on one core: long enough to race, deterministic (its distributed
#: history is its serial one, so every run of it ends with the same front_history_sha256)
LONG = ["symreg", "--preset", "tiny", "--set", "generations=100", "--set", "checkpoint_s=1"]
HOST = socket.gethostname()
RUN_S = 240  # the most any of these runs may take on a loaded 2-core machine


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> dict:
    """The summary of LONG run alone (serially: the same history)."""
    out = tmp_path_factory.mktemp("alone") / "run"
    done = evo("run", *LONG, "--workers", "0", "--quiet", "--out", str(out), timeout=RUN_S)
    assert done.returncode == 0, done.stderr
    return read(out / "summary.json")


def read(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


@contextlib.contextmanager
def running(*args: str, cwd: Path | None = None, **env: str) -> Iterator[subprocess.Popen]:
    """The command ``args`` (``evo ...``, ``evo-master ...``) under way; killed if a test
    leaves it running."""
    proc = subprocess.Popen(
        [*command(args[0]), *args[1:]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env={**os.environ, **env},
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def finish(proc: subprocess.Popen, timeout: float = RUN_S) -> tuple[str, str]:
    """Its stdout and stderr once it has ended (by ``timeout``)."""
    return proc.communicate(timeout=timeout)


def interrupt(proc: subprocess.Popen) -> tuple[str, str]:
    """Ctrl-C: its stdout and stderr once it has ended (within a minute)."""
    proc.send_signal(signal.SIGINT)
    return finish(proc, timeout=60)


def evaluations_logged(run_dir: Path) -> int:
    path = run_dir / "events.jsonl"
    return path.read_bytes().count(EVALUATION_MARK) if path.exists() else 0


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def one_line(result: subprocess.CompletedProcess) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def assert_refused(result: subprocess.CompletedProcess, holder: subprocess.Popen) -> None:
    """Exit 2, one line naming the holder's pid and host."""
    assert result.returncode == 2, (result.stdout, result.stderr)
    line = one_line(result)
    assert f"in use by pid {holder.pid} on host {HOST}" in line, line


def assert_as_if_alone(summary: dict, alone: dict) -> None:
    assert summary["front_history_sha256"] == alone["front_history_sha256"]
    assert summary["evaluations"] == alone["evaluations"]
    assert summary["steps_simulated"] == alone["steps_simulated"]


def lock_pid(run_dir: Path) -> int | None:
    try:
        return int(json.loads((run_dir / LOCK).read_text())["pid"])
    except (OSError, ValueError, KeyError):
        return None


@pytest.fixture
def live(tmp_path) -> Iterator[tuple[subprocess.Popen, Path]]:
    """LONG under way with one local worker, past its first checkpoint."""
    out = tmp_path / "live"
    with running("evo", "run", *LONG, "--out", str(out), "--workers", "1", "--quiet") as proc:
        wait_for(lambda: (out / "checkpoint.pkl").exists(), RUN_S, "the first checkpoint")
        yield proc, out


def assert_left_resumable(out: Path, err: str, line: str, workers: str, alone: dict) -> None:
    """An interrupted run that said ``line`` last: the files it names are there, and
    evo run --resume continues it to the history of the run alone."""
    assert err.strip().splitlines()[-1] == line
    summary = read(out / "summary.json")
    assert summary["stop_reason"] == "interrupted" and summary["evaluations"] < 8000
    assert isinstance(read(out / "best.json"), list)
    assert (out / "checkpoint.pkl").exists()
    again = evo("run", "--resume", str(out), "--workers", workers, "--quiet", timeout=RUN_S)
    assert again.returncode == 0, again.stderr
    assert_as_if_alone(read(out / "summary.json"), alone)


# ------------------------------------------------------------------ the one writer
def test_a_live_run_refuses_every_other_writer_and_ends_as_if_alone(live, alone):
    """The issue's race: evo run --resume of a live run was accepted, and both wrote the log."""
    proc, out = live
    port = free_loopback_port()
    others = [
        ("run", "--resume", str(out), "--workers", "1", "--quiet"),
        ("run", "--resume", str(out), "--workers", "0", "--quiet"),
        ("run", "symreg", "--preset", "tiny", "--out", str(out), "--workers", "0", "--quiet"),
    ]
    for args in others:
        assert_refused(evo(*args, timeout=120), proc)
    served = ["symreg", "--run-id", "other", "--resume", str(out)]
    master = subprocess.run(
        [*command("evo-master"), *served, "--listen", f"tcp/127.0.0.1:{port}", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert_refused(master, proc)
    assert proc.poll() is None, "the run ended before every writer was tried: no race"
    _, err = finish(proc)
    assert proc.returncode == 0, err
    summary = read(out / "summary.json")
    assert_as_if_alone(summary, alone)
    log = events(out)
    assert not [e for e in log if e["type"] == "resume"]  # no one else wrote here
    assert sum(e["type"] == "evaluation" for e in log) == summary["evaluations"]
    assert not (out / LOCK).exists()  # let go at the end: nothing left that is not data
    report = evo("report", str(out), timeout=120)
    assert report.returncode == 0, report.stderr


def test_a_resume_after_its_holder_was_killed_takes_the_directory_at_once(live, alone):
    proc, out = live
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert lock_pid(out) == proc.pid  # its lock file stays, naming a process that is gone
    again = evo("run", "--resume", str(out), "--workers", "1", "--quiet", timeout=RUN_S)
    assert again.returncode == 0, again.stderr  # not refused: no process holds the lock
    assert_as_if_alone(read(out / "summary.json"), alone)
    assert not (out / LOCK).exists()
    report = evo("report", str(out), timeout=120)  # a resumed run's log agrees with its summary
    assert report.returncode == 0, report.stderr


def test_a_waiting_master_holds_its_run_and_an_interrupt_leaves_it_resumable(tmp_path, alone):
    """evo-master as the holder (no worker yet, nothing evaluated), then interrupted: what it
    says it wrote is there, and evo run --resume continues it to the history of one run."""
    out = tmp_path / "served"
    listen = f"tcp/127.0.0.1:{free_loopback_port()}"
    served = ("evo-master", *LONG, "--run-id", "served", "--out", str(out), "--listen", listen)
    with running(*served, "--quiet") as proc:
        wait_for(lambda: lock_pid(out) == proc.pid, 120, "the master to hold its run")
        assert_refused(evo("run", "--resume", str(out), "--workers", "1", timeout=120), proc)
        _, err = interrupt(proc)
    assert proc.returncode == 130, err
    said = f"evo-master ... --resume {out} continues it"
    line = f"evo-master: interrupted (checkpoint, summary and best genome written; {said})"
    assert_left_resumable(out, err, line, "1", alone)


def write_plan(path: Path) -> Path:
    path.write_text(
        'seeds = [0]\npreset = "tiny"\nset = { generations = 100, checkpoint_s = 1 }\n'
        '[[runs]]\ntask = "symreg"\n',
        encoding="utf-8",
    )
    return path


def test_campaigns_and_runs_refuse_each_others_live_directories(tmp_path, alone):
    """Two evo campaign on one --out; evo run --resume of the run a campaign serves; and a
    campaign resuming a run that evo run --resume is writing: each refused, nothing changed."""
    plan = write_plan(tmp_path / "plan.toml")
    camp = tmp_path / "camp"
    args = ("campaign", str(plan), "--out", str(camp), "--quiet")
    with running("evo", *args, "--workers", "1") as proc:
        wait_for(lambda: list(camp.glob("runs/*/checkpoint.pkl")), RUN_S, "a checkpoint")
        (run_dir,) = (p.parent for p in camp.glob("runs/*/checkpoint.pkl"))
        index = (camp / "campaign.json").read_bytes()
        assert_refused(evo(*args, "--workers", "0", timeout=120), proc)
        assert_refused(evo("run", "--resume", str(run_dir), "--workers", "1", timeout=120), proc)
        assert (camp / "campaign.json").read_bytes() == index
        assert proc.poll() is None, "the campaign ended before it was raced"
        _, err = interrupt(proc)
    assert proc.returncode == 130, err
    assert [r["status"] for r in read(camp / "campaign.json")["runs"]] == ["interrupted"]
    with running("evo", "run", "--resume", str(run_dir), "--workers", "1", "--quiet") as resumed:
        wait_for(lambda: lock_pid(run_dir) == resumed.pid, 120, "evo run to hold the run")
        index = (camp / "campaign.json").read_bytes()
        refused = evo(*args, "--workers", "0", timeout=120)
        assert_refused(refused, resumed)
        assert "run symreg-tiny-s0-both-" in one_line(refused)
        assert (camp / "campaign.json").read_bytes() == index  # nothing marked, nothing run
        assert resumed.poll() is None, "the resumed run ended before it was raced"
        _, err = finish(resumed)
    assert resumed.returncode == 0, err
    assert_as_if_alone(read(run_dir / "summary.json"), alone)
    assert sum(e["type"] == "resume" for e in events(run_dir)) == 1  # evo run's, no other
    done = evo(*args, "--workers", "0", timeout=RUN_S)  # the campaign takes its result
    assert done.returncode == 0, done.stderr
    entry = read(camp / "campaign.json")["runs"][0]
    assert entry["status"] == "done"
    assert entry["summary"]["front_history_sha256"] == alone["front_history_sha256"]
    assert not list(camp.rglob(LOCK))


def test_a_lock_is_shared_within_a_process_and_refused_across_processes(tmp_path):
    run = tmp_path / "run"
    first = DirLock.acquire(run, "run directory")  # makes the directory
    again = DirLock.acquire(run, "run directory")  # a campaign's run, taken by its RunDir
    assert holder_of(run) is None  # not another process's
    again.release()
    assert (run / LOCK).exists()
    first.release()
    first.release()  # once only
    assert not run.exists()  # it made the directory, and nothing else was put there
    held = tmp_path / "held"
    held.mkdir()
    (held / "config.json").write_text("{}")
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time; from evo_iupg.master.rundir import DirLock; "
         "DirLock.acquire(sys.argv[1], 'run directory'); print('held', flush=True); "
         "time.sleep(60)", str(held)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        assert f"pid {holder.pid} on host {HOST}" in str(holder_of(held))
        before = {p.name: p.read_bytes() for p in held.iterdir()}
        for resume in (True, False):
            with pytest.raises(RunDirBusy, match=f"in use by pid {holder.pid}"):
                RunDir(held, resume=resume)
        assert {p.name: p.read_bytes() for p in held.iterdir()} == before
    finally:
        holder.kill()
        holder.wait(timeout=30)
    RunDir(held, resume=True).close()  # its holder is gone: at once
    assert not (held / LOCK).exists()
    with pytest.raises(BadInput, match="already holds a run"):
        RunDir(held)


# ------------------------------------------------------------------ what an interrupt says
@pytest.mark.parametrize(
    ("workers", "sets", "when"),
    [
        ("2", [], "before its first checkpoint"),
        ("0", ["--set", "checkpoint_s=0.3"], "after two checkpoints"),
    ],
    ids=["local-workers-early", "serial-later"],
)
def test_an_interrupt_writes_what_it_says_and_resume_continues_it(
    tmp_path, alone, workers, sets, when
):
    out = tmp_path / "ri"
    long = [*LONG[:3], "--set", "generations=100"]  # checkpoint_s: the preset's 60 s
    with running("evo", "run", *long, *sets, "--workers", workers, "--out", str(out)) as proc:
        if sets:
            wait_for(lambda: (out / "checkpoint.prev.pkl").exists(), RUN_S, "two checkpoints")
        else:
            wait_for(lambda: evaluations_logged(out) >= 5, RUN_S, "5 evaluations")
            assert not (out / "checkpoint.pkl").exists()
        _, err = interrupt(proc)
    assert proc.returncode == 130, (when, err)
    said = f"evo run --resume {out} continues it"
    line = f"evo: interrupted (checkpoint, summary and best genome written; {said})"
    assert_left_resumable(out, err, line, workers, alone)


SLOW_TO_BUILD = """
import os, pathlib, time
from evo_iupg.common.tasks.symreg import SymbolicRegressionTask

class SlowToBuild(SymbolicRegressionTask):
    def __init__(self, config):
        pathlib.Path(os.environ["BUILDING"]).touch()
        time.sleep(60)
        super().__init__(config)
"""


@pytest.mark.parametrize("workers", ["0", "2"])
def test_an_interrupt_before_the_run_started_says_nothing_was_written(tmp_path, workers):
    (tmp_path / "slow_task.py").write_text(SLOW_TO_BUILD, encoding="utf-8")
    marker, out = tmp_path / "building", tmp_path / "never"
    task = ("run", "slow_task:SlowToBuild", "--preset", "tiny", "--workers", workers)
    with running("evo", *task, "--out", str(out), cwd=tmp_path, BUILDING=str(marker)) as proc:
        wait_for(marker.exists, 120, "the task to be built")
        _, err = interrupt(proc)
    assert proc.returncode == 130, err
    assert err.strip() == "evo: interrupted before the run started: nothing written"
    assert not out.exists()


def test_an_interrupt_as_a_run_ends_leaves_its_summary_and_best(tmp_path):
    """The issue's SIGINT at 1.6 s: the run had ended and was telling its workers so; it said
    it wrote a summary and a best genome, and neither existed."""
    out = tmp_path / "ri"

    def ended() -> bool:  # its last generation's event (not its evaluations) is logged
        path = out / "events.jsonl"
        return path.exists() and b'"generation":6,"k":' in path.read_bytes()

    tiny = ("run", "symreg", "--preset", "tiny", "--workers", "2", "--out", str(out), "--quiet")
    with running("evo", *tiny) as proc:
        wait_for(ended, RUN_S, "the last generation")
        stdout, err = interrupt(proc)
    assert (out / "summary.json").exists() and (out / "best.json").exists()
    reason = read(out / "summary.json")["stop_reason"]
    assert reason == "generations"
    if proc.returncode == 0:  # the signal cut the goodbye to the workers short
        assert f"{out}: success=True (generations)" in stdout, err
    else:  # it came as the workers were being stopped
        assert proc.returncode == 130, err
        assert err.strip().splitlines()[-1] == (
            "evo: interrupted after the run had ended (generations; checkpoint, summary and "
            "best genome written)"
        )


# ------------------------------------------------------------------ the report's check
def test_a_report_refuses_a_finished_runs_log_that_disagrees_with_its_summary(tmp_path):
    out = tmp_path / "run"
    done = evo("run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--out",
               str(out), timeout=RUN_S)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = (out / "events.jsonl").read_text().splitlines(keepends=True)
    gens = [i for i, line in enumerate(lines) if '"type":"generation"' in line]
    extra = lines[gens[2] + 1 : gens[3]]  # a generation's evaluations, without its end
    cases = {
        # a second writer's evaluations appended: more than the summary counts
        "more": lines + extra,
        # a second writer's resume interleaved: a generation counts back
        "back": lines[: gens[4] + 1] + lines[gens[2] + 1 : gens[3] + 1] + lines[gens[4] + 1 :],
        # evaluations lost: fewer than the summary counts, counts that disagree on the way
        "fewer": lines[: gens[1] + 1] + lines[gens[1] + 5 :],
    }
    expected = {
        "more": f"it holds {480 + len(extra)} evaluation events, summary.json counts 480",
        "back": "event #",
        "fewer": "event #",
    }
    for name, text in cases.items():
        copy = tmp_path / name
        shutil.copytree(out, copy)
        (copy / "events.jsonl").write_text("".join(text))
        refused = evo("report", str(copy), timeout=120)
        assert refused.returncode == 2, (name, refused.stdout, refused.stderr)
        line = one_line(refused)
        assert f"{copy / 'events.jsonl'}: disagrees with the summary.json" in line
        assert expected[name] in line, line
        assert not (copy / "report").exists()
        # a run still going (no summary yet) or paused (its summary so far) is still read
        summary = read(copy / "summary.json")
        (copy / "summary.json").write_text(json.dumps({**summary, "stop_reason": "interrupted"}))
        assert evo("report", str(copy), timeout=120).returncode == 0
        (copy / "summary.json").unlink()
        assert evo("report", str(copy), timeout=120).returncode == 0


def test_the_log_check_follows_the_evaluation_counts_events_state():
    summary = {"stop_reason": "budget.evaluations", "evaluations": 2}
    good = [
        {"type": "evaluation", "evaluations": 1},
        {"type": "resume", "evaluations": 1},
        {"type": "evaluation", "evaluations": 2},
        {"type": "shaping", "evaluations": 2},
    ]
    assert log_disagreement(good, summary) is None
    swapped = [good[0], good[2], good[1], good[3]]
    assert log_disagreement(swapped, summary) == (
        "event #3 (resume) counts 1 evaluations so far, but 2 evaluation events come up to it"
    )
    assert (
        log_disagreement(good[:1], summary) == "it holds 1 evaluation events, summary.json counts 2"
    )
    assert log_disagreement(good[:1], {**summary, "stop_reason": "interrupted"}) is None
    assert log_disagreement(good[:1], None) is None
