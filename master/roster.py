"""The workers of a distributed run: who is there, who said it is leaving, who cannot build the
task, who is gone. Pure bookkeeping: the caller gives the time (a fake clock in the tests).

A run fails on its workers (:meth:`Roster.none_can_run`) once, for a grace on end, no worker
that can build the task was there while one that cannot has said so lately (or is still
there). The grace lets the able workers of a fresh start join; "lately" keeps a report of long
ago from failing a run whose workers are all away for a moment.
"""

from __future__ import annotations

UNABLE_GRACE_S = 5.0  # no able worker this long, after one said it cannot: the run fails,
UNABLE_LATELY_S = 60.0  # if one said so this recently


class Roster:
    def __init__(self, before: set[str] | None = None) -> None:
        self.seen: set[str] = set()  # every worker that ever joined this master
        self.before: set[str] = set(before or ())  # ... and those of the masters before a resume
        self.gone: set[str] = set()  # workers whose liveliness token went away
        self.leaving: set[str] = set()  # workers that said they were stopped, not yet gone
        #: worker -> why it cannot build the task, and when it said so
        self.unable: dict[str, tuple[str, float]] = {}
        self._unable_since: float | None = None  # see none_can_run

    @property
    def alive(self) -> set[str]:
        return self.seen - self.gone

    def everyone(self) -> set[str]:
        """Every worker of the run so far, this master's and its predecessors'."""
        return self.seen | self.before

    def join(self, worker: str) -> None:
        """``worker``'s token appeared: a worker restarted under its id (mended?) is asked
        again whether it can build the task."""
        self.seen.add(worker)
        self.gone.discard(worker)
        self.leaving.discard(worker)
        self.unable.pop(worker, None)

    def say_leaving(self, worker: str) -> bool:
        """``worker`` said it was stopped; False when it is gone already (its token went
        before its word came: no ack reached it)."""
        if worker in self.gone:
            return False
        self.leaving.add(worker)
        return True

    def lose(self, worker: str) -> bool:
        """``worker``'s token went; whether it had said it was stopped."""
        self.gone.add(worker)
        stopped = worker in self.leaving
        self.leaving.discard(worker)
        return stopped

    def refuses(self, worker: str) -> bool:
        """No jobs for ``worker``: it is gone, or on its way out."""
        return worker in self.gone or worker in self.leaving

    def say_unable(self, worker: str, error: str, now: float) -> None:
        self.unable[worker] = (error, now)

    def none_can_run(self, now: float, grace_s: float = UNABLE_GRACE_S) -> tuple[str, str] | None:
        """(worker, its error) once no worker that can build the task has been there for
        ``grace_s`` while that one said lately that it cannot; else None."""
        if not self.unable:
            return None
        alive = self.alive
        lately = [
            w for w, (_, when) in self.unable.items() if w in alive or now - when < UNABLE_LATELY_S
        ]
        if alive - self.unable.keys() or not lately:
            self._unable_since = None
            return None
        if self._unable_since is None:
            self._unable_since = now
        if now - self._unable_since < grace_s:
            return None
        return lately[-1], self.unable[lately[-1]][0]
