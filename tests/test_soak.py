"""A short soak (bench/soak.py, 45 s): a quadruped run with 2 workers, one SIGKILLed and
replaced every 6 s, the master SIGKILLed and resumed every 18 s (checkpoints every 5 s), then
every invariant of the long soak but RSS (a worker lives ~12 s here: too short for a warm-up
to mean anything).
And what soaking turned up: the local workers of ``evo run`` must not outlive a SIGKILLed
master."""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_runner import command
from evo_iupg.master.rundir import EVALUATION_MARK

pytestmark = pytest.mark.slow  # real processes killed and restarted; still in the default suite

SOAK = Path(__file__).resolve().parent.parent / "bench" / "soak.py"


def load_soak():
    spec = importlib.util.spec_from_file_location("evo_soak", SOAK)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_a_short_soak_keeps_every_invariant(tmp_path):
    soak = load_soak()
    report = soak.run(
        [
            "--minutes", "0.75",
            "--workers", "2",
            "--worker-kill-s", "6",
            "--master-kill-s", "18",
            "--checkpoint-s", "5",
            "--warmup-s", "8",
            "--master-warmup-s", "8",
            "--min-span-s", "8",
            "--sample-s", "2",
            "--skip-rss",
            "--quiet",
            "--out", str(tmp_path / "soak"),
            "--out-json", str(tmp_path / "soak.json"),
        ]
    )  # fmt: skip
    table = soak.render(report)
    failed = {
        name: v["detail"]
        for name, v in report["invariants"].items()
        if not v["ok"] and name != "RSS flat after warm-up"
    }
    assert not failed, table
    f = report["figures"]
    assert f["master_restarts"] == 2 and f["worker_kills"] >= 5, table
    assert f["evaluations"] > 0 and f["requeue_events"] >= 1, table
    assert report["invariants"]["open fds flat"]["ok"], table


def children_of(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError, IndexError):
                stat = Path(f"/proc/{entry}/stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_local_workers_do_not_outlive_a_sigkilled_master(tmp_path):
    out = tmp_path / "run"
    args = ["run", "quadruped", "--preset", "tiny", "--workers", "2", "--quiet", "--out", str(out)]
    args += ["--set", "budget.evaluations=0", "--set", "thresholds=0.9,0.9,0.9"]
    master = subprocess.Popen(
        [*command("evo"), *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            events = out / "events.jsonl"
            if events.exists() and events.read_bytes().count(EVALUATION_MARK) >= 10:
                break
            time.sleep(0.2)
        workers = children_of(master.pid)
        assert len(workers) == 2, f"expected the 2 local workers, found {workers}"
        master.kill()
        master.wait(timeout=10)
        deadline = time.monotonic() + 15
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if alive(w)], "local workers outlived their master"
    finally:
        if master.poll() is None:
            master.kill()
            master.wait(timeout=10)
        for w in workers:  # ours: started by the master this test started
            if alive(w):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(w, signal.SIGKILL)
