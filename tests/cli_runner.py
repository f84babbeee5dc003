"""The commands as a user calls them: the console scripts next to this interpreter."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

_FALLBACK = {
    "evo": [sys.executable, "-m", "evo_iupg.master.cli"],
    "evo-master": [
        sys.executable,
        "-c",
        "import sys; from evo_iupg.master.cli import master_main; sys.exit(master_main())",
    ],
    "evo-worker": [sys.executable, "-m", "evo_iupg.master.cli", "worker"],
    "evo-router": [sys.executable, "-m", "evo_iupg.master.cli", "router"],
}


def command(name: str) -> list[str]:
    script = Path(sys.executable).with_name(name)
    return [str(script)] if script.exists() else list(_FALLBACK[name])


def evo(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*command("evo"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        check=False,
    )


def evo_all(*commands: Sequence[str], timeout: float = 300) -> list[subprocess.CompletedProcess]:
    """Independent ``evo`` commands (a run with and one without stopping, say) run side by side,
    one per core: each is a serial process, so the pair takes about as long as one."""
    with ThreadPoolExecutor(max_workers=min(len(commands), os.cpu_count() or 1)) as pool:
        return list(pool.map(lambda args: evo(*args, timeout=timeout), commands))


def wait_for(predicate, timeout: float, what: str) -> None:
    """Poll ``predicate`` every 50 ms, at most ``timeout`` seconds (process tests)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")
