"""Fig. 7 of Bongard (2011) at the paper's own scale, as a resumable campaign.

Runs the symreg ``paper`` preset (population 2000, 50 -> 99 points, vectors of 1000) for every
(target depth, seed) pair with ``--stopping none`` and ``--stopping both``, serially in-process,
one run per process. Each finished run writes one compact cost table
``<out>/d<depth>-s<seed>-<mode>.json`` (cumulative point evaluations and CPU seconds after every
generation, best error, the front history hash). Re-running the same command skips finished runs,
so an interrupted campaign loses at most the runs in flight.

    python bench/symreg_paper.py --depths 7 --seeds 1 2 3 4 5 6 7 8 --jobs 1
    python bench/symreg_paper.py --depths 4 5 6 --seeds 1 2 3 --jobs 1
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

DEFAULT_OUT = Path("docs/data/symreg_paper")


def run_path(out: Path, depth: int, seed: int, mode: str) -> Path:
    return out / f"d{depth}-s{seed}-{mode}.json"


def one_run(args: tuple[Path, int, int, str]) -> str:
    from evo_iupg.common.core.evaluator import evaluate
    from evo_iupg.master.run import build, resolve_spec

    out, depth, seed, mode = args
    sets = {"target_depth": str(depth)}
    spec = resolve_spec("symreg", "paper", mode, None, sets, seed)
    task, search = build(spec)
    start = time.time()
    while not search.done:
        search.tell(evaluate(task, search.ask(), spec.seed, spec.stopping))
    gens = [e for e in search.milestones if "generation" in e]
    table = {
        "task": "symreg",
        "preset": "paper",
        "target_depth": depth,
        "seed": seed,
        "stopping": mode,
        "config": spec.config,
        "generation": [e["generation"] for e in gens],
        "steps": [e["steps"] for e in gens],
        "cpu_s": [round(e["cpu_s"], 3) for e in gens],
        "best_error": [e["best_error"] for e in gens],
        "front_history_sha256": search.front_history_sha256,
        "wall_s": round(time.time() - start, 1),
    }
    path = run_path(out, depth, seed, mode)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(table, indent=None) + "\n")
    os.replace(tmp, path)
    return f"{path.name}: {table['steps'][-1]} point evaluations, {table['wall_s']} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depths", type=int, nargs="+", default=[7])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 9)))
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (one per core)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    work = [
        (a.out, d, s, m)
        for d in a.depths
        for s in a.seeds
        for m in ("none", "both")
        if not run_path(a.out, d, s, m).exists()
    ]
    print(f"{len(work)} runs to do in {a.out}", flush=True)
    with ProcessPoolExecutor(a.jobs) as pool:
        for line in pool.map(one_run, work):
            print(line, flush=True)


if __name__ == "__main__":
    main()
