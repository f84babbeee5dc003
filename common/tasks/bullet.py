"""pybullet, imported once without the build-time banner its C extension writes to stderr.

Every module of the project imports pybullet from here (``from ...bullet import p``), so that
the first import, wherever it happens (a worker, replay, a bad-input path), is the quiet one
and an error a user sees is exactly one line.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType


def _import_quietly() -> ModuleType:
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_quietly()
