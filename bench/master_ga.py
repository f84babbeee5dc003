"""The master's search cost per job, without the wire: ask and tell timed around a serial loop.

The dispatch bench (bench/dispatch.py) measures the master end to end; this one isolates the
part that grows with the population and the front: the search's ``ask`` and ``tell``. The
trivial task (bench/trivial.py) keeps nearly the whole population on its front, the worst
case; evaluation happens in this process and is not counted.

    python bench/master_ga.py                         # population 200, 6000 jobs, 3 repeats
    python bench/master_ga.py --population 50 200 800
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))  # the trivial task

from evo_iupg.common.core.evaluator import evaluate  # noqa: E402
from evo_iupg.master.run import build, resolve_spec  # noqa: E402


def per_job_us(population: int, jobs: int, stopping: str) -> dict[str, float]:
    """Mean microseconds of ask and of tell per job over one serial run."""
    sets = {
        "budget.evaluations": str(jobs),
        "budget.cpu_s": "0",
        "steps_per_env": "1",
        "population": str(population),
    }
    spec = resolve_spec("trivial:TrivialTask", "tiny", stopping, None, sets, seed=1)
    task, search = build(spec)
    ask_s = tell_s = 0.0
    fronts = []
    shrinks = children = 0  # children that overwrote a front member: no dominated slot left
    while not search.done:
        t0 = time.perf_counter()
        job = search.ask()
        t1 = time.perf_counter()
        assert job is not None, "a serial run always has a job"
        result = evaluate(task, job, spec.seed, spec.stopping)
        t2 = time.perf_counter()
        search.tell(result)
        events = search.drain_events()  # the serial driver writes them; here they are counted
        t3 = time.perf_counter()
        shrinks += sum(e["type"] == "front_shrink" for e in events)
        children += job.kind == "child"
        ask_s += t1 - t0
        tell_s += t3 - t2
        fronts.append(len(search.front))
    n = search.counters.evaluations
    return {
        "ask_us": 1e6 * ask_s / n,
        "tell_us": 1e6 * tell_s / n,
        "mean_front": statistics.fmean(fronts),
        "over_front": f"{shrinks} of {children}",
        "history": search.front_history_sha256[:12],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population", type=int, nargs="+", default=[200])
    ap.add_argument("--jobs", type=int, default=6000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--stopping", default="both")
    a = ap.parse_args()
    print(
        "| population | mean front | children overwriting a front member | ask us/job | "
        "tell us/job | front history |"
    )
    print("|---|---|---|---|---|---|")
    for pop in a.population:
        runs = [per_job_us(pop, a.jobs, a.stopping) for _ in range(a.repeats)]
        asks = sorted(r["ask_us"] for r in runs)
        tells = sorted(r["tell_us"] for r in runs)
        print(
            f"| {pop} | {runs[0]['mean_front']:.0f} | {runs[0]['over_front']} | "
            f"{asks[0]:.0f}-{asks[-1]:.0f} | "
            f"{tells[0]:.0f}-{tells[-1]:.0f} | {runs[0]['history']} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
