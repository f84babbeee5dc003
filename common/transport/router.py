"""``evo-router``: a Zenoh router, the meeting point of a second site.

Workers on a site that cannot reach the master directly connect to a router on their own side;
the router connects on to the master (or to the router of the master's site) and routes every
key between them: jobs, results, fronts, heartbeats, liveliness. It holds no state of its own, so
killing and restarting it costs only the jobs in flight across it (their leases expire or their
workers' tokens go, and the master hands them out again). A router-mode Python session is all
it is; TLS and access control come from a ``--zenoh-config`` file as for master and workers.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time

import zenoh
from evo_iupg.common.core.signals import stop_signals
from evo_iupg.common.transport.session import NO_LINK_ADVICE, Patience, open_session

log = logging.getLogger("evo.router")


def links_up(session: zenoh.Session) -> int:
    """The routers and peers this session has a link to: the master's side (its workers,
    clients, are not counted)."""
    return len(list(session.info.routers_zid())) + len(list(session.info.peers_zid()))


def serve(config: zenoh.Config, stop: threading.Event | None = None) -> float:
    """Route until ``stop`` is set or a stop signal arrives (:func:`stop_signals`); returns
    the seconds it served. Says when its link to the master's side comes up and goes, and
    when it has none for a while."""
    stop = stop or threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in stop_signals():
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    started = time.monotonic()
    upward = ", ".join(json.loads(config.get_json("connect/endpoints")))
    session = open_session(config)
    try:
        if upward:
            _watch_link(session, upward, stop)
        else:  # a hub: master and workers connect to it, it links to nobody
            log.info("routing for everyone connected to it (no --connect)")
            stop.wait()
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return time.monotonic() - started


def _watch_link(session: zenoh.Session, upward: str, stop: threading.Event) -> None:
    """Until ``stop``: say when the link to ``upward`` comes up and goes, and while there is
    none, now and then (:class:`Patience`)."""
    linked, waiting = False, Patience()
    while not stop.wait(0.5):
        if links_up(session) > 0:
            if not linked:
                log.info("linked to %s", upward)
            linked = True
        elif linked:
            log.warning("lost the link to %s; trying again", upward)
            linked, waiting = False, Patience()
        elif waiting.due():
            log.warning(
                "no link to %s after %.0f s; still trying. %s",
                upward,
                waiting.waited_s(),
                NO_LINK_ADVICE,
            )
