"""Driving an in-process master with in-process workers (real Zenoh sessions on loopback)."""

from __future__ import annotations

import threading
from collections.abc import Callable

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
