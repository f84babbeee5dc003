"""Across-run analysis: Fig. 5 / Table II on summaries with known cost curves; Fig. 7 on
synthetic cost tables of known shape and on real tiny symreg pairs through `evo report`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_runner import evo
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.master.analysis import (
    TABLE_KEYS,
    bootstrap_mean,
    checked_table,
    cost_table,
    fig7_results,
    fig7_text,
    load_cost_tables,
    mean_interval,
    pair_runs,
    poly_text,
    sci,
    shaping_costs,
    write_aggregate,
    write_fig7,
)
from evo_iupg.master.run import build, resolve_spec


def summary(costs_by_variant, task="quadruped"):
    n = len(next(iter(costs_by_variant.values())))
    conquered = [
        {"k": k + 1, "steps_by_variant": {v: costs_by_variant[v][k] for v in VARIANTS}}
        for k in range(n)
    ]
    return {"task": task, "conquered": conquered}


def test_quadratic_and_linear_costs_are_recognised():
    k = np.arange(1, 7, dtype=float)
    quad, lin = 50 * k**2 + 10 * k, 30 * k + 5
    runs = [
        summary({"ws0bs0": quad * s, "ws1bs0": quad * s, "ws0bs1": lin * s, "ws1bs1": lin * s})
        for s in (0.9, 1.1)
    ]
    costs = {c.variant: c for c in shaping_costs(runs)}
    none, both = costs["ws0bs0"], costs["ws1bs1"]
    assert np.allclose(none.mean_steps, quad) and np.allclose(both.mean_steps, lin)
    assert none.quadratic.r2 == pytest.approx(1.0) and none.linear.r2 < 0.99
    assert none.nonlinear_contribution == pytest.approx(50 / 60)
    assert abs(both.nonlinear_contribution) < 1e-9 and both.linear.r2 == pytest.approx(1.0)


def test_only_the_environments_every_run_reached_are_pooled():
    a = summary({v: [1.0, 2.0, 3.0, 4.0, 5.0] for v in VARIANTS})
    b = summary({v: [2.0, 4.0, 6.0] for v in VARIANTS})
    costs = shaping_costs([a, b])
    assert list(costs[0].k) == [1.0, 2.0, 3.0]
    assert np.allclose(costs[0].mean_steps, [1.5, 3.0, 4.5])


def test_bad_sets_of_runs_are_rejected(tmp_path):
    with pytest.raises(BadInput, match="at least 3"):
        shaping_costs([summary({v: [1.0, 2.0] for v in VARIANTS})])
    for name, task in (("a", "quadruped"), ("b", "arm")):
        (tmp_path / name).mkdir()
        s = summary({v: [1.0, 2.0, 3.0] for v in VARIANTS}, task)
        (tmp_path / name / "summary.json").write_text(json.dumps(s))
    with pytest.raises(BadInput, match="different tasks"):
        write_aggregate([tmp_path / "a", tmp_path / "b"], tmp_path / "out")
    with pytest.raises(BadInput, match="no such file"):
        write_aggregate([tmp_path / "missing"], tmp_path / "out")


def test_the_aggregate_writes_its_table_and_figure(tmp_path):
    k = np.arange(1, 6, dtype=float)
    for i in range(2):
        (tmp_path / f"r{i}").mkdir()
        s = summary({v: list((i + 1) * k**2) for v in VARIANTS})
        (tmp_path / f"r{i}" / "summary.json").write_text(json.dumps(s))
    paths = write_aggregate([tmp_path / "r0", tmp_path / "r1"], tmp_path / "out")
    assert (tmp_path / "out" / "table2.md").read_text().count("| ws") == 4
    assert (tmp_path / "out" / "fig5.png").read_bytes()[:4] == b"\x89PNG"
    assert len(paths) == 3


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
    with pytest.raises(BadInput, match="'within'"):
        checked_table({**base[0][1], "stopping": "within"}, "x.json")
    with pytest.raises(BadInput, match="cpu_s is not a list as long"):
        checked_table({**base[0][1], "cpu_s": [1.0]}, "x.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BadInput, match="no cost tables"):
        load_cost_tables([tmp_path / "empty"])


@pytest.fixture(scope="module")
def tiny_pairs(tmp_path_factory):
    """Real symreg runs: tiny preset, seeds 1 and 2, without and with stopping."""
    root = tmp_path_factory.mktemp("fig7")
    dirs = []
    for seed in (1, 2):
        for mode in ("none", "both"):
            out = root / f"s{seed}-{mode}"
            res = evo(
                "run", "symreg", "--preset", "tiny", "--seed", str(seed), "--workers", "0",
                "--deterministic", "--quiet", "--stopping", mode, "--out", str(out),
            )  # fmt: skip
            assert res.returncode == 0, res.stderr
            dirs.append(out)
    return root, dirs


def test_a_run_directory_becomes_the_campaigns_cost_table(tiny_pairs):
    _, dirs = tiny_pairs
    table = cost_table(dirs[0])
    assert tuple(table) == TABLE_KEYS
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
