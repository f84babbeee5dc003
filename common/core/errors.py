"""Errors reported in one line: the user gave us something wrong (exit code 2), or a run cannot
go on (exit code 1)."""

from __future__ import annotations

import os

DEBUG_ENV = "EVO_DEBUG"  # set to 1 for tracebacks instead of one-line errors


def debugging() -> bool:
    """Whether the user asked for tracebacks (``EVO_DEBUG=1``)."""
    return bool(os.environ.get(DEBUG_ENV))


class BadInput(ValueError):
    """Invalid configuration, flag, task name or file. The message is the whole report."""


class RunFailed(RuntimeError):
    """A run that cannot go on: no worker can run its task, or a job fails on every attempt.
    The checkpoint and summary are written; the message is the whole report (exit code 1)."""


class ForcedStop(KeyboardInterrupt):
    """A second Ctrl-C or SIGTERM while the first waits for the step to end (an episode that
    never returns): the run stops at once, writing no checkpoint of a state torn mid-step; the
    last one written is kept."""


def one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception on one line: how a task's failure is reported, by a
    worker to its master and by the serial driver."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split()) or 'no message'}"
