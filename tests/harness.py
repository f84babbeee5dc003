"""Driving an in-process master with in-process workers (real Zenoh sessions on loopback)."""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from evo_iupg.master.service import MasterService
from evo_iupg.worker.service import Worker


def drive(
    master: MasterService, workers: list[Worker], before_run: Callable[[], None] | None = None
) -> dict:
    """Run ``master`` to its end with ``workers`` on threads; close everything; the summary."""
    threads = [threading.Thread(target=w.run, daemon=True) for w in workers]
    for t in threads:
        t.start()
    try:
        if before_run is not None:
            before_run()
        summary = master.run()
    finally:
        master.close()
        for t in threads:
            t.join(timeout=10)
        for w in workers:
            w.close()
    assert not any(t.is_alive() for t in threads), "a worker did not hear 'done'"
    return summary


def refused_a_link(keys: Any, config: Any) -> bool:
    """Is a worker with ``config`` refused a link (BadInput at its ``--max-idle-s`` of 2 s),
    rather than linked and then idle? Tried on a thread, for at most 30 s."""
    from evo_iupg.common.core.errors import BadInput

    outcome: list[bool] = []

    def intrude() -> None:
        try:
            with Worker(keys, config, "intruder", get_timeout_s=1.0, max_idle_s=2.0) as w:
                w.run()
            outcome.append(False)
        except BadInput:
            outcome.append(True)

    t = threading.Thread(target=intrude, daemon=True)
    t.start()
    t.join(timeout=30)
    return outcome == [True]


def in_processes(fn: Callable[..., Any], *calls: tuple) -> list[Any]:
    """``fn(*call)`` for each call, side by side in fresh processes, one per core: serial runs
    that do not depend on each other (a run with and one without stopping) take about as long
    as one. Spawned, not forked: a fork would copy this process's transport threads' state."""
    workers = min(len(calls), os.cpu_count() or 1)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        return [future.result() for future in [pool.submit(fn, *call) for call in calls]]
