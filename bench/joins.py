"""Master memory against worker joins: does the resident size level off?

A real master (this process, the trivial task of bench/trivial.py) serves one client process in
which real :class:`~evo_iupg.worker.service.Worker` objects join one after another: each opens
its own Zenoh session, fetches the task, evaluates ``--jobs-per-join`` jobs and closes (its
liveliness token goes, so the master sees it leave). The master's VmRSS is sampled against the
number of workers it has seen. Without the per-process start-up of ``evo-worker`` this reaches
hundreds of joins in a minute or two, which the soak (one join per kill) cannot.

    python bench/joins.py --joins 600
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from evo_iupg.common.transport.session import Keys, session_config
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.run import resolve_spec
from evo_iupg.master.service import MasterService

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))  # the trivial task

CLIENT = """
import sys
from evo_iupg.common.transport.session import Keys, session_config
from evo_iupg.worker.service import Worker
run_id, endpoint, joins, per_join = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
config = session_config("client", [], [endpoint])
for i in range(joins):
    with Worker(Keys(run_id), config, worker_id=f"j{i}", max_batch=per_join) as w:
        w.run(max_jobs=per_join)
with Worker(Keys(run_id), config, worker_id="last") as w:  # whatever is left, to the end
    w.run()
"""


def rss_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--joins", type=int, default=600)
    ap.add_argument("--jobs-per-join", type=int, default=3)
    ap.add_argument("--every", type=int, default=50, help="print a row every N joins")
    a = ap.parse_args()
    if a.joins < 1 or a.jobs_per_join < 1 or a.every < 1:
        sys.exit("bench/joins.py: --joins, --jobs-per-join and --every must be at least 1")
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    sets = {"budget.evaluations": str(a.joins * a.jobs_per_join), "steps_per_env": "1"}
    spec = resolve_spec("trivial:TrivialTask", "tiny", "none", None, sets, seed=1)
    samples: list[tuple[int, int, float]] = []  # (workers seen, VmRSS kB, t)
    with TemporaryDirectory() as tmp:
        master = MasterService(
            spec,
            Path(tmp) / "run",
            Keys("joins"),
            session_config("peer", [endpoint], []),
            show_progress=False,
        )
        stop = threading.Event()

        def sample() -> None:
            t0 = time.perf_counter()
            while not stop.wait(0.2):
                samples.append(
                    (len(master.dispatcher.roster.seen), rss_kb(), time.perf_counter() - t0)
                )

        sampler = threading.Thread(target=sample, daemon=True)
        env = {**os.environ, "PYTHONPATH": str(BENCH)}
        args = ["joins", endpoint, str(a.joins), str(a.jobs_per_join)]
        client = subprocess.Popen([sys.executable, "-c", CLIENT, *args], env=env)
        sampler.start()
        try:
            summary = master.run()
        finally:
            stop.set()
            master.close()
            client.wait(timeout=60)
    print(
        f"{summary['evaluations']} evaluations, {len(master.dispatcher.roster.seen)} workers seen"
    )
    print("| workers joined | master VmRSS (MB) | change since 50 joins (kB) | t (s) |")
    print("|---|---|---|---|")
    base = next((kb for seen, kb, _ in samples if seen >= min(50, a.joins)), samples[0][1])
    mark = 0
    for seen, kb, t in samples:
        if seen >= mark:
            print(f"| {seen} | {kb / 1024:.1f} | {kb - base:+d} | {t:.0f} |")
            mark = (seen // a.every + 1) * a.every


if __name__ == "__main__":
    main()
