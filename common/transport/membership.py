"""Which workers are alive, from their liveliness tokens, and how a worker claims its id.

Each worker process declares ``<prefix>/workers/<id>/<claim>`` with a claim of its own (see
:class:`~evo_iupg.common.transport.session.WorkerKeys`). Two processes started with one id
therefore hold two keys, which a liveliness get counts apart; under one shared key Zenoh
answers once however many hold it, and the second process could not be told from the first.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.transport.session import Keys

log = logging.getLogger("evo.worker")

#: how long a twin that saw another holder of its id waits before it tries again (s)
RETRY_PAUSE_S = (0.1, 0.6)


def new_claim() -> str:
    """A claim no other process holds: what tells two processes of one worker id apart."""
    return uuid.uuid4().hex[:16]


def token_owner(key: str) -> tuple[str, str]:
    """The worker id and the claim of a token key ``.../workers/<id>/<claim>``."""
    _, worker_id, claim = key.rsplit("/", 2)
    return worker_id, claim


class Members:
    """The worker ids that hold a liveliness token, each held by its oldest live claim.

    ``notify(kind, worker_id)`` hears "joined" when an id gains a holder and "gone" when its
    holder's token goes, then "joined" again if a later claim of the id is still there: a
    replacement started before the old worker stopped takes the id over, and the old one's
    jobs go out again. A twin refused after declaring (see :func:`claim_worker_id`) is never
    the holder while the holder lives, so it costs the holder nothing. ``notify`` is called
    under the lock, so what it is told is in the order the tokens came and went. Thread-safe:
    liveliness callbacks run on Zenoh's threads."""

    def __init__(self, notify: Callable[[str, str], None] | None = None) -> None:
        self._claims: dict[str, list[str]] = {}  # worker id -> its live claims, oldest first
        self._notify = notify if notify is not None else (lambda kind, worker_id: None)
        self._lock = threading.Lock()

    def update(self, key: str, alive: bool) -> None:
        """Count a token put (``alive``) or deleted, and tell what that changed."""
        worker_id, claim = token_owner(key)
        with self._lock:
            claims = self._claims.setdefault(worker_id, [])
            holder = claims[0] if claims else None
            if alive and claim not in claims:
                claims.append(claim)
            elif not alive and claim in claims:
                claims.remove(claim)
            now = claims[0] if claims else None
            if not claims:
                del self._claims[worker_id]
            if now != holder:
                if holder is not None:
                    self._notify("gone", worker_id)
                if now is not None:
                    self._notify("joined", worker_id)

    def __len__(self) -> int:
        with self._lock:
            return len(self._claims)


def claim_worker_id(session: zenoh.Session, keys: Keys, worker_id: str, wait_s: float) -> Any:
    """This process's liveliness token under ``worker_id``; BadInput if another live process
    still holds the id after ``wait_s`` (one that has just died holds it until its link lease
    runs out).

    The token is declared first and then looked for. Of two processes racing for one id, the
    one whose query reaches the router they share later sees the other's token, so at most one
    finds itself alone. Each that sees another withdraws and tries again after a pause drawn
    from its own claim, so of two twins started together one keeps the id and one is refused.
    """
    claim = new_claim()
    rng = np.random.default_rng(int(claim, 16))
    key = keys.worker(worker_id, claim)
    deadline = time.monotonic() + wait_s
    # seen held once: perhaps a twin started at the same moment, which also withdraws; seen
    # held again after the pause: the id is someone else's, and this process says so at once
    seen = 0
    while True:
        token = session.liveliness().declare_token(key)
        try:
            replies = session.liveliness().get(keys.worker_claims(worker_id), timeout=1.0)
            others = [r for r in replies if r.ok is not None and str(r.ok.key_expr) != key]
        except BaseException:
            token.undeclare()
            raise
        if not others:
            return token
        token.undeclare()
        seen += 1
        if seen == 2 and time.monotonic() < deadline:
            log.warning(
                "worker id %r is in use by another worker of run %r: waiting up to %.0f s for "
                "it to go, then leaving (give each worker its own --id)",
                worker_id,
                keys.run_id,
                wait_s,
            )
        if time.monotonic() >= deadline:
            raise BadInput(
                f"worker id {worker_id!r} is in use by another worker of run "
                f"{keys.run_id!r}: give each worker its own --id (a worker of that id that has "
                "just died holds it until its link lease runs out)"
            )
        time.sleep(float(rng.uniform(*RETRY_PAUSE_S)))
