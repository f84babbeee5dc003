"""Across-run analysis: Table II / Fig. 5 / Fig. 6 on synthetic cost tables of known shape and
on a campaign of real tiny quadruped runs through `evo report` (from events and from the
compact cost files alone); Fig. 7 on synthetic cost tables of known shape and on real tiny
symreg pairs through `evo report`."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from cli_runner import evo, evo_all
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Stopping
from evo_iupg.master.analysis.costs import (
    COST_FILE,
    EPOCH_KEYS,
    FRONT_KEYS,
    RUN_TABLE_KEYS,
    RUN_TOTAL_KEYS,
    SAVEABLE_KEYS,
    SHAPING_KEYS,
    TABLE_KEYS,
    checked_shaping_table,
    checked_table,
    cost_table,
    load_cost_tables,
    load_run_costs,
    run_cost_table,
    write_cost_table,
)
from evo_iupg.master.analysis.formatting import counted, poly_text, sci
from evo_iupg.master.analysis.generations import fig7_results, fig7_text, pair_runs, write_fig7
from evo_iupg.master.analysis.shaping import (
    MIN_RUNS_AT_K,
    CurveRuns,
    curve_matrix,
    fig6_fit,
    group_tasks,
    one_run_per_seed,
    shaping_curve,
    shaping_text,
    task_envs,
    task_result,
    write_shaping_report,
)
from evo_iupg.master.analysis.sources import RunCosts, Sources
from evo_iupg.master.analysis.stats import (
    a2_call,
    a2_interval,
    bootstrap_mean,
    column_means,
    mean_interval,
    polyfits,
    resampled_means,
    student_t_quantile,
)
from evo_iupg.master.report import load_run, summary_text
from evo_iupg.master.run import build, resolve_spec

# ------------------------------------------------- Table II / Fig. 5 / Fig. 6 (synthetic)
K = np.arange(1, 13, dtype=float)
# cumulative cost a2 k^2 + a1 k + a0; each curved set has runs whose own fit shows the wrong
# sign (the interval over runs decides, not a run)
CURVES = {
    "quadratic": (35.0, 2000.0, 0.0),
    "linear": (0.0, 3000.0, 0.0),
    "concave": (-40.0, 4000.0, 0.0),
}
CALLS = {
    "quadratic": "significantly positive",
    "linear": "indistinguishable from 0",
    "concave": "significantly negative",
}
N_RUNS = 12
STOPS = {2: 9, 5: 10}  # these runs conquered only 9 and 10 of the 12 environments


def noisy_runs(shape, n=N_RUNS, sigma=800.0, rng_seed=0, stops=STOPS):
    """Cumulative costs per run: the exact shape plus seeded noise on every increment, cut
    after the k each run conquered."""
    rng = np.random.default_rng(rng_seed)
    increments = np.diff(np.polyval(shape, K), prepend=0.0)
    rows = []
    for i in range(n):
        row = np.cumsum(increments + rng.normal(0.0, sigma, len(K)))
        rows.append([float(v) for v in row[: stops.get(i, len(K))]])
    return rows


def shaping_table(seed, steps, cpu=None, stopping="both", task="quadruped", preset="medium",
                  objectives=None, config=None, envs=None):  # fmt: skip
    """A cost table of a Pareto-GA run as write_cost_table writes it."""
    n = len(next(iter(steps.values())))
    cfg = {"population": 40, "seed": seed, "checkpoint_s": 60.0, **(config or {})}
    if objectives is not None:
        cfg["objectives"] = objectives
    table = {
        "format": 1,
        "kind": "shaping",
        "task": task,
        "preset": preset,
        "objectives": objectives,
        "seed": seed,
        "stopping": stopping,
        "variant": Stopping.parse(stopping).variant,
        "config": cfg,
        "success": n == 12,
        "stop_reason": "success" if n == 12 else "budget.cpu_s",
        "evaluations": 100 * n,
        "steps_simulated": 0,
        "cpu_s": 1.0,
        "front_history_sha256": f"{seed:064d}",
        "conquered": {
            "k": list(range(1, n + 1)),
            "evaluations": [10 * (i + 1) for i in range(n)],
            "cpu_s": cpu if cpu is not None else [v / 1000 for v in steps["ws1bs1"]],
            "steps": {v: list(steps[v]) for v in VARIANTS},
        },
        "envs_per_genome": envs,
    }
    return checked_shaping_table(table, f"seed {seed}")


def synthetic_task(shapes, stopping="both", n=N_RUNS, **kw):
    """RunCosts of ``n`` runs whose variants follow ``shapes`` (variant -> shape name)."""
    rows = {v: noisy_runs(CURVES[shapes[v]], n) for v in VARIANTS}
    return [
        RunCosts(f"s{i + 1}", shaping_table(i + 1, {v: rows[v][i] for v in VARIANTS},
                                            stopping=stopping, **kw))
        for i in range(n)
    ]  # fmt: skip


def test_polyfits_are_np_polyfit_row_by_row_leaving_nan_out():
    rng = np.random.default_rng(4)
    ys = rng.normal(size=(6, 12)) + np.polyval((3.0, -2.0, 1.0), K)
    ys[1, 9:] = np.nan
    ys[2, [0, 5]] = np.nan
    ys[3, 2:] = np.nan  # two points: no quadratic
    got = polyfits(K, ys, 2)
    for row, coefficients in zip(ys, got, strict=True):
        keep = ~np.isnan(row)
        if keep.sum() < 3:
            assert np.all(np.isnan(coefficients))
        else:
            assert np.allclose(coefficients, np.polyfit(K[keep], row[keep], 2))
    assert np.allclose(polyfits(K, ys[:1], 1)[0], np.polyfit(K, ys[0], 1))


def test_resampled_means_leave_out_the_runs_that_did_not_get_that_far():
    values = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, np.nan]])
    assert list(column_means(values)) == [2.0, 3.0, 3.0]
    means = resampled_means(values, np.random.default_rng(0), resamples=400)
    # a resample of run 0 twice, of run 1 twice, or of both: the third column is 3 or NaN
    assert set(np.round(means[:, 0], 9)) == {1.0, 2.0, 3.0}
    third = means[:, 2]
    assert set(third[~np.isnan(third)]) == {3.0}
    only_second = means[:, 0] == 3.0  # run 1 drawn twice: nobody reached k = 3
    assert only_second.any() and np.all(np.isnan(third[only_second]))
    # without NaN the resampled means are the means of the drawn rows
    full = np.random.default_rng(1).normal(size=(5, 4))
    idx = np.random.default_rng(7).integers(0, 5, size=(50, 5))
    assert np.allclose(resampled_means(full, np.random.default_rng(7), 50), full[idx].mean(1))


def test_student_t_quantiles():
    table = {1: 12.7062, 2: 4.3027, 3: 3.1824, 4: 2.7764, 5: 2.5706, 9: 2.2622, 29: 2.0452}
    for df, t in table.items():
        assert student_t_quantile(0.975, df) == pytest.approx(t, rel=2e-3)
    assert student_t_quantile(0.5, 7) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name", sorted(CURVES))
def test_the_quadratic_term_is_called_from_its_interval_over_runs(name):
    shape = CURVES[name]
    rows = noisy_runs(shape)
    per_run = curve_matrix(rows)
    assert np.isnan(per_run[2, 9:]).all() and not np.isnan(per_run[0]).any()
    own = np.array([np.polyfit(K[: len(r)], r, 2)[0] for r in rows])
    if name == "quadratic":
        assert np.sum(own < 0) >= 1  # one run's fit alone would call it concave
    if name == "concave":
        assert np.sum(own > 0) >= 1
    if name == "linear":
        assert np.sum(own < 0) >= 3 and np.sum(own > 0) >= 3
    c = shaping_curve("ws1bs1", "steps", [f"s{i}" for i in range(N_RUNS)], rows)
    assert list(c.reached) == [12] * 9 + [11, 10, 10]
    assert np.allclose(c.mean, column_means(per_run))
    a2, a1, _ = c.quadratic.coefficients
    assert a2 == pytest.approx(shape[0], abs=15.0) and a1 == pytest.approx(shape[1], rel=0.05)
    assert c.a2.mean == pytest.approx(a2) and c.a2.lo < a2 < c.a2.hi
    assert c.a2.lo < shape[0] < c.a2.hi  # the interval holds the true coefficient
    assert c.call == CALLS[name] == a2_call(c.a2)
    assert c.nonlinear_contribution == pytest.approx(a2 / (a1 + a2))
    assert c.quadratic.r2 > 0.999 and c.linear.r2 <= c.quadratic.r2
    # the band holds the mean and is narrower than the runs' spread
    assert np.all(c.lo <= c.mean) and np.all(c.mean <= c.hi)
    assert np.all(c.hi - c.lo <= np.nanmax(per_run, 0) - np.nanmin(per_run, 0) + 1e-9)


def test_the_interval_of_a2_does_not_call_flat_costs_curved_too_often():
    """With a2 = 0, few runs and noise, a 95 % interval should exclude 0 in about 5 % of
    campaigns (the percentile interval of 2 runs does in about 45 %)."""
    rng = np.random.default_rng(123)
    for n in (2, 3, 6):
        calls = 0
        for _ in range(120):
            per_run = np.cumsum(1000 + rng.normal(0, 300, size=(n, 12)), axis=1)
            calls += a2_interval(K, per_run).excludes_zero()
        assert calls / 120 <= 0.1, n


def test_one_run_and_too_few_environments_are_not_called():
    one = shaping_curve("ws1bs1", "steps", ["a"], noisy_runs(CURVES["quadratic"], n=1))
    assert one.a2.n == 1 and math.isnan(one.a2.lo) and one.call == "undecided (one run)"
    assert np.all(np.isnan(one.lo)) and len(one.k) == 12
    short = shaping_curve("ws1bs1", "steps", ["a", "b"], [[1.0, 2.0], [2.0, 3.0]])
    assert short.quadratic is None and short.call == "not fitted (k < 3)"
    assert shaping_curve("ws1bs1", "steps", ["a"], [[]]) is None
    # k that fewer than MIN_RUNS_AT_K runs conquered are not fitted
    assert MIN_RUNS_AT_K == 2
    tail = shaping_curve("ws1bs1", "steps", ["a", "b"], [[1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 5.0]])
    assert list(tail.k) == [1.0, 2.0, 3.0] and list(tail.reached) == [2, 2, 2]


def test_a_larger_min_runs_ends_the_curves_where_fewer_runs_got_that_far():
    """The mean at k is over the runs that conquered k: min_runs trades the curve's length
    for how many runs each point is the mean of."""
    rows = [[1.0, 2.0, 3.0, 4.0, 5.0], [1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0], [2.0, 3.0, 5.0]]
    names = ["a", "b", "c", "d"]
    assert len(shaping_curve("ws1bs1", "steps", names, rows).k) == 4
    three = shaping_curve("ws1bs1", "steps", names, rows, min_runs=3)
    assert list(three.k) == [1.0, 2.0, 3.0] and list(three.reached) == [4, 4, 4]
    assert len(shaping_curve("ws1bs1", "steps", names, rows, min_runs=1).k) == 5
    # more than there are runs: the k that every run conquered
    assert list(shaping_curve("ws1bs1", "steps", names, rows, min_runs=9).k) == [1.0, 2.0, 3.0]
    # a task's result carries it to its curves and its text
    (group,) = group_tasks(synthetic_task({v: "linear" for v in VARIANTS}, n=4))
    cut = task_result(group, curve_runs=CurveRuns(min_runs=4))
    c = cut.curves[("ws1bs1", "steps")]
    assert cut.curve_runs.min_runs == 4 and c.reached.min() == 4
    assert len(c.k) < len(task_result(group).curves[("ws1bs1", "steps")].k)


def test_a_task_that_conquered_nothing_is_said_so_and_gets_no_fig5(tmp_path):
    walking = synthetic_task({v: "linear" for v in VARIANTS}, n=3)
    stuck = [
        RunCosts(f"arm-s{s}", shaping_table(s, {v: [] for v in VARIANTS}, task="arm",
                                            objectives="100"))
        for s in (1, 2)
    ]  # fmt: skip
    sources = Sources("test", walking + stuck, {}, 5)
    text, written, _ = write_shaping_report(sources, tmp_path, "evo report x")
    nothing = "not fitted (nothing conquered)"
    assert "| arm 100 | 2 (2 seeds) | 0 % | " + " | ".join([nothing] * 4) + " |" in text
    assert f"- arm 100: a2 is {nothing} for ws0bs0, ws1bs0, ws0bs1, ws1bs1." in text
    assert "no run conquered an environment" in text
    names = sorted(p.name for p in written)
    assert "fig5-quadruped.png" in names and not any("arm" in n for n in names)


def test_every_variant_gets_its_own_call_and_cpu_only_where_it_ran():
    shapes = {"ws0bs0": "quadratic", "ws1bs0": "quadratic", "ws0bs1": "linear",
              "ws1bs1": "concave"}  # fmt: skip
    runs = synthetic_task(shapes, stopping="both")
    runs += synthetic_task(shapes, stopping="none", n=4)  # seeds 1-4 again, without stopping
    (group,) = group_tasks(runs)
    r = task_result(group)
    assert len(r.runs) == N_RUNS + 4 and len(r.seed_runs) == N_RUNS
    assert "one run per seed" in " ".join(r.notes)
    for v, shape in shapes.items():
        assert r.curves[(v, "steps")].call == CALLS[shape]
        assert len(r.curves[(v, "steps")].runs) == N_RUNS
    assert sorted(v for v, m in r.curves if m == "cpu_s") == ["ws0bs0", "ws1bs1"]
    assert len(r.curves[("ws1bs1", "cpu_s")].runs) == N_RUNS
    assert len(r.curves[("ws0bs0", "cpu_s")].runs) == 4
    text = shaping_text(Sources("test", runs, {}, len(runs)), [r], None, "evo report x")
    assert "made by: evo report x" in text
    assert (
        "- quadruped: a2 is significantly positive for ws0bs0, ws1bs0; indistinguishable "
        "from 0 for ws0bs1; significantly negative for ws1bs1." in text
    )
    rows = [line for line in text.splitlines() if line.startswith("| ws")]
    fits = [row for row in rows if row.split(" | ")[0].endswith(")")]  # "| ws0bs0 (no ..."
    assert len(fits) == 4 + 2  # steps: every variant; CPU: the two that ran
    assert len(rows) == len(fits) + 4  # and Fig. 5's points of the steps
    assert "| k | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 | 9 | 10 | 11 | 12 |" in text
    assert (
        "| runs that conquered k | 12 | 12 | 12 | 12 | 12 | 12 | 12 | 12 | 12 | 11 | 10 | 10 |"
        in text
    )
    assert poly_text(r.curves[("ws1bs1", "steps")].quadratic.coefficients, "k") in text


def test_tasks_are_grouped_and_different_setups_are_never_pooled():
    lin = {v: [1.0, 2.0, 3.0] for v in VARIANTS}
    runs = [
        RunCosts("a1", shaping_table(1, lin, task="arm", objectives="111")),
        RunCosts("q1", shaping_table(1, lin)),
        RunCosts("q2", shaping_table(2, lin, config={"checkpoint_s": 5.0, "lease_s": 3.0})),
        # a budget only decides when a run ends: a steps budget pools with a CPU one
        RunCosts("q4", shaping_table(4, lin, config={"budget.cpu_s": 0.0, "budget.steps": 6e6})),
        RunCosts("q3", shaping_table(3, lin, preset="small")),
        RunCosts("a2", shaping_table(1, lin, task="arm", objectives="011")),
        RunCosts("a3", shaping_table(2, lin, task="arm", objectives="111", stopping="none")),
    ]
    groups = group_tasks(runs)
    assert [g.label for g in groups] == [
        "quadruped (preset=medium)", "quadruped (preset=small)", "arm 011", "arm 111",
    ]  # fmt: skip
    assert [[r.name for r in g.runs] for g in groups] == [
        ["q1", "q2", "q4"],
        ["q3"],
        ["a2"],
        ["a1", "a3"],
    ]
    assert groups[0].notes == [
        "quadruped: its runs differ in preset, so they are reported as 2 separate groups, "
        "not pooled"
    ]
    assert groups[2].notes == []
    mixed = [*runs, RunCosts("q4", shaping_table(4, lin, config={"population": 80}))]
    labels = [g.label for g in group_tasks(mixed)]
    assert "quadruped (population=80, preset=medium)" in labels
    # a key a run lacks (set up before the key existed) counts at its default, which is how
    # that run behaved; another value of it is another setup
    older = [RunCosts("q1", shaping_table(1, lin)), RunCosts("q5", shaping_table(5, lin))]
    older[1].table["config"]["on_failure"] = "stop"
    (pooled,) = group_tasks(older)
    assert [r.name for r in pooled.runs] == ["q1", "q5"] and pooled.notes == []
    discard = RunCosts("q6", shaping_table(6, lin, config={"on_failure": "discard"}))
    assert [g.label for g in group_tasks([*older, discard])] == [
        "quadruped (on_failure=stop)", "quadruped (on_failure=discard)",
    ]  # fmt: skip
    with pytest.raises(BadInput, match=r"quadruped \(preset=medium\): seed 1, stopping both given "
                                       r"twice \(q1 and q9\)"):  # fmt: skip
        group_tasks([*runs, RunCosts("q9", shaping_table(1, lin))])


def test_one_run_per_seed_keeps_the_one_that_got_furthest():
    short = {v: [1.0, 2.0] for v in VARIANTS}
    long = {v: [1.0, 2.0, 3.0] for v in VARIANTS}
    runs = [
        RunCosts("s1-none", shaping_table(1, long, stopping="none")),
        RunCosts("s1-both", shaping_table(1, short)),
        RunCosts("s2-none", shaping_table(2, long, stopping="none")),
        RunCosts("s2-both", shaping_table(2, long)),
    ]
    assert [r.name for r in one_run_per_seed(runs)] == ["s1-none", "s2-both"]


def test_fig6_averages_runs_then_tasks_and_fits_both_models():
    sizes = np.arange(1, 13)
    shape = (-0.02, 0.8, 0.3)  # sublinear: the share evaluated falls as the set grows
    exact = np.polyval(shape, sizes)
    per_task = {
        "quadruped": {int(n): float(v + 0.1) for n, v in zip(sizes, exact, strict=True)},
        "arm 111": {int(n): float(v - 0.1) for n, v in zip(sizes, exact, strict=True)},
        "arm 100": {1: 5.0},  # only at size 1
    }
    f = fig6_fit(per_task)
    assert list(f.sizes) == list(range(1, 13)) and list(f.tasks) == [3] + [2] * 11
    assert f.mean[0] == pytest.approx((exact[0] * 2 + 5.0) / 3)
    assert np.allclose(f.mean[1:], exact[1:])
    assert f.linear.r2 < f.quadratic.r2 < 1.0  # the size-1 outlier
    g = fig6_fit({k: v for k, v in per_task.items() if k != "arm 100"})
    assert np.allclose(g.quadratic.coefficients, shape) and g.quadratic.r2 == pytest.approx(1.0)
    assert g.linear.r2 < 0.99
    assert fig6_fit({"a": {1: 1.0, 2: 2.0}}).quadratic is None
    # per task: each run's mean per genome, then the mean over runs (not pooled genomes)
    lin = {v: [1.0, 2.0, 3.0] for v in VARIANTS}
    envs1 = {"training_set_size": [1, 2], "genomes": [10, 30], "envs_started": [10, 60],
             "envs_by_variant": {v: [10, 45] for v in VARIANTS}}  # fmt: skip
    envs2 = {"training_set_size": [1, 2, 3], "genomes": [2, 2, 4], "envs_started": [2, 4, 8],
             "envs_by_variant": None}  # fmt: skip
    envs3 = {**envs2, "envs_started": [9, 9, 9]}
    runs = [
        RunCosts("a", shaping_table(1, lin, envs=envs1, stopping="none")),
        RunCosts("b", shaping_table(2, lin, envs=envs2)),  # ran ws1bs1: its own counts
        RunCosts("c", shaping_table(3, lin, envs=envs3, stopping="none")),  # no counterfactual
    ]
    assert task_envs(runs) == {1: (1.0, 2), 2: (1.75, 2), 3: (2.0, 1)}


# ------------------------------------------------------------------- Fig. 7 (symreg)
GENERATIONS = np.arange(1, 51, dtype=float)
CONFIG = {"population": 2000, "points": 50, "generations": 50, "target_depth": 7}


def cost_table_dict(seed, mode, steps, cpu_s=None, depth=7, sha=None, config=None, preset="paper"):
    """A compact cost table as bench/symreg_paper.py writes it."""
    steps = [float(v) for v in steps]
    return {
        "task": "symreg",
        "preset": preset,
        "target_depth": depth,
        "seed": seed,
        "stopping": mode,
        "config": {**CONFIG, "target_depth": depth, **(config or {}), "seed": seed},
        "generation": [int(g) for g in GENERATIONS[: len(steps)]],
        "steps": steps,
        "cpu_s": [v / 1000 for v in steps] if cpu_s is None else [float(v) for v in cpu_s],
        "best_error": [1.0 / (i + 1) for i in range(len(steps))],
        "front_history_sha256": sha or f"{depth:02d}{seed:062d}",
        "wall_s": 1.0,
    }


def noisy(shape, seeds, sigma=400.0, rng_seed=0):
    """Cumulative costs of exact polynomial shape (a2, a1, a0) plus seeded noise on every
    generation's increment (0.5 % of it; a seed's own a2 then scatters by about 2.3): one
    curve per seed."""
    rng = np.random.default_rng(rng_seed)
    exact = np.polyval(shape, GENERATIONS)
    increments = np.diff(exact, prepend=0.0)
    return {s: np.cumsum(increments + rng.normal(0.0, sigma, len(exact))) for s in seeds}


NONE_SHAPE = (1000.0, 1e5, 1e5)  # the no-stopping curve of the paper preset, exactly
SHAPES = {
    "quadratic": (3.0, 5e4, 1e4),
    "linear": (0.0, 8e4, 1e4),
    "concave": (-3.0, 8e4, 1e4),
}
SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)


def synthetic_tables(shape, seeds=SEEDS, **kw):
    both = noisy(shape, seeds)
    none = np.polyval(NONE_SHAPE, GENERATIONS)
    out = []
    for s in seeds:
        out.append((f"d7-s{s}-none.json", cost_table_dict(s, "none", none, **kw)))
        out.append((f"d7-s{s}-both.json", cost_table_dict(s, "both", both[s], **kw)))
    return out


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_fig7_recovers_known_shapes_and_the_interval_decides_the_sign(name):
    shape = SHAPES[name]
    (r,), orphans = fig7_results(synthetic_tables(shape))
    assert orphans == [] and r.seeds == list(SEEDS) and r.mismatches == []
    none, both = r.curves[("none", "steps")], r.curves[("both", "steps")]
    assert np.allclose(none.quadratic.coefficients, NONE_SHAPE)
    assert none.quadratic.r2 == pytest.approx(1.0) and none.linear.r2 < 0.999
    assert np.allclose(none.a2_per_seed, 1000.0) and none.a2.lo == pytest.approx(1000.0)
    a2, a1, _ = both.quadratic.coefficients
    assert a2 == pytest.approx(shape[0], abs=1.0)  # the noise moves the mean's a2 by < 1
    assert a1 == pytest.approx(shape[1], rel=0.01)
    assert both.quadratic.r2 > 0.9999
    # per-seed coefficients scatter, their mean is the mean curve's a2 (the fit is linear in y)
    assert 1.0 < np.std(both.a2_per_seed) < 4.0
    assert both.a2.mean == pytest.approx(a2)
    # one seed of each curved set shows the wrong sign: the interval decides, not a seed
    if name == "quadratic":
        assert np.sum(both.a2_per_seed < 0) == 1
    if name == "concave":
        assert np.sum(both.a2_per_seed > 0) == 1
    assert both.a2.lo < both.a2.mean < both.a2.hi
    expected = {"quadratic": "positive", "linear": "undecided", "concave": "negative"}[name]
    assert both.a2.sign() == expected
    if name == "linear":
        assert both.a2.lo < 0 < both.a2.hi
    # the band holds the mean and is as wide as the seeds' spread allows
    assert np.all(both.lo <= both.mean) and np.all(both.mean <= both.hi)
    spread = both.per_seed.max(axis=0) - both.per_seed.min(axis=0)
    assert np.all(both.hi - both.lo <= spread + 1e-9) and np.all(both.hi[1:] > both.lo[1:])
    text = fig7_text([r], "evo report synthetic")
    assert "made by: evo report synthetic" in text
    verdict = {
        "positive": "positive across seeds (its 95 % interval excludes 0)",
        "undecided": "not established (its 95 % interval includes 0)",
        "negative": "negative across seeds (its 95 % interval excludes 0)",
    }[expected]
    assert f"quadratic term with stopping, point evaluations: {verdict}" in text
    assert f"| both | point evaluations | {poly_text(both.quadratic.coefficients)} |" not in text
    assert poly_text(both.quadratic.coefficients) in text


def test_bootstrap_resamples_seeds_whole_with_the_given_generator():
    values = np.array([[0.0, 0.0], [1.0, 2.0]])
    mean, lo, hi = bootstrap_mean(values, np.random.default_rng(0))
    # two seeds: resample means 0, 1/2, 1 with chances 1/4, 1/2, 1/4 -> 2.5 % and 97.5 % at 0, 1
    assert list(mean) == [0.5, 1.0] and list(lo) == [0.0, 0.0] and list(hi) == [1.0, 2.0]
    rng_values = np.random.default_rng(3).normal(size=(8, 5))
    a = bootstrap_mean(rng_values, np.random.default_rng(42))
    b = bootstrap_mean(rng_values, np.random.default_rng(42))
    c = bootstrap_mean(rng_values, np.random.default_rng(43))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[1], c[1])
    # rows move together: a column that is twice another has twice its bounds
    paired = np.column_stack([rng_values[:, 0], 2 * rng_values[:, 0]])
    _, lo2, hi2 = bootstrap_mean(paired, np.random.default_rng(1))
    assert lo2[1] == pytest.approx(2 * lo2[0]) and hi2[1] == pytest.approx(2 * hi2[0])
    # a 95 % interval of the mean of 8 standard normals: about +-1.96 / sqrt(8) wide
    _, lo1, hi1 = bootstrap_mean(
        np.random.default_rng(5).normal(size=400), np.random.default_rng(0)
    )
    assert 0.15 < hi1 - lo1 < 0.25  # 2 * 1.96 / sqrt(400) = 0.196
    one = mean_interval([3.0])
    assert one.mean == 3.0 and np.isnan(one.lo) and one.sign() == "undecided"


def test_savings_per_depth_are_the_mean_of_each_pairs_saving():
    none = np.polyval(NONE_SHAPE, GENERATIONS)
    saved = {1: 0.4, 2: 0.5, 3: 0.6}
    tables = []
    for depth in (5, 7):
        for s, frac in saved.items():
            tables.append((f"d{depth}-s{s}-none", cost_table_dict(s, "none", none, depth=depth)))
            scaled = none * (1 - frac * depth / 7)
            tables.append((f"d{depth}-s{s}-both", cost_table_dict(s, "both", scaled, depth=depth)))
    results, _ = fig7_results(tables)
    by_depth = {r.depth: r for r in results}
    assert sorted(by_depth) == [5, 7]
    assert np.allclose(by_depth[7].saving_per_seed["steps"], [0.4, 0.5, 0.6])
    assert by_depth[7].saving["steps"].mean == pytest.approx(0.5)
    assert by_depth[5].saving["steps"].mean == pytest.approx(0.5 * 5 / 7)
    iv = by_depth[7].saving["steps"]
    assert 0.4 <= iv.lo < 0.5 < iv.hi <= 0.6
    text = fig7_text(results, "evo report x")
    assert "| 7 | 3 | 50.0 % [" in text and "| 5 | 3 | 35.7 % [" in text
    assert text.count("equal (3 of 3)") == 2


def test_paper_form_of_the_fits():
    assert sci(1.49e-5) == "1.49e-5" and sci(-2.06e-6) == "-2.06e-6" and sci(1000) == "1.00e+3"
    assert poly_text((1.49e-5, -1.19e-5, -0.03)) == "1.49e-5 x^2 - 1.19e-5 x - 3.00e-2"
    assert poly_text((-2.06e-6, 6.36e-4, 0.02)) == "-2.06e-6 x^2 + 6.36e-4 x + 2.00e-2"


def test_a_history_hash_mismatch_is_reported_loudly(tmp_path):
    tables = synthetic_tables(SHAPES["linear"], seeds=(1, 2, 3))
    label, bad = tables[3]
    assert label == "d7-s2-both.json"
    bad["front_history_sha256"] = "f" * 64
    (r,), _ = fig7_results(tables)
    assert [p.seed for p in r.mismatches] == [2]
    text = fig7_text([r], "evo report x")
    assert "EXACTNESS VIOLATED in 1 pairs" in text
    assert "MISMATCH target depth 7 seed 2: none 0700000000000000, both ffffffffffffffff" in text
    assert "**1 of 3 DIFFER**" in text
    # through the command: the report is written, the exit code says the check failed
    for name, table in tables:
        (tmp_path / name).write_text(json.dumps(table))
    res = evo("report", str(tmp_path), "--out", str(tmp_path / "out"), timeout=120)
    assert res.returncode == 1, res.stderr
    assert "MISMATCH target depth 7 seed 2" in res.stdout
    assert res.stderr.strip().splitlines() == [
        "evo: exactness check failed: front_history_sha256 differs with and without "
        "stopping for depth 7 seed 2"
    ]
    assert (tmp_path / "out" / "fig7.png").read_bytes()[:4] == b"\x89PNG"


def test_tables_missing_a_later_config_key_pool_but_differing_values_do_not():
    tables = synthetic_tables(SHAPES["linear"], seeds=(1, 2), config={"order": "recency"})
    del tables[0][1]["config"]["order"]  # a table written before the key existed
    (r,), _ = fig7_results(tables)
    assert r.absent == {"order": ["d7-s1-none.json"]}
    assert "config key 'order' is not recorded in d7-s1-none.json" in fig7_text([r], "x")
    tables[1][1]["config"]["order"] = "insertion"
    with pytest.raises(BadInput, match=r"order = 'insertion' in d7-s1-both\.json, 'recency' in"):
        fig7_results(tables)


def test_bad_sets_of_cost_tables_are_rejected(tmp_path):
    base = synthetic_tables(SHAPES["linear"], seeds=(1, 2))
    mixed = [(n, {**t, "preset": "small"}) if n == "d7-s2-both.json" else (n, t) for n, t in base]
    with pytest.raises(BadInput, match=r"different setups.*preset"):
        pair_runs(mixed)
    with pytest.raises(BadInput, match="given twice"):
        pair_runs([*base, base[0]])
    short = [(n, {**t, "generation": t["generation"][:40]}) for n, t in base[:1]]
    short[0][1].update(steps=base[0][1]["steps"][:40], cpu_s=base[0][1]["cpu_s"][:40])
    short[0][1].update(best_error=base[0][1]["best_error"][:40])
    with pytest.raises(BadInput, match=r"generations 1\.\.50, d7-s1-none\.json 1\.\.40"):
        pair_runs(short + base[1:])
    with pytest.raises(BadInput, match="no seed has runs both"):
        fig7_results([t for t in base if "none" in t[0]])
    broken = {k: v for k, v in base[0][1].items() if k != "steps"}
    with pytest.raises(BadInput, match="missing steps"):
        checked_table(broken, "x.json")
    with pytest.raises(BadInput, match="'sometimes' is not a stopping variant"):
        checked_table({**base[0][1], "stopping": "sometimes"}, "x.json")
    # a run of another variant is a valid table, which Fig. 7 leaves out by name
    within = ("d7-s3-within.json", {**base[0][1], "seed": 3, "stopping": "within"})
    results, left_out = fig7_results([*base, within])
    assert len(results[0].pairs) == 2 and left_out == ["d7-s3-within.json (stopping within)"]
    # so is a run of another crowding task, which has no target depth
    other = ("mine-s3.json", {**base[0][1], "seed": 3, "task": "mine:Crowd", "target_depth": None})
    results, left_out = fig7_results([*base, other])
    assert len(results[0].pairs) == 2
    assert left_out == ["mine-s3.json (task mine:Crowd: Fig. 7 is per symreg target depth)"]
    with pytest.raises(BadInput, match="cpu_s is not a list as long"):
        checked_table({**base[0][1], "cpu_s": [1.0]}, "x.json")
    lin = {v: [1.0, 2.0, 3.0] for v in VARIANTS}
    shaping = {**shaping_table(1, lin), "steps_by_variant": {"ws0bs0": 1.0}}
    with pytest.raises(BadInput, match="steps_by_variant is not a number for each of ws0bs0"):
        checked_shaping_table(shaping, "x.json")
    shaping = {**shaping_table(1, lin), "front_best": [0.5], "objective_names": ["G", "A"]}
    with pytest.raises(BadInput, match="objective_names is not one name per objective"):
        checked_shaping_table(shaping, "x.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BadInput, match="no cost tables"):
        load_cost_tables([tmp_path / "empty"])


@pytest.fixture(scope="module")
def tiny_pairs(tmp_path_factory):
    """Real symreg runs: tiny preset, seeds 1 and 2, without and with stopping."""
    root = tmp_path_factory.mktemp("fig7")
    runs = [(seed, mode) for seed in (1, 2) for mode in ("none", "both")]
    dirs = [root / f"s{seed}-{mode}" for seed, mode in runs]
    done = evo_all(
        *(
            [
                "run", "symreg", "--preset", "tiny", "--seed", str(seed), "--workers", "0",
                "--deterministic", "--quiet", "--stopping", mode, "--out", str(out),
            ]
            for (seed, mode), out in zip(runs, dirs, strict=True)
        )
    )  # fmt: skip
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    return root, dirs


def test_a_run_directory_becomes_the_campaigns_cost_table(tiny_pairs):
    _, dirs = tiny_pairs
    table = cost_table(dirs[0])
    assert tuple(table) == TABLE_KEYS + RUN_TABLE_KEYS
    # what bench/symreg_paper.py records in-process for the same run
    spec = resolve_spec("symreg", "tiny", "none", None, {}, 1)
    task, search = build(spec)
    while not search.done:
        search.tell(evaluate(task, search.ask(), spec.seed, spec.stopping))
    gens = [e for e in search.milestones if "generation" in e]
    assert table["generation"] == [e["generation"] for e in gens]
    assert table["steps"] == [e["steps"] for e in gens]
    assert table["best_error"] == [e["best_error"] for e in gens]
    assert table["front_history_sha256"] == search.front_history_sha256
    assert table["config"] == spec.config and table["target_depth"] == spec.config["target_depth"]
    assert (table["task"], table["preset"], table["seed"], table["stopping"]) == (
        "symreg", "tiny", 1, "none",
    )  # fmt: skip
    assert all(b >= a for a, b in zip(table["cpu_s"], table["cpu_s"][1:], strict=False))


def test_evo_report_draws_fig7_from_symreg_runs_and_from_their_tables(tiny_pairs, tmp_path):
    _, dirs = tiny_pairs
    res = evo("report", *map(str, dirs), "--out", str(tmp_path / "runs"), timeout=120)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "runs"
    text = (out / "fig7.txt").read_text(encoding="utf-8")
    assert text in res.stdout
    assert "exactness: all 2 pairs have equal front_history_sha256" in text
    assert "## target depth 5: 2 seeds (1 2), preset tiny" in text
    assert f"made by: evo report {' '.join(map(str, dirs))} --out {out}" in text
    png = (out / "fig7.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000
    assert (out / "fig7.svg").read_text(encoding="utf-8").rstrip().endswith("</svg>")
    assert (out / dirs[0].name / "summary.txt").exists()  # each run still gets its report
    hashes = {json.loads((d / "summary.json").read_text())["front_history_sha256"] for d in dirs}
    assert len(hashes) == 2  # two seeds, each pair equal
    # the same figure from compact tables
    tables = tmp_path / "tables"
    tables.mkdir()
    for d in dirs:
        (tables / f"{d.name}.json").write_text(json.dumps(cost_table(d)))
    res2 = evo("report", str(tables), "--out", str(tmp_path / "tab"), timeout=120)
    assert res2.returncode == 0, res2.stderr
    text2 = (tmp_path / "tab" / "fig7.txt").read_text(encoding="utf-8")
    body = [line for line in text.splitlines() if not line.startswith("made by:")]
    assert [line for line in text2.splitlines() if not line.startswith("made by:")] == body


@pytest.mark.parametrize("case", ["empty", "mixed", "missing", "not symreg"])
def test_evo_report_bad_input_exits_2_with_one_line(tmp_path, case):
    tables = tmp_path / "tables"
    tables.mkdir()
    for name, table in synthetic_tables(SHAPES["linear"], seeds=(1, 2)):
        if case == "mixed" and name == "d7-s2-none.json":
            table["config"]["population"] = 200
        (tables / name).write_text(json.dumps(table))
    robot = tmp_path / "robot"
    robot.mkdir()
    (robot / "config.json").write_text(json.dumps({"task": "quadruped", "config": {}}))
    (tmp_path / "empty").mkdir()
    args, needle = {
        "empty": ([tmp_path / "empty"], "no cost tables"),
        "mixed": ([tables], "population = 2000 in d7-s1-both.json, 200 in d7-s2-none.json"),
        "missing": ([tables, tmp_path / "d7-s9-none.json"], "d7-s9-none.json: no such file"),
        "not symreg": ([tables, robot], "not a symreg run or cost table"),
    }[case]
    res = evo("report", *map(str, args), "--out", str(tmp_path / "out"), timeout=120)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "out").exists()


def test_one_figure_per_depth_and_depth_7_by_default(tmp_path):
    tables = synthetic_tables(SHAPES["concave"], seeds=(1, 2))
    tables += [(f"d5-{n}", {**t, "target_depth": 5, "config": {**t["config"], "target_depth": 5}})
               for n, t in synthetic_tables(SHAPES["linear"], seeds=(1, 2))]  # fmt: skip
    for name, table in tables:
        (tmp_path / name).write_text(json.dumps(table))
    _, paths, results = write_fig7([tmp_path], tmp_path / "out", "evo report x")
    assert [r.depth for r in results] == [5, 7]
    assert sorted(p.name for p in paths) == [
        "fig7-d5.png", "fig7-d5.svg", "fig7.png", "fig7.svg", "fig7.txt",
    ]  # fmt: skip
    _, paths, _ = write_fig7([tmp_path], tmp_path / "out5", "evo report x", depth=5)
    assert sorted(p.name for p in paths)[:2] == ["fig7-d7.png", "fig7-d7.svg"]
    with pytest.raises(BadInput, match="--depth 6"):
        write_fig7([tmp_path], tmp_path / "out6", "evo report x", depth=6)


# ------------------------------------------- cost files and campaigns of real tiny runs
# 140 evaluations (one budget for all: the report groups runs by their config): seed 11
# conquers all 12 environments by its 73rd, seed 3 six. Neither run is cut between
# environments; tests/test_arm.py checks the cost table of a run that is.
ROBOT_SEEDS = (11, 3)
ROBOT_RUNS = [(seed, mode) for seed in ROBOT_SEEDS for mode in ("none", "both")]


@pytest.fixture(scope="module")
def robot_runs(tmp_path_factory):
    """Real quadruped runs: tiny preset, seeds 11 and 3, without and with stopping; each with
    the cost.json write_cost_table makes."""
    root = tmp_path_factory.mktemp("robots")
    dirs = {(seed, mode): root / f"q-s{seed}-{mode}" for seed, mode in ROBOT_RUNS}
    done = evo_all(
        *(
            [
                "run", "quadruped", "--preset", "tiny", "--workers", "0", "--deterministic",
                "--seed", str(seed), "--stopping", mode, "--quiet", "--out", str(out),
                "--set", "budget.evaluations=140",
            ]
            for (seed, mode), out in dirs.items()
        )
    )  # fmt: skip
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    for out in dirs.values():
        assert write_cost_table(out) == out / COST_FILE
    return dirs


def read(path):
    return json.loads(path.read_text(encoding="utf-8"))


def test_the_cost_file_holds_what_the_report_needs_of_a_run(robot_runs):
    events = {}
    for key, d in robot_runs.items():
        table, summary = read(d / COST_FILE), read(d / "summary.json")
        assert sorted(table) == sorted(
            (*SHAPING_KEYS, *RUN_TOTAL_KEYS, *FRONT_KEYS, *SAVEABLE_KEYS, *EPOCH_KEYS)
        )
        assert all(table[k] == summary[k] for k in RUN_TOTAL_KEYS)
        # what was saveable: only a run without stopping knows it
        without = key[1] == "none"
        assert (table["steps_by_order"] == summary["steps_by_order"]) is without
        assert (table["pruners"] is None) is not without
        if without:
            assert table["steps_by_order"].keys() >= {"recency", "hindsight", "floor"}
            assert [p["name"] for p in table["pruners"]] == ["safe (ws1bs1)", "median", "halving"]
            assert table["conquered"]["steps_by_order"] == {
                o: [c["steps_by_order"][o] for c in summary["conquered"]]
                for o in table["steps_by_order"]
            }
        else:
            assert table["steps_by_order"] is None
            assert "steps_by_order" not in table["conquered"]
        front = np.array([m["fitness"] for m in read(d / "best.json")])
        assert table["front_best"] == front.max(axis=0).tolist()
        names = ["left_shoulder", "right_shoulder", "midpoint"]
        assert table["objective_names"] == summary["objective_names"] == names
        assert table == load_run_costs(d)  # the file is what the events make, exactly
        assert (table["task"], table["seed"], table["stopping"]) == ("quadruped", *key)
        assert table["variant"] == Stopping.parse(key[1]).variant
        assert table["objectives"] is None and table["preset"] == "tiny"
        assert table["front_history_sha256"] == summary["front_history_sha256"]
        assert table["success"] == summary["success"]
        con = table["conquered"]
        assert con["k"] == [c["k"] for c in summary["conquered"]]
        for v in VARIANTS:
            assert con["steps"][v] == [c["steps_by_variant"][v] for c in summary["conquered"]]
        assert con["cpu_s"] == [round(c["cpu_s"], 3) for c in summary["conquered"]]
        # Fig. 6's counts against the event log
        rows = [json.loads(line) for line in (d / "events.jsonl").read_text().splitlines()]
        genomes = [e for e in rows if e["type"] == "evaluation" and e["kind"] in ("init", "child")]
        envs = table["envs_per_genome"]
        assert sum(envs["genomes"]) == len(genomes)
        assert sum(envs["envs_started"]) == sum(len(e["steps"]) for e in genomes)
        assert envs["envs_by_variant"][table["variant"]] == envs["envs_started"]
        assert envs["envs_by_variant"]["ws0bs0"] == [
            sum(len(e["envs"]) for e in genomes if e["training_set_size"] == n)
            for n in envs["training_set_size"]
        ]
        events[key] = envs
    assert read(robot_runs[(11, "none")] / COST_FILE)["success"] is True
    assert len(read(robot_runs[(3, "both")] / COST_FILE)["conquered"]["k"]) >= 4
    # the counterfactual of the run without stopping is what the run with stopping evaluated
    for seed in ROBOT_SEEDS:
        none, both = events[(seed, "none")], events[(seed, "both")]
        assert none["envs_by_variant"] == both["envs_by_variant"]
        assert none["envs_by_variant"]["ws1bs1"] == both["envs_started"]
    # and stopping cut something (within; between cuts none here: envs_started's own test,
    # tests/test_report.py, counts a genome cut between environments)
    steps = {k: read(d / "summary.json")["steps_simulated"] for k, d in robot_runs.items()}
    assert steps[(11, "both")] < steps[(11, "none")] and steps[(3, "both")] < steps[(3, "none")]


def test_a_summary_without_objective_names_gets_them_from_its_task(robot_runs, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(robot_runs[(3, "both")], old)
    summary = read(old / "summary.json")
    del summary["objective_names"]
    (old / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    table = run_cost_table(old)
    assert table["objective_names"] == ["left_shoulder", "right_shoulder", "midpoint"]
    assert table["front_best"] == read(robot_runs[(3, "both")] / COST_FILE)["front_best"]


def test_a_symreg_runs_cost_file_is_its_fig7_table(tiny_pairs):
    _, dirs = tiny_pairs
    path = write_cost_table(dirs[0])
    assert read(path) == json.loads(json.dumps(cost_table(dirs[0])))
    assert sorted(read(path)) == sorted(TABLE_KEYS + RUN_TABLE_KEYS)


def make_campaign(root, runs, pending=1, keep_costs=True):
    """A campaign directory as evo campaign writes it, holding copies of real run dirs."""
    entries = []
    for (seed, mode), src in runs.items():
        name = f"quadruped-tiny-s{seed}-{mode}"
        shutil.copytree(src, root / "runs" / name)
        if not keep_costs:
            (root / "runs" / name / COST_FILE).unlink()
        entries.append({"name": name, "task": "quadruped", "preset": "tiny", "seed": seed,
                        "stopping": mode, "set": {"budget.evaluations": 200},
                        "dir": f"runs/{name}", "status": "done", "summary": None})  # fmt: skip
    for i in range(pending):
        entries.append({"name": f"quadruped-tiny-s{9 + i}-both", "task": "quadruped",
                        "preset": "tiny", "seed": 9 + i, "stopping": "both", "set": {},
                        "dir": f"runs/quadruped-tiny-s{9 + i}-both", "status": "pending",
                        "summary": None})  # fmt: skip
    index = {"plan": {"seeds": [1, 2]}, "plan_sha256": "c0ffee" * 10 + "abcd", "runs": entries}
    (root / "campaign.json").write_text(json.dumps(index), encoding="utf-8")
    return root


def body(text):
    return [line for line in text.splitlines() if not line.startswith("made by:")]


@pytest.fixture(scope="module")
def campaign_reports(robot_runs, tmp_path_factory):
    """The report of a campaign whose runs have events but no cost.json yet, and of a copy
    holding only summary.json + cost.json (the committed evidence)."""
    root = tmp_path_factory.mktemp("campaign")
    full = make_campaign(root / "full", robot_runs, keep_costs=False)
    res = evo("report", str(full), timeout=300)
    assert res.returncode == 0, res.stderr
    compact = root / "compact"
    shutil.copytree(full, compact, ignore=shutil.ignore_patterns("report"))
    for run_dir in (compact / "runs").iterdir():
        for name in list(p.name for p in run_dir.iterdir()):
            if name not in ("summary.json", COST_FILE):
                (run_dir / name).unlink()
    res2 = evo("report", str(compact), "--out", str(root / "compact-report"), timeout=300)
    assert res2.returncode == 0, res2.stderr
    return full, compact, root / "compact-report", res, res2


def test_the_campaign_report_from_cost_files_alone_equals_the_one_from_events(
    campaign_reports, robot_runs
):
    full, compact, compact_out, res, res2 = campaign_reports
    # the report wrote the missing cost files: the ones write_cost_table makes
    for (seed, mode), src in robot_runs.items():
        made = full / "runs" / f"quadruped-tiny-s{seed}-{mode}" / COST_FILE
        assert read(made) == read(src / COST_FILE)
    assert not any((compact / "runs").glob("*/events.jsonl"))
    text = (full / "report" / "report.md").read_text(encoding="utf-8")
    text2 = (compact_out / "report.md").read_text(encoding="utf-8")
    assert text in res.stdout and text2 in res2.stdout
    assert f"made by: evo report {full}" in text
    assert f"made by: evo report {compact} --out {compact_out}" in text2
    assert body(text) == body(text2)
    for name in ("fig5-quadruped.svg", "fig6.svg"):
        assert (compact_out / name).stat().st_size > 10_000


@pytest.mark.parametrize("lacks", ["saveable keys", "orders per conquest"])
def test_a_cost_file_from_before_the_saveable_keys_is_rebuilt_where_the_events_are_kept(
    robot_runs, tmp_path, lacks
):
    src = robot_runs[(11, "none")]
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    old = read(run_dir / COST_FILE)
    if lacks == "saveable keys":
        for key in SAVEABLE_KEYS:
            del old[key]
    else:
        del old["conquered"]["steps_by_order"]
    (run_dir / COST_FILE).write_text(json.dumps(old))
    compact = tmp_path / "compact"
    compact.mkdir()
    for name in ("summary.json", COST_FILE):
        shutil.copy(run_dir / name, compact / name)
    # without its events the old file is all there is: it is used as it stands
    assert load_run_costs(compact) == old
    # with them it is made again, and written
    assert load_run_costs(run_dir) == read(src / COST_FILE) == read(run_dir / COST_FILE)


def cells_of(row):
    return [c.strip() for c in row.strip().strip("|").split("|")]


def test_the_campaign_report_sets_each_run_without_stopping_against_what_was_saveable(
    campaign_reports, robot_runs
):
    full, *_ = campaign_reports
    text = (full / "report" / "report.md").read_text(encoding="utf-8")
    block = text[text.index("Saved against saveable (2 runs without stopping") :]
    block = block[: block.index("\npooled: ")]
    rows = {cells_of(line)[0]: cells_of(line) for line in block.splitlines() if "| " in line}
    pooled = rows.pop("**pooled**")
    # the runs with stopping recorded no orders and no traces in full: they are not in it
    assert sorted(n for n in rows if n.startswith("quadruped-")) == sorted(
        f"quadruped-tiny-s{seed}-none" for seed in ROBOT_SEEDS
    )
    fulls, recency = [], []
    for seed in ROBOT_SEEDS:
        run_dir = robot_runs[(seed, "none")]
        s = read(run_dir / "summary.json")
        by_order, steps = s["steps_by_order"], s["steps_by_variant"]["ws0bs0"]
        fulls.append(steps)
        recency.append(by_order["recency"])
        row = rows[f"quadruped-tiny-s{seed}-none"]
        assert row[3] == sci(steps)
        assert row[4] == f"{100 * (1 - by_order['recency'] / steps):.1f} %"
        assert row[8:10] == [
            f"{100 * (1 - by_order[k] / steps):.1f} %" for k in ("hindsight", "floor")
        ]
        assert row[10:12] == [
            f"{by_order['recency'] / by_order[k]:.3f}" for k in ("hindsight", "floor")
        ]
        # the per-run report's pruner table, rule by rule
        per_run = summary_text(load_run(run_dir)).splitlines()
        pruners = [cells_of(line) for line in per_run if line.strip().startswith("| safe")]
        pruners += [
            cells_of(line) for line in per_run if line.strip().startswith(("| median", "| halving"))
        ]
        assert [p[0] for p in pruners] == ["safe (ws1bs1)", "median", "halving"]
        assert row[12] == pruners[0][1]  # children
        assert row[13:16] == [f"{p[3]} / {p[4]}" for p in pruners]
    assert pooled[3] == sci(sum(fulls))
    assert pooled[4] == f"{100 * (1 - sum(recency) / sum(fulls)):.1f} %"
    # per training-set size n: the steps from the (n - 1)-th conquest to the n-th (or the end)
    stages = text[text.index("By training-set size n") :]
    stages = stages[: stages.index("\n\n", stages.index("| n |"))]
    rows = {int(cells_of(line)[0]): cells_of(line) for line in stages.splitlines()[4:]}
    spent, kept = {}, {}
    for seed in ROBOT_SEEDS:
        s = read(robot_runs[(seed, "none")] / "summary.json")
        points = [*s["conquered"], s]
        for n, (a, b) in enumerate(zip([None, *points], points, strict=False), 1):
            full = b["steps_by_variant"]["ws0bs0"] - (a["steps_by_variant"]["ws0bs0"] if a else 0)
            if full:
                spent.setdefault(n, []).append(full)
                kept.setdefault(n, []).append(
                    b["steps_by_order"]["recency"] - (a["steps_by_order"]["recency"] if a else 0)
                )
    assert sorted(rows) == sorted(spent)
    for n, row in rows.items():
        assert row[1:4] == [
            str(len(spent[n])),
            sci(sum(spent[n])),
            f"{100 * (1 - sum(kept[n]) / sum(spent[n])):.1f} %",
        ]


def test_the_campaign_report_has_table2_fig5_fig6_and_success_rates(campaign_reports):
    full, *_ = campaign_reports
    out = full / "report"
    text = (out / "report.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert lines[0].startswith("# Cost of shaping per stopping variant")
    assert "source: campaign campaign.json (plan_sha256 c0ffeec0ffeec0ff): 5 runs, 4 done" in text
    assert "left out: 1 run not done yet (pending 1)" in text
    assert "| quadruped | 4 | 2 | 50 % | both 1/2, none 1/2 |" in text
    steps = text[text.index("Table II, cumulative steps") : text.index("Mean cumulative steps")]
    cpu = text[text.index("Table II, cumulative CPU") : text.index("![Fig. 5: quadruped]")]
    rows = [line for line in steps.splitlines() if line.startswith("| ws")]
    assert [row.split(" ")[1] for row in rows] == list(VARIANTS)
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "2" and cells[2].startswith("k = 6 (2 runs): ")
        assert " k^2 " in cells[5] and 0.0 <= float(cells[6]) <= 1.0
        assert cells[9] in CALLS.values()
    assert [line.split(" ")[1] for line in cpu.splitlines() if line.startswith("| ws")] == [
        "ws0bs0", "ws1bs1",
    ]  # fmt: skip
    assert "| runs that conquered k | 2 | 2 | 2 | 2 | 2 | 2 | 1 | 1 | 1 | 1 | 1 | 1 |" in text
    assert "the curves end at k = 6: fewer than 2 runs conquered more" in text
    points = text[text.index("Mean cumulative steps") : text.index("Table II, cumulative CPU")]
    tables = [read(full / "runs" / f"quadruped-tiny-s{s}-both" / COST_FILE) for s in ROBOT_SEEDS]
    for v in VARIANTS:  # Fig. 5's points: the mean over the runs that conquered k
        curves = [t["conquered"]["steps"][v] for t in tables]
        means = [np.mean([c[k] for c in curves if len(c) > k]) for k in range(6)]
        assert f"| {v} | " + " | ".join(map(sci, means)) + " |" in points
    assert "- quadruped: a2 is " in text
    assert "steps and Fig. 6: one run per seed (2 of 4 runs" in text
    fig6 = text[text.index("## Fig. 6") :]
    assert "| 1 | 1.000 (1 task) | 1.000 (2 runs) |" in fig6
    assert "linear fit: " in fig6 and "quadratic fit: " in fig6 and "r^2 = " in fig6
    for stem in ("fig5-quadruped", "fig6"):
        assert (out / f"{stem}.png").read_bytes()[:4] == b"\x89PNG"
        assert (out / f"{stem}.svg").read_text().rstrip().endswith("</svg>")
        assert f"]({stem}.png)" in text


def test_the_campaign_report_has_one_row_per_run_with_its_whole_run_savings(campaign_reports):
    full, *_ = campaign_reports
    text = (full / "report" / "report.md").read_text(encoding="utf-8")
    text = text[: text.index("Saved against saveable")]  # the runs' rows come before it
    rows = {
        row.split(" | ")[0][2:]: [c.strip() for c in row.strip("|").split("|")]
        for row in text.splitlines()
        if row.startswith("| quadruped-tiny-s")
    }
    assert sorted(rows) == sorted(f"quadruped-tiny-s{s}-{m}" for s, m in ROBOT_RUNS)
    for name, cells in rows.items():
        s = read(full / "runs" / name / "summary.json")
        steps, envs = s["steps_by_variant"], s["envs_by_variant"]
        assert cells[1:4] == [str(s["seed"]), s["stopping"], str(len(s["conquered"]))
                              + (" (all)" if s["success"] else "")]  # fmt: skip
        best = np.array([m["fitness"] for m in read(full / "runs" / name / "best.json")]).max(0)
        assert cells[4] == ", ".join(
            f"{n} {b:.3f}" for n, b in zip(s["objective_names"], best, strict=True)
        )
        assert cells[5:7] == [str(s["evaluations"]), s["stop_reason"]]
        cpu = round(s["cpu_s"], 3)  # as cost.json keeps it
        assert cells[9] == f"{1e6 * cpu / s['steps_simulated']:.0f}"  # CPU us per step
        saved = [f"{100 * (1 - steps[v] / steps['ws0bs0']):.1f} %" for v in VARIANTS[1:]]
        assert cells[10:13] == saved  # ws1bs0, ws0bs1, ws1bs1
        assert cells[13:] == [f"{envs[v] / s['evaluations']:.2f}" for v in ("ws0bs0", "ws1bs1")]
    # a run with stopping and its seed's run without record the same counterfactuals
    for seed in ROBOT_SEEDS:
        a, b = rows[f"quadruped-tiny-s{seed}-none"], rows[f"quadruped-tiny-s{seed}-both"]
        assert a[10:] == b[10:] and float(a[12].split()[0]) > 0


def test_several_run_dirs_get_the_same_tables_and_per_run_reports(robot_runs, tmp_path):
    dirs = [robot_runs[k] for k in ROBOT_RUNS]
    res = evo("report", *map(str, dirs), "--out", str(tmp_path / "out"), timeout=300)
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "out" / "report.md").read_text(encoding="utf-8")
    assert "source: 4 run directories: 4 runs, 4 done and reported" in text
    assert (tmp_path / "out" / dirs[0].name / "fig3.png").exists()
    assert (tmp_path / "out" / "fig5-quadruped.png").exists()
    # without their event logs: no figures of their own, the same tables from cost.json
    bare = []
    for d in dirs:
        (tmp_path / "bare" / d.name).mkdir(parents=True)
        for name in ("summary.json", "config.json", COST_FILE):
            shutil.copy(d / name, tmp_path / "bare" / d.name / name)
        bare.append(tmp_path / "bare" / d.name)
    # and one still running: its directory has no summary yet, and is left out, counted
    running = tmp_path / "bare" / "running"
    running.mkdir()
    shutil.copy(dirs[0] / "config.json", running / "config.json")
    # and one paused: its summary so far says interrupted (--resume continues it)
    paused = tmp_path / "bare" / "paused"
    paused.mkdir()
    shutil.copy(dirs[0] / "config.json", paused / "config.json")
    so_far = json.loads((dirs[0] / "summary.json").read_text())
    (paused / "summary.json").write_text(json.dumps({**so_far, "stop_reason": "interrupted"}))
    res2 = evo(
        "report", *map(str, [*bare, running, paused]), "--out", str(tmp_path / "out2"),
        timeout=300,
    )  # fmt: skip
    assert res2.returncode == 0, res2.stderr
    assert f"{bare[0]}: no events.jsonl, no figures of its own" in res2.stdout
    text2 = (tmp_path / "out2" / "report.md").read_text(encoding="utf-8")
    assert "source: 6 run directories: 6 runs, 4 done and reported" in text2
    assert "left out: 2 runs not done yet (unfinished 2)" in text2
    kept = [line for line in body(text2) if not line.startswith(("source:", "left out:"))]
    assert [line for line in body(text) if not line.startswith("source:")] == kept


def test_a_campaign_of_symreg_and_robot_runs_gets_fig7_beside_table2(
    robot_runs, tiny_pairs, tmp_path
):
    root = make_campaign(tmp_path / "c", {(11, "both"): robot_runs[(11, "both")]}, pending=0)
    index = read(root / "campaign.json")
    for d in tiny_pairs[1]:
        shutil.copytree(d, root / "runs" / d.name)
        index["runs"].append({"name": d.name, "dir": f"runs/{d.name}", "status": "done"})
    (root / "campaign.json").write_text(json.dumps(index))
    res = evo("report", str(root), timeout=300)
    assert res.returncode == 0, res.stderr
    text = (root / "report" / "report.md").read_text(encoding="utf-8")
    assert "note: symreg: 4 runs, Fig. 7 in fig7.txt" in text
    assert "## quadruped" in text and "undecided (one run)" in text
    fig7 = (root / "report" / "fig7.txt").read_text(encoding="utf-8")
    assert "exactness: all 2 pairs have equal front_history_sha256" in fig7
    assert (root / "runs" / tiny_pairs[1][0].name / COST_FILE).exists()


@pytest.mark.parametrize(
    "case",
    [
        "not json", "no runs", "entry", "run dir missing", "none done", "foreign cost",
        "bad pruners", "bad orders",
    ],
)  # fmt: skip
def test_bad_campaigns_exit_2_with_one_line(robot_runs, tmp_path, case):
    root = make_campaign(tmp_path / "c", {(11, "none"): robot_runs[(11, "none")]})
    index = read(root / "campaign.json")
    run_dir = root / "runs" / "quadruped-tiny-s11-none"
    if case == "not json":
        (root / "campaign.json").write_text('{"runs": [', encoding="utf-8")
    elif case == "no runs":
        (root / "campaign.json").write_text(json.dumps({"plan": {}}))
    elif case == "entry":
        index["runs"][0].pop("dir")
        (root / "campaign.json").write_text(json.dumps(index))
    elif case == "run dir missing":
        shutil.rmtree(run_dir)
    elif case == "none done":
        index["runs"][0]["status"] = "running"
        (root / "campaign.json").write_text(json.dumps(index))
    elif case == "foreign cost":
        shutil.copy(robot_runs[(3, "none")] / COST_FILE, run_dir / COST_FILE)
        (run_dir / "events.jsonl").unlink()
    elif case in ("bad pruners", "bad orders"):
        table = read(run_dir / COST_FILE)
        if case == "bad pruners":
            table["pruners"][1]["innocents_convicted"] = -1
        else:
            table["steps_by_order"]["floor"] = "many"
        (run_dir / COST_FILE).write_text(json.dumps(table))
        (run_dir / "events.jsonl").unlink()
    needle = {
        "not json": "campaign.json: unreadable (JSONDecodeError",
        "no runs": "campaign.json: not a campaign index (no runs list)",
        "entry": "campaign.json: run 1 is not an object with a name and a dir",
        "run dir missing": "quadruped-tiny-s11-none: run directory missing (run "
        "quadruped-tiny-s11-none is done in",
        "none done": "campaign.json: no run is done yet (pending 1, running 1)",
        "foreign cost": "cost.json: its front_history_sha256 is not summary.json's",
        "bad pruners": "cost.json: pruners: row 'median': a count is not a whole number >= 0",
        "bad orders": "cost.json: steps_by_order is not a number for each order",
    }[case]
    res = evo("report", str(root), timeout=120)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (root / "report").exists()


def test_a_count_of_one_takes_the_singular():
    assert [counted(n, "run") for n in (0, 1, 2)] == ["0 runs", "1 run", "2 runs"]


def test_successful_only_averages_the_runs_that_conquered_every_environment():
    """The paper's mean is over its successful runs: every k then over the same runs. Two
    runs conquer all 12, two stall early and dear; the default mean at k = 2 holds all four."""

    def run(seed, per_k, n):
        steps = [per_k * k for k in range(1, n + 1)]
        return RunCosts(f"s{seed}", shaping_table(seed, {v: steps for v in VARIANTS}))

    runs = [run(1, 100.0, 12), run(2, 120.0, 12), run(3, 900.0, 2), run(4, 800.0, 3)]
    (group,) = group_tasks(runs)
    every = task_result(group).curves[("ws1bs1", "steps")]
    assert list(every.reached[:3]) == [4, 4, 3]
    paper = task_result(group, curve_runs=CurveRuns(successful_only=True))
    c = paper.curves[("ws1bs1", "steps")]
    assert c.runs == ("s1", "s2") and len(c.k) == 12 and set(c.reached) == {2}
    assert np.allclose(c.mean, 110.0 * c.k)
    assert "only the 2 successful runs of 4" in " ".join(paper.notes)
    # no run succeeded: no curves, said so, and the text is still written
    (stuck,) = group_tasks(runs[2:])
    none = task_result(stuck, curve_runs=CurveRuns(successful_only=True))
    assert not none.curves
    text = shaping_text(Sources("test", runs[2:], {}, 2), [none], None, "evo report x")
    assert "none of the runs they average conquered anything" in text
