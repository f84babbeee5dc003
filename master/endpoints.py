"""The Zenoh side of a distributed run's master: the keys it serves on a session.

Callbacks run on Zenoh's threads, so they only put what arrives (job requests, results,
heartbeats, failure reports, workers joining and leaving) into the master's inbox, whose one
thread owns all state; the two that need no state are answered at once: the run's config, and
the ack of a failure report (the worker may be about to exit).
"""

from __future__ import annotations

import queue
from typing import Any

import zenoh
from evo_iupg.common.transport.membership import Members
from evo_iupg.common.transport.session import Keys


class RunEndpoints:
    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        inbox: queue.SimpleQueue[tuple[str, Any]],
        config_reply: bytes,
        ack: bytes,
    ) -> None:
        self.inbox = inbox
        self._config_reply, self._ack = config_reply, ack
        # the worker ids that hold a liveliness token: "joined" and "gone" into the inbox
        self.members = Members(lambda kind, worker: inbox.put((kind, worker)))
        s, k = session, keys
        self._entities = [
            s.declare_queryable(k.next, lambda q: inbox.put(("query", q))),
            s.declare_queryable(k.config, self._on_config),
            s.declare_queryable(k.failure, self._on_failure_query),
            s.declare_subscriber(
                k.result, lambda smp: inbox.put(("result", smp.payload.to_bytes()))
            ),
            s.declare_subscriber(
                k.heartbeat, lambda smp: inbox.put(("heartbeat", smp.payload.to_bytes()))
            ),
            s.liveliness().declare_subscriber(k.workers, self._on_liveliness, history=True),
        ]
        # fronts may be dropped under congestion: only the newest matters, and a missed one
        # is only more lenient; never let a slow subscriber block the master
        self._front_pub = s.declare_publisher(
            k.front, congestion_control=zenoh.CongestionControl.DROP
        )

    def publish_front(self, data: bytes) -> None:
        self._front_pub.put(data)

    def undeclare(self) -> None:
        """Take this run's keys off a session that goes on serving other runs, and finish the
        job requests still in the inbox unanswered: the asker's get ends at once."""
        for entity in [*self._entities, self._front_pub]:
            entity.undeclare()
        while True:
            try:
                kind, data = self.inbox.get_nowait()
            except queue.Empty:
                return
            if kind == "query":
                data.drop()

    def _on_config(self, query: zenoh.Query) -> None:
        # answered at once from the callback thread: immutable bytes, no shared state
        with query:
            query.reply(query.key_expr, self._config_reply)

    def _on_failure_query(self, query: zenoh.Query) -> None:
        # acknowledged at once (the worker may be about to exit); judged in the loop
        payload = query.payload
        self.inbox.put(("failure", b"" if payload is None else payload.to_bytes()))
        with query:
            query.reply(query.key_expr, self._ack)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        self.members.update(str(sample.key_expr), sample.kind != zenoh.SampleKind.DELETE)
