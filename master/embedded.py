"""The embedded default of ``evo run``: a master and N local worker processes on loopback.

No router and nothing to configure: the master listens on a free ``tcp/127.0.0.1`` port it picks
itself, workers are ``evo-worker`` processes connected to it. Ctrl-C stops the workers, leaves a
resumable checkpoint and a summary.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any

from evo_iupg.common.transport.session import Keys, session_config
from evo_iupg.master.run import RunSpec
from evo_iupg.master.rundir import WORKERS_LOG, DirLock, read_checkpoint
from evo_iupg.master.service import MasterService


def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# A local worker serves only the master that started it (on a port that master picked; a
# resume picks another), and a worker keeps asking for ever while its master is away. So when
# the master dies without reaching its finally (SIGKILL, the OOM killer, a crash) its workers
# must not live on: on Linux the worker asks the kernel, first thing in the new process, for
# SIGTERM when its parent dies (PR_SET_PDEATHSIG), and leaves at once if the parent is already
# gone. (Not via preexec_fn: the master forks with Zenoh's threads running.)
_EXIT_WITH_PARENT = (
    "import ctypes, os, signal, sys; "
    "ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM)); "  # 1: PR_SET_PDEATHSIG
    "os.getppid() == int(sys.argv.pop(1)) or sys.exit(0); "
    "from evo_iupg.master.cli import main; sys.exit(main(sys.argv[1:]))"
)


def child_command(args: list[str]) -> list[str]:
    """``evo ARGS`` as a child of this process that ends when this process does (Linux)."""
    if sys.platform.startswith("linux"):
        return [sys.executable, "-c", _EXIT_WITH_PARENT, str(os.getpid()), *args]
    return [sys.executable, "-m", "evo_iupg.master.cli", *args]


def worker_command(run_id: str, endpoint: str, index: int) -> list[str]:
    """``evo worker`` for a local worker of this process, which ends when this process does."""
    args = ["worker", "--run-id", run_id, "--connect", endpoint]
    return child_command([*args, "--id", f"local{index}-{os.getpid()}"])


def stop_workers(procs: list[subprocess.Popen], grace_s: float = 5.0) -> None:
    deadline = time.monotonic() + grace_s
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGTERM)
    for proc in procs:
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_embedded(
    spec: RunSpec, out: Path, workers: int, show_progress: bool = True, resume: bool = False
) -> dict[str, Any]:
    """The run with ``workers`` local workers. It holds the run directory (its lock) from
    before it reads the checkpoint until its workers, whose messages go there, have exited."""
    lock = DirLock.acquire(Path(out), "run directory", create=not resume)
    try:
        return _serve_locally(spec, Path(out), workers, show_progress, resume)
    finally:
        lock.release()


def _serve_locally(
    spec: RunSpec, out: Path, workers: int, show_progress: bool, resume: bool
) -> dict[str, Any]:
    # a resumed run keeps its key space: its checkpoint names the run id
    run_id = (read_checkpoint(out)["run_id"] if resume else "") or f"local-{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    config = session_config("peer", listen=[endpoint], connect=[])
    master = MasterService(
        spec, out, Keys(run_id), config, resume=resume, show_progress=show_progress
    )
    procs: list[subprocess.Popen] = []
    # the workers' own messages go to the run directory: the master reports their failures
    # on the terminal itself, and nothing draws across its live panel
    log = open(out / WORKERS_LOG, "ab")  # noqa: SIM115 - closed in the finally below
    grace_s = 0.0
    try:
        for i in range(workers):
            procs.append(
                subprocess.Popen(
                    worker_command(run_id, endpoint, i),
                    stdout=subprocess.DEVNULL,
                    stderr=log,
                    # workers are told "done" by the master; Ctrl-C is the master's to handle
                    start_new_session=True,
                )
            )
        master.unserved = lambda: _all_exited(procs, out / WORKERS_LOG)
        result = master.run()
        grace_s = 5.0  # they were told "done" and exit by themselves
    finally:
        # interrupted or failed: the master has written its checkpoint and summary; stop
        # the workers now rather than after the grace period
        master.close()
        stop_workers(procs, grace_s=grace_s)
        log.close()
    return result


def _all_exited(procs: list[subprocess.Popen], log: Path) -> str | None:
    """Why a run whose only workers are ``procs`` can go no further, or None: they have all
    exited (a task that kills its worker, say: every worker in turn takes its job again)."""
    codes = [proc.poll() for proc in procs]
    if not procs or any(code is None for code in codes):
        return None
    return f"every local worker has exited (exit codes {codes}; their messages are in {log})"
