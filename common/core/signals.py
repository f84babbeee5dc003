"""The signals that ask a command to stop cleanly, in one place for every command."""

from __future__ import annotations

import signal


def stop_signals() -> tuple[signal.Signals, ...]:
    """Ctrl-C; SIGTERM (docker stop, systemd, the end of a batch job); and SIGHUP (the
    terminal went away: a dropped ssh session) unless this process ignores it, as under
    ``nohup``, whose whole point is that a hang-up must not stop the process."""
    hang_up = () if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN else (signal.SIGHUP,)
    return (signal.SIGINT, signal.SIGTERM, *hang_up)
