"""A second site behind a router: master <- evo-router <- 2 workers, the router killed and
restarted mid-run (real processes on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from cli_runner import command, wait_for
from evo_iupg.master.embedded import free_loopback_port

pytestmark = pytest.mark.slow


def evaluation_events(run_dir: Path) -> list[dict]:
    path = run_dir / "events.jsonl"
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):  # the last line may be half written
            rows.append(json.loads(line))
    return [r for r in rows if r.get("type") == "evaluation"]


def test_router_killed_and_restarted_mid_run_loses_nothing(tmp_path):
    site_a = f"tcp/127.0.0.1:{free_loopback_port()}"  # the master's
    site_b = f"tcp/127.0.0.1:{free_loopback_port()}"  # the router's, where the workers are
    out = tmp_path / "run"
    procs: list[subprocess.Popen] = []

    def start(args: list[str]) -> subprocess.Popen:
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        return proc

    def start_router() -> subprocess.Popen:
        return start([*command("evo-router"), "--listen", site_b, "--connect", site_a])

    try:
        master = start(
            [*command("evo-master"), "quadruped", "--preset", "tiny", "--seed", "4",
             "--set", "budget.evaluations=80", "--set", "lease_s=3", "--run-id", "relay",
             "--listen", site_a, "--out", str(out), "--quiet"]
        )  # fmt: skip
        router = start_router()
        workers = [
            start(
                [*command("evo-worker"), "--run-id", "relay", "--connect", site_b, "--id", f"b{i}"]
            )
            for i in range(2)
        ]
        wait_for(lambda: len(evaluation_events(out)) >= 24, 120, "24 evaluations via the router")
        router.send_signal(signal.SIGKILL)
        router.wait(timeout=10)
        cut_at = len(evaluation_events(out))
        time.sleep(1.0)
        start_router()  # the same endpoints again: workers and master reconnect by themselves
        _, err = master.communicate(timeout=180)
        assert master.returncode == 0, err[-2000:]
        for w in workers:
            w.wait(timeout=30)
            assert w.returncode == 0
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
    summary = json.loads((out / "summary.json").read_text())
    events = evaluation_events(out)
    assert summary["evaluations"] == len(events)  # every evaluation logged once
    assert summary["stop_reason"] in ("success", "budget.evaluations")
    assert len({(e["job_id"], e["attempt"]) for e in events}) == len(events)
    assert len(events) > cut_at + 10  # the run went on through the new router
    assert {e.get("worker") for e in events[cut_at + 10 :]} >= {"b0", "b1"}  # both came back
    rows = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    requeued = {r["job_id"] for r in rows if r["type"] == "requeue"}
    assert requeued, "the jobs in flight across the dead router were handed out again"
    assert summary["requeued_jobs"] == len([r for r in rows if r["type"] == "requeue"])


def test_the_router_says_when_its_link_to_the_master_is_missing_comes_and_goes(monkeypatch, caplog):
    from evo_iupg.common.transport import router, session
    from evo_iupg.common.transport.session import open_session, session_config

    monkeypatch.setattr(session, "NOTE_AFTER_S", 0.0)
    site_a = f"tcp/127.0.0.1:{free_loopback_port()}"
    site_b = f"tcp/127.0.0.1:{free_loopback_port()}"
    stop = threading.Event()
    config = session_config("router", [site_b], [site_a])
    with caplog.at_level(logging.INFO, logger="evo.router"):
        serving = threading.Thread(target=router.serve, args=(config, stop))
        serving.start()
        try:
            wait_for(lambda: f"no link to {site_a} after" in caplog.text, 20, "no link said")
            master = open_session(session_config("peer", [site_a], []))
            wait_for(lambda: f"linked to {site_a}" in caplog.text, 20, "the link said")
            master.close()
            wait_for(lambda: f"lost the link to {site_a}" in caplog.text, 30, "its loss said")
        finally:
            stop.set()
            serving.join(timeout=30)


def test_a_router_without_an_upstream_is_a_hub_master_and_workers_meet_at(
    tmp_path, caplog, monkeypatch
):
    from evo_iupg.common.transport import router, session
    from evo_iupg.common.transport.session import Keys, session_config
    from evo_iupg.master.run import resolve_spec
    from evo_iupg.master.service import MasterService
    from evo_iupg.worker.service import Worker
    from harness import drive

    monkeypatch.setattr(session, "NOTE_AFTER_S", 0.0)  # a missing upstream would be said at once
    hub = f"tcp/127.0.0.1:{free_loopback_port()}"
    stop = threading.Event()
    with caplog.at_level(logging.INFO, logger="evo.router"):
        serving = threading.Thread(
            target=router.serve, args=(session_config("router", [hub], []), stop)
        )
        serving.start()
        try:
            keys = Keys("hub")
            spec = resolve_spec(
                "synthetic:SyntheticTask", "tiny", "both", None,
                {"budget.evaluations": "30", "threshold": "0.99"}, seed=1,
            )  # fmt: skip
            master = MasterService(
                spec, tmp_path / "run", keys, session_config("peer", [], [hub]),
                show_progress=False,
            )  # fmt: skip
            worker = Worker(keys, session_config("client", [], [hub]), "w", max_idle_s=30)
            summary = drive(master, [worker])
        finally:
            stop.set()
            serving.join(timeout=30)
    assert summary["evaluations"] == 30 and worker.stats.jobs >= 30
    assert "routing for everyone connected to it" in caplog.text
    assert "no link" not in caplog.text  # a hub has no link to miss
