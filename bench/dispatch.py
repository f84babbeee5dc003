"""Dispatch benchmark: master job throughput and worker utilisation over Zenoh on loopback.

1. Trivial jobs (bench/trivial.py, 1 step per evaluation, no shaping): end-to-end jobs/s
   through a real master (this process) and real ``evo-worker`` processes.
2. Quadruped jobs with 1 and 2 workers: genomes/s, and each worker's utilisation = time spent
   evaluating / time between its first job and its last result.

    python bench/dispatch.py        # prints the table of docs/performance.md
    python bench/dispatch.py --scale 2 8 16 32 64    # throughput against the number of workers
    python bench/dispatch.py --scale 2 --kinds trivial --stopping both --split
        # ... where the master's main thread spends its CPU per job, and each worker's CPU
        # per job after its start-up
    python bench/dispatch.py --scale 2 --kinds narrow --stopping both --split
        # ... the same with a small front (the trivial task's is nearly its whole population)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

from evo_iupg.common.transport.session import Keys, session_config
from evo_iupg.master.embedded import free_loopback_port, worker_command
from evo_iupg.master.run import resolve_spec
from evo_iupg.master.rundir import read_events
from evo_iupg.master.service import MasterService

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))  # the trivial task
WORKER_LINE = re.compile(r"(\d+) jobs, busy ([\d.]+) s of ([\d.]+) s between")
WAIT_LINE = re.compile(r"waited for a job p50 ([\d.]+) ms p99 ([\d.]+) ms")
CPU_LINE = re.compile(r"CPU ([\d.]+) s \(([\d.]+) s before its first job\)")


@contextlib.contextmanager
def cpu_of(cls: type, names: tuple[str, ...]) -> Iterator[dict[str, float]]:
    """Sum the calling thread's CPU seconds inside each of ``cls``'s methods ``names`` while
    the block runs (the methods are restored after it)."""
    spent = dict.fromkeys(names, 0.0)
    originals = {name: getattr(cls, name) for name in names}

    def timed(name: str, method: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return method(*args, **kwargs)
            finally:
                spent[name] += time.thread_time() - t0

        return wrapper

    for name, method in originals.items():
        setattr(cls, name, timed(name, method))
    try:
        yield spent
    finally:
        for name, method in originals.items():
            setattr(cls, name, method)


def run(
    task: str,
    preset: str,
    sets: dict[str, str],
    workers: int,
    run_id: str,
    extra: list[str],
    stopping: str = "none",
    split: bool = False,
) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    spec = resolve_spec(task, preset, stopping, None, sets, seed=1)
    env = {**os.environ, "PYTHONPATH": str(BENCH)}
    with TemporaryDirectory() as tmp:
        master = MasterService(
            spec,
            Path(tmp) / "run",
            Keys(run_id),
            session_config("peer", [endpoint], []),
            show_progress=False,
        )
        procs = [
            subprocess.Popen(
                worker_command(run_id, endpoint, i) + extra,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                env=env,
                text=True,
            )
            for i in range(workers)
        ]
        cpu0, wall0 = time.process_time(), time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)  # workers of earlier rows
        children_cpu0 = before.ru_utime + before.ru_stime
        search_cls = type(master.search)
        main0 = time.thread_time()  # the master's loop runs in this thread
        try:
            with cpu_of(search_cls, ("ask", "tell") if split else ()) as spent:
                summary = master.run()
        finally:
            master.close()
        main_cpu_s = time.thread_time() - main0
        master_cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
        outs = [p.communicate(timeout=120)[0] for p in procs]
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        workers_cpu_s = after.ru_utime + after.ru_stime - children_cpu0
        evals = [e for e in read_events(Path(tmp) / "run") if e["type"] == "evaluation"]
    span = evals[-1]["master_wall_s"] - evals[0]["master_wall_s"]
    # many workers take a while to start on two cores: the steady rate is the one after
    # every worker has delivered its first result
    first_of = {}
    for e in evals:
        first_of.setdefault(e["worker"], e["master_wall_s"])
    all_in = max(first_of.values())
    steady = [e for e in evals if e["master_wall_s"] >= all_in]
    steady_span = steady[-1]["master_wall_s"] - all_in if len(steady) > 1 else 0.0
    stats, waits, cpus = [], [], []
    for out in outs:
        c = CPU_LINE.search(out)
        if c:
            cpus.append((float(c[1]), float(c[2])))
        m = WORKER_LINE.search(out)
        if m:
            stats.append({"jobs": int(m[1]), "busy_s": float(m[2]), "active_s": float(m[3])})
        w = WAIT_LINE.search(out)
        if w:
            waits.append((float(w[1]), float(w[2])))
    return {
        "workers": workers,
        "workers_with_results": len(first_of),
        "evaluations": summary["evaluations"],
        "jobs_per_s": (len(evals) - 1) / span,
        "steady_jobs_per_s": (len(steady) - 1) / steady_span if steady_span > 0 else None,
        "steady_evaluations": len(steady),
        "master_cpu_share": master_cpu_s / wall_s,
        "master_cpu_ms_per_job": 1e3 * master_cpu_s / max(1, summary["evaluations"]),
        # the workers' CPU includes their start-up (imports, session), which 64 of them pay
        "workers_cpu_ms_per_job": 1e3 * workers_cpu_s / max(1, summary["evaluations"]),
        # ... and without it: each worker's CPU from its first job on
        "workers_cpu_ms_per_job_after_start": 1e3
        * sum(total - before for total, before in cpus)
        / max(1, summary["evaluations"]),
        "worker_start_cpu_s": [before for _, before in cpus],
        "cores_busy": (master_cpu_s + workers_cpu_s) / wall_s,
        "peak_jobs_out": summary.get("peak_jobs_out"),
        "wait_p50_ms": sorted(p50 for p50, _ in waits)[len(waits) // 2] if waits else None,
        "wait_p99_ms": max((p99 for _, p99 in waits), default=None),
        "utilisation": [s["busy_s"] / s["active_s"] for s in stats if s["active_s"] > 0],
        "worker_jobs": [s["jobs"] for s in stats],
        # the master's main thread per job: the search's ask and tell, and the rest (the
        # wire, the event log, the loop); its other threads are the transport's
        "main_thread_us_per_job": {
            **{name: 1e6 * s / summary["evaluations"] for name, s in spent.items()},
            "all": 1e6 * main_cpu_s / summary["evaluations"],
        },
    }


def scale(
    counts: list[int],
    extra: list[str],
    trivial_jobs: int,
    symreg_generations: int,
    stopping: str,
    kinds: list[str],
    split: bool = False,
) -> None:
    """Throughput against the number of workers, trivial jobs and symreg ``tiny`` jobs."""
    trivial_sets = {"budget.evaluations": str(trivial_jobs), "steps_per_env": "1"}
    symreg_sets = {"generations": str(symreg_generations)}  # population 40, as the preset
    print(
        "| jobs | workers | jobs/s, all workers in | jobs/s, whole run | master CPU share | "
        "master CPU ms/job | workers' CPU ms/job | cores busy | most jobs out | "
        "wait p50 / worst p99 (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for kind, task, sets in (
        ("trivial (pop 200)", "trivial:TrivialTask", trivial_sets),
        ("narrow (trivial, small front, pop 200)", "trivial:NarrowTrivialTask", trivial_sets),
        ("symreg tiny (pop 40)", "symreg", symreg_sets),
    ):
        if kind.split()[0] not in kinds:
            continue
        for n in counts:
            r = run(task, "tiny", sets, n, f"bs{n}", extra, stopping, split)
            steady = r["steady_jobs_per_s"]
            print(
                f"| {kind} | {n} | {steady:.0f} | {r['jobs_per_s']:.0f} | "
                f"{100 * r['master_cpu_share']:.0f} % | {r['master_cpu_ms_per_job']:.3f} | "
                f"{r['workers_cpu_ms_per_job']:.2f} | {r['cores_busy']:.2f} | "
                f"{r['peak_jobs_out']} | {r['wait_p50_ms']:.2f} / {r['wait_p99_ms']:.1f} |"
                if steady
                else f"| {kind} | {n} | (workers still starting at the end) | "
                f"{r['jobs_per_s']:.0f} | | | | | | |",
                flush=True,
            )
            if split:
                us = r["main_thread_us_per_job"]
                rest = us["all"] - us["ask"] - us["tell"]
                print(
                    f"  master main thread per job: {us['all']:.0f} us = ask {us['ask']:.0f} + "
                    f"tell {us['tell']:.0f} + the rest {rest:.0f} (wire, event log, loop)",
                    flush=True,
                )
                starts = r["worker_start_cpu_s"]
                print(
                    f"  workers per job after their start-up: "
                    f"{1e3 * r['workers_cpu_ms_per_job_after_start']:.0f} us of CPU; start-up "
                    f"{min(starts, default=0):.2f}-{max(starts, default=0):.2f} s each",
                    flush=True,
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trivial-jobs", type=int, default=6000)
    ap.add_argument("--quadruped-jobs", type=int, default=60)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--max-batch", type=int, default=None, help="the workers' --max-batch")
    ap.add_argument(
        "--scale", type=int, nargs="+", metavar="N", help="instead: throughput with N workers"
    )
    ap.add_argument("--symreg-generations", type=int, default=60)
    ap.add_argument(
        "--stopping",
        default="none",
        help="the runs' stopping (default none: every job also replays every order)",
    )
    ap.add_argument(
        "--kinds", nargs="+", default=["trivial", "symreg"],
        choices=["trivial", "narrow", "symreg"],
        help="with --scale: which jobs (narrow: the trivial task with a small front)",
    )  # fmt: skip
    ap.add_argument(
        "--split", action="store_true",
        help="with --scale: also the master's main-thread CPU per job in ask, tell, the rest",
    )  # fmt: skip
    a = ap.parse_args()
    extra = [] if a.max_batch is None else ["--max-batch", str(a.max_batch)]
    if a.scale:
        scale(a.scale, extra, a.trivial_jobs, a.symreg_generations, a.stopping, a.kinds, a.split)
        return
    trivial_sets = {
        "budget.evaluations": str(a.trivial_jobs),
        "steps_per_env": "1",
        "population": "200",
    }
    quad_sets = {
        "budget.evaluations": str(a.quadruped_jobs),
        "steps_per_env": "1000",
        "population": "40",
        "thresholds": "0.9,0.9,0.9",
    }
    results = {"trivial": {}, "quadruped": {}}
    for n in (1, 2):
        t0 = time.perf_counter()
        results["trivial"][n] = run(
            "trivial:TrivialTask", "tiny", trivial_sets, n, f"bt{n}", extra, a.stopping
        )
        results["trivial"][n]["wall_s"] = time.perf_counter() - t0
    for n in (1, 2):
        results["quadruped"][n] = run(
            "quadruped", "tiny", quad_sets, n, f"bq{n}", extra, a.stopping
        )
    if a.json:
        print(json.dumps(results, indent=2))
        return
    print("| jobs | workers | jobs/s (end to end) | worker utilisation |")
    print("|---|---|---|---|")
    for kind in ("trivial", "quadruped"):
        for n, r in results[kind].items():
            util = ", ".join(f"{100 * u:.1f} %" for u in r["utilisation"])
            print(f"| {kind} | {n} | {r['jobs_per_s']:.1f} | {util} |")
    q1, q2 = results["quadruped"][1]["jobs_per_s"], results["quadruped"][2]["jobs_per_s"]
    print(f"\nquadruped genomes/s scaling 1 -> 2 workers: {q2 / q1:.2f}x")


if __name__ == "__main__":
    main()
