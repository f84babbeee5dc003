"""``evo-router``: a Zenoh router, the meeting point of a second site.

Workers on a site that cannot reach the master directly connect to a router on their own side;
the router connects on to the master (or to the router of the master's site) and routes every
key between them: jobs, results, fronts, heartbeats, liveliness. It holds no state of its own, so
killing and restarting it costs only the jobs in flight across it (their leases expire or their
workers' tokens go, and the master hands them out again). A router-mode Python session is all
it is; TLS and access control come from a ``--zenoh-config`` file as for master and workers.
"""

from __future__ import annotations

import signal
import threading
import time

import zenoh
from evo_iupg.common.transport.session import open_session


def serve(config: zenoh.Config, stop: threading.Event | None = None) -> float:
    """Route until ``stop`` is set or SIGINT/SIGTERM arrives; returns the seconds it served."""
    stop = stop or threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    started = time.monotonic()
    session = open_session(config)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return time.monotonic() - started
