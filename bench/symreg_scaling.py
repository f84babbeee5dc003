"""Fig. 7 of Bongard (2011) at laptop size: symbolic regression cost with and without stopping.

For each seed, runs deterministic crowding with ``--stopping none`` and ``--stopping both``
(serially, in-process, one process per run) and records after every generation the cumulative
point evaluations (steps) and CPU seconds. Fits linear and quadratic models of cumulative cost
against generation and prints a markdown table with coefficients and r^2; writes the figure and
the raw data next to ``--out``.

    python bench/symreg_scaling.py --seeds 1 2 3 --out docs/figures/symreg_scaling
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.master.analysis.stats import fit
from evo_iupg.master.run import build, resolve_spec


def one_run(args: tuple[int, str, dict[str, str]]) -> dict:
    seed, mode, sets = args
    spec = resolve_spec("symreg", "small", mode, None, sets, seed)
    task, search = build(spec)
    while not search.done:
        search.tell(evaluate(task, search.ask(), spec.seed, spec.stopping))
    gens = [e for e in search.milestones if "generation" in e]
    return {
        "seed": seed,
        "mode": mode,
        "generation": [e["generation"] for e in gens],
        "steps": [e["steps"] for e in gens],
        "cpu_s": [e["cpu_s"] for e in gens],
        "best_error": [e["best_error"] for e in gens],
        "history": search.front_history_sha256,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--points", type=int, default=50)
    ap.add_argument("--generations", type=int, default=50)
    ap.add_argument("--target-depth", type=int, default=7)
    ap.add_argument("--vector-length", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2, help="runs in parallel (one per core)")
    ap.add_argument("--out", type=Path, default=Path("docs/figures/symreg_scaling"))
    a = ap.parse_args()
    sets = {
        "population": str(a.population),
        "points": str(a.points),
        "generations": str(a.generations),
        "target_depth": str(a.target_depth),
        "max_depth": str(max(a.target_depth, 8)),
        "vector_length": str(a.vector_length),
    }
    work = [(s, m, sets) for s in a.seeds for m in ("none", "both")]
    with ProcessPoolExecutor(a.jobs) as pool:
        runs = list(pool.map(one_run, work))
    for s in a.seeds:
        pair = [r for r in runs if r["seed"] == s]
        assert pair[0]["history"] == pair[1]["history"], f"seed {s}: histories differ"

    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.with_suffix(".json").write_text(json.dumps({"settings": sets, "runs": runs}))
    rows = []
    means = {}
    for mode in ("none", "both"):
        mine = [r for r in runs if r["mode"] == mode]
        x = np.array(mine[0]["generation"], dtype=float)
        for metric in ("steps", "cpu_s"):
            y = np.mean([r[metric] for r in mine], axis=0)
            means[(mode, metric)] = (x, y)
            linear, quadratic = fit(x, y, 1), fit(x, y, 2)
            (a1, a0), r2_lin = linear.coefficients, linear.r2
            (q2, q1, q0), r2_quad = quadratic.coefficients, quadratic.r2
            rows.append(
                f"| {mode} | {metric} | {y[-1]:.4g} | {a1:.4g} x + {a0:.4g} | {r2_lin:.6f} "
                f"| {q2:.4g} x^2 + {q1:.4g} x + {q0:.4g} | {r2_quad:.7f} |"
            )
    print(f"settings: {sets}, seeds {a.seeds} (mean over seeds); histories equal per seed")
    print("| stopping | cost | total | linear fit | r^2 | quadratic fit | r^2 |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    saved = 1 - means[("both", "steps")][1][-1] / means[("none", "steps")][1][-1]
    print(f"\npoint evaluations saved by stopping: {100 * saved:.1f} %")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for mode, marker in (("none", "o"), ("both", "s")):
        mine = [r for r in runs if r["mode"] == mode]
        x = np.array(mine[0]["generation"])
        err = np.mean([r["best_error"] for r in mine], axis=0)
        axes[0].plot(x, err, label=f"stopping {mode}")
        for ax, metric in ((axes[1], "steps"), (axes[2], "cpu_s")):
            _, y = means[(mode, metric)]
            ax.plot(x, y, marker, mfc="none", ms=4, label=f"stopping {mode}")
            ax.plot(x, np.polyval(np.polyfit(x, y, 2), x), "-", lw=1)
            ax.plot(x, np.polyval(np.polyfit(x, y, 1), x), ":", lw=1)
    axes[0].set(xlabel="generation", ylabel="best error (sum of MSE)", yscale="log")
    axes[1].set(xlabel="generation", ylabel="cumulative point evaluations")
    axes[2].set(xlabel="generation", ylabel="cumulative CPU s")
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(a.out.with_suffix(".png"), dpi=110)
    print(f"figure: {a.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
