"""The evaluator's CPU per evaluation, on the very jobs of a run.

Runs a search serially to collect ``--jobs`` jobs (after the first ``--skip``, e.g. a
population's initial evaluations), then evaluates those same jobs again ``--repeats`` times
and prints the minimum and the median CPU microseconds per evaluation. Every job is evaluated
as in the run (its bar, its stopping); nothing is told back, so the repeats are alike.

To compare two trees, run this file with each tree's interpreter, alternating:

    python bench/evaluate_cost.py symreg --preset paper --skip 2000    # generation 1's children
    python bench/evaluate_cost.py symreg --preset paper --skip 2000 --set points=99  # its end
    python bench/evaluate_cost.py symreg --preset small --skip 300
    python bench/evaluate_cost.py trivial:TrivialTask --preset tiny     # bench/ on the path
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))  # trivial:TrivialTask

from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job
from evo_iupg.master.run import build, resolve_spec


def collect_jobs(
    task_name: str, preset: str, stopping: str, sets: dict[str, str], skip: int, n: int, seed: int
):
    """The run's jobs number ``skip`` to ``skip + n``, each told back as the run would."""
    spec = resolve_spec(task_name, preset, stopping, None, {"budget.cpu_s": "0", **sets}, seed)
    task, search = build(spec)
    jobs: list[Job] = []
    seen = 0
    while not search.done and len(jobs) < n:
        job = search.ask()
        if job is None:  # a serial run always has its next job
            break
        search.tell(evaluate(task, job, spec.seed, spec.stopping))
        seen += 1
        if seen > skip:
            jobs.append(job)
    return spec, task, jobs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task")
    ap.add_argument("--preset", default="small")
    ap.add_argument("--stopping", default="both")
    ap.add_argument("--skip", type=int, default=0, help="jobs of the run to pass over first")
    ap.add_argument("--jobs", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], help="key=value, as evo run's")
    a = ap.parse_args()
    sets = dict(kv.split("=", 1) for kv in a.set)
    spec, task, jobs = collect_jobs(a.task, a.preset, a.stopping, sets, a.skip, a.jobs, a.seed)
    if not jobs:
        sys.exit(f"{a.task}: the run ended before job {a.skip + 1}")
    per_job = []
    for _ in range(a.repeats):
        t0 = time.thread_time()
        for job in jobs:
            evaluate(task, job, spec.seed, spec.stopping)
        per_job.append(1e6 * (time.thread_time() - t0) / len(jobs))
    envs = statistics.mean(len(job.training_set) for job in jobs)
    print(
        json.dumps(
            {
                "task": a.task,
                "preset": a.preset,
                "jobs": len(jobs),
                "mean_training_set": round(envs, 1),
                "us_per_evaluation_min": round(min(per_job), 1),
                "us_per_evaluation_median": round(statistics.median(per_job), 1),
            }
        )
    )


if __name__ == "__main__":
    main()
