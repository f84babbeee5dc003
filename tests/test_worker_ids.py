"""Worker ids that cannot collide. Containers on one host's network share its hostname, and
under ``init: true`` each runs the worker as the same pid: two such workers must still be two
workers of the run. Here two real ``evo-worker`` processes are forced onto one hostname and
one pid, each in UTS and pid namespaces of its own (``unshare``), as the containers are."""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
from cli_runner import command
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.transport.session import Keys, checked_id, open_session, session_config
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.run import resolve_spec
from evo_iupg.master.rundir import read_events
from evo_iupg.master.service import MasterService
from evo_iupg.worker import service as worker_service
from evo_iupg.worker.service import Worker, default_worker_id

TESTS = Path(__file__).parent
UNSHARE = ["unshare", "--uts", "--pid", "--fork", "--mount-proc"]


def namespaces_unavailable() -> str | None:
    """Why two processes cannot be given one hostname and one pid here, or None."""
    if shutil.which("unshare") is None:
        return "no unshare(1) on PATH (util-linux)"
    probe = subprocess.run(
        [*UNSHARE, "sh", "-c", 'hostname twin && echo "$$ $(hostname)"'],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    if probe.returncode != 0 or probe.stdout.split() != ["1", "twin"]:
        why = (probe.stderr or probe.stdout).strip().splitlines()
        return f"cannot make UTS and pid namespaces here (needs root): {why[-1] if why else ''}"
    return None


NO_NAMESPACES = namespaces_unavailable()


def test_the_default_id_names_host_and_pid_and_differs_per_process_start():
    ids = {default_worker_id("twin", 1) for _ in range(50)}
    assert len(ids) == 50
    for worker_id in ids:
        assert re.fullmatch(r"twin-1-[0-9a-f]{6}", worker_id), worker_id
        checked_id("--id", worker_id)  # it names a key
    assert default_worker_id().startswith(f"{os.uname().nodename}-{os.getpid()}-")


@pytest.mark.skipif(NO_NAMESPACES is not None, reason=str(NO_NAMESPACES))
def test_two_workers_of_one_hostname_and_pid_both_serve_the_run(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    sets = {"budget.evaluations": "60", "threshold": "0.99", "step_s": "0.02"}  # about 7 s
    spec = resolve_spec("synthetic:SlowStepTask", "tiny", "both", None, sets, seed=1)
    master = MasterService(
        spec,
        tmp_path / "run",
        Keys("twins"),
        session_config("peer", [endpoint], []),
        show_progress=False,
    )
    worker = [*command("evo-worker"), "--run-id", "twins", "--connect", endpoint]
    env = {**os.environ, "PYTHONPATH": str(TESTS)}  # where the synthetic task is
    twins = [
        subprocess.Popen(
            [*UNSHARE, "sh", "-c", 'hostname twin && exec "$@"', "sh", *worker],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    # twins that both exited (could not start, say) end the run rather than leave it waiting
    master.unserved = lambda: None if any(p.poll() is None for p in twins) else "twins exited"
    try:
        summary = master.run()
        outputs = [p.communicate(timeout=30) for p in twins]  # told "done", they leave
    finally:
        master.close()
        for p in twins:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    said = {}
    for p, (out, err) in zip(twins, outputs, strict=True):
        assert p.returncode == 0, err
        last = re.search(r"^worker (\S+): (\d+) jobs", out, re.M)
        assert last is not None, out
        said[last[1]] = int(last[2])
        assert f"worker {last[1]} joined run twins" in err, err  # the log names the run
    # both were twin with pid 1, and are still two workers that each did work
    assert len(said) == 2 and all(i.startswith("twin-1-") for i in said), said
    assert all(jobs > 0 for jobs in said.values()), said
    assert summary["workers_seen"] == 2 and summary["evaluations"] == 60
    evaluated = {e["worker"] for e in read_events(tmp_path / "run") if e["type"] == "evaluation"}
    assert evaluated == set(said)


def test_a_worker_whose_id_is_taken_says_so_at_once_in_one_line(monkeypatch, caplog):
    """An explicit --id that a live worker holds: said within a couple of seconds, once, long
    before the refusal at the end of the wait (the holder may just have died)."""
    monkeypatch.setattr(worker_service, "ID_FREE_WAIT_S", 6.0)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys = Keys("taken")
    refused: list[tuple[float, str]] = []

    def twin(started: float) -> None:
        try:
            Worker(keys, session_config("client", [], [endpoint]), "same").close()
        except BadInput as err:
            refused.append((time.monotonic() - started, str(err)))

    said = "worker id 'same' is in use by another worker of run 'taken': waiting up to 6 s"
    with (
        caplog.at_level(logging.WARNING, logger="evo.worker"),
        open_session(session_config("peer", [endpoint], [])),
        Worker(keys, session_config("client", [], [endpoint]), "same"),
    ):
        started = time.monotonic()
        thread = threading.Thread(target=twin, args=(started,), daemon=True)
        thread.start()
        while said not in caplog.text and thread.is_alive():
            time.sleep(0.05)
        warned_after = time.monotonic() - started
        assert said in caplog.text and thread.is_alive(), caplog.text
        thread.join(timeout=30)
    assert warned_after < 4.0
    assert len(refused) == 1 and refused[0][0] >= 6.0
    assert "worker id 'same' is in use" in refused[0][1]
    warnings = [r for r in caplog.records if "is in use" in r.getMessage()]
    assert len(warnings) == 1 and "\n" not in warnings[0].getMessage()
