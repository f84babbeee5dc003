"""The CPU share of order accounting in symreg runs without stopping.

Runs symreg (population 100, 30 -> 50 points, vectors of 1000) with ``--stopping none``, so
every child job carries all environment orders, and times ``costs_by_order`` (the exact
counterfactual replay of every order, hindsight and the floor) against the rest of the
evaluator's CPU. Run it in two trees side by side to compare them on the same machine load:

    python bench/order_overhead.py --seeds 1 2 3
"""

from __future__ import annotations

import argparse
import time

import evo_iupg.common.core.evaluator as evaluator
from evo_iupg.master.run import build, resolve_spec


def accounting_share(seed: int) -> tuple[float, float]:
    """(CPU seconds inside costs_by_order, CPU seconds of the evaluator in all) for one run."""
    spent = 0.0
    inner = evaluator.costs_by_order

    def timed(*args, **kwargs):
        nonlocal spent
        t0 = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            spent += time.process_time() - t0

    evaluator.costs_by_order = timed
    try:
        sets = {"population": "100", "points": "30", "generations": "20", "vector_length": "1000"}
        spec = resolve_spec("symreg", "small", "none", None, sets, seed)
        task, search = build(spec)
        total = 0.0
        while not search.done:
            result = evaluator.evaluate(task, search.ask(), spec.seed, spec.stopping)
            total += result.cpu_s
            search.tell(result)
    finally:
        evaluator.costs_by_order = inner
    return spent, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    for seed in ap.parse_args().seeds:
        spent, total = accounting_share(seed)
        print(
            f"seed {seed}: accounting {spent:.2f} s of {total:.2f} s evaluator CPU = "
            f"+{100 * spent / (total - spent):.1f} %",
            flush=True,
        )


if __name__ == "__main__":
    main()
