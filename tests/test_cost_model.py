"""The cost model: the per-epoch rows of a real tiny quadruped run against its totals, the
Kaplan-Meier estimator and the slope of m_k on hand-made data with known answers (censoring
included), C(K) from the rows against the measured cost, and `evo report` over the committed
`medium` quadruped campaigns reproducing the slope the issue reads off them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_runner import evo, evo_all
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.cost_model import (
    conquest_times,
    cost_check,
    kaplan_meier,
    km_median,
    least_squares_slope,
    median_ratios,
    per_k_table,
    run_rows,
    run_slope,
    survival_band,
    task_cost_model,
    variant_slopes,
)
from evo_iupg.master.analysis.cost_report import COST_MODEL_FILE
from evo_iupg.master.analysis.costs import (
    COST_FILE,
    checked_shaping_table,
    load_run_costs,
    write_cost_table,
)
from evo_iupg.master.analysis.epochs import FrontReplay, epoch_rows
from evo_iupg.master.analysis.shaping import group_tasks, task_result
from evo_iupg.master.analysis.sources import load_campaigns
from evo_iupg.master.analysis.stats import student_t_quantile, t_interval

DATA = Path(__file__).resolve().parent.parent / "docs" / "data"
CAMPAIGNS = [
    DATA / name for name in ("campaign_medium", "campaign_medium_more", "campaign_medium_steps")
]


def read(path):
    return json.loads(Path(path).read_text(encoding="utf-8"))


def events_of(run_dir):
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


# ------------------------------------------------------------ Kaplan-Meier, by hand
def test_kaplan_meier_without_censoring_is_the_empirical_survival():
    s = kaplan_meier([3, 1, 5, 2, 4], [True] * 5)
    assert s.times.tolist() == [1, 2, 3, 4, 5]
    assert s.at_risk.tolist() == [5, 4, 3, 2, 1]
    assert np.allclose(s.survival, [0.8, 0.6, 0.4, 0.2, 0.0])
    # Greenwood: sum of d / (n (n - d)) = 1/20, + 1/12, + 1/6, + 1/2
    assert np.allclose(s.greenwood[:4], np.cumsum([1 / 20, 1 / 12, 1 / 6, 1 / 2]))
    m = km_median(s)
    assert m.median == 3 and (m.subjects, m.observed) == (5, 5)
    # the band at S = 0.6: 0.6 ** exp(+-1.96 sqrt(2/15) / |log 0.6|)
    lo, hi = survival_band(s)
    spread = 1.959964 * math.sqrt(1 / 20 + 1 / 12) / abs(math.log(0.6))
    assert lo[1] == pytest.approx(0.6 ** math.exp(spread), rel=1e-6)
    assert hi[1] == pytest.approx(0.6 ** math.exp(-spread), rel=1e-6)
    # the interval of the median: the order statistics x(1) and x(5) (n = 5, about 94 %)
    assert (m.lo, m.hi) == (1, 5)


def test_kaplan_meier_of_the_6mp_remission_times_is_the_textbooks():
    """Freireich's 6-MP group (21 patients, 12 censored): the survival and Greenwood standard
    errors every survival textbook prints, the median 23 weeks, its log-log interval from 13
    weeks with no upper end (R: survfit(..., conf.type = "log-log"))."""
    times = [6, 6, 6, 6, 7, 9, 10, 10, 11, 13, 16, 17, 19, 20, 22, 23, 25, 32, 32, 34, 35]
    seen = [1, 1, 1, 0, 1, 0, 1, 0, 0, 1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0]
    s = kaplan_meier(times, [bool(x) for x in seen])
    assert s.times.tolist() == [6, 7, 10, 13, 16, 22, 23]
    assert s.at_risk.tolist() == [21, 17, 15, 12, 11, 7, 6]  # the censored at 6 is at risk at 6
    survival = [0.8571, 0.8067, 0.7529, 0.6902, 0.6275, 0.5378, 0.4482]
    assert np.round(s.survival, 4).tolist() == survival
    se = s.survival * np.sqrt(s.greenwood)
    assert np.round(se, 4).tolist() == [0.0764, 0.0869, 0.0963, 0.1068, 0.1141, 0.1282, 0.1346]
    m = km_median(s)
    assert (m.median, m.lo, m.hi) == (23, 13, None)
    assert (m.subjects, m.observed) == (21, 9)
    assert s.at(5.9) == 1.0 and s.at(6) == s.at(6.9) == pytest.approx(18 / 21)


def table(name, conquered, totals, sizes=(1, 2, 3), genomes=(40, 40, 40), envs=None):
    """A cost table holding what the cost model reads: conquests (cumulative steps per
    variant), the run's whole steps per variant, environments per genome."""
    envs = envs or {v: [g * k for g, k in zip(genomes, sizes, strict=True)] for v in VARIANTS}
    return name, {
        "conquered": {"steps": {v: list(conquered) for v in VARIANTS}},
        "steps_by_variant": dict.fromkeys(VARIANTS, totals),
        "envs_by_variant": dict.fromkeys(VARIANTS, sum(envs["ws0bs0"])),
        "config": {"steps_per_env": 10},
        "envs_per_genome": {
            "training_set_size": list(sizes),
            "genomes": list(genomes),
            "envs_by_variant": envs,
        },
    }


def rows_of(*tables):
    return [run_rows(name, t) for name, t in tables]


def test_runs_that_never_conquer_k_are_censored_at_their_end_not_left_out():
    runs = rows_of(
        table("a", [5, 10], 12),
        table("b", [6, 20], 25),
        table("c", [7], 30),  # never conquered 2: censored at its end, 30
        table("d", [8], 40),
    )
    times, seen = conquest_times(runs, 2, "ws1bs1")
    assert times == [10, 20, 30, 40] and seen == [True, True, False, False]
    s = kaplan_meier(times, seen)
    assert np.allclose(s.survival, [0.75, 0.5])
    assert km_median(s).median == 20
    # left out instead, the two conquests alone would put the median at 10
    assert km_median(kaplan_meier([10, 20], [True, True])).median == 10
    # k = 1: every run conquered it
    assert km_median(kaplan_meier(*conquest_times(runs, 1, "ws1bs1"))).median == 6
    # when most runs end, censored, before conquering k, the median is not reached
    late = rows_of(
        table("a", [5, 40], 41),
        *(table(n, [6], c) for n, c in zip("bcd", (50, 60, 70), strict=True)),
    )
    assert km_median(kaplan_meier(*conquest_times(late, 2, "ws1bs1"))).median is None
    # and the last run at risk conquering k takes the survival to 0 there
    last = rows_of(table("a", [5, 100], 101), table("b", [6], 50), table("c", [7], 60))
    assert km_median(kaplan_meier(*conquest_times(last, 2, "ws1bs1"))).median == 100


def test_a_run_censored_at_an_events_time_is_at_risk_at_it():
    s = kaplan_meier([2, 2, 4], [True, False, True])
    assert s.at_risk.tolist() == [3, 1] and np.allclose(s.survival, [2 / 3, 0.0])


@pytest.mark.parametrize(
    "times, seen, needle",
    [([1, 2], [True], "2 times but 1 observed flags"), ([1, math.nan], [True, True], "finite")],
)
def test_bad_input_to_kaplan_meier_is_one_line(times, seen, needle):
    with pytest.raises(BadInput, match=needle):
        kaplan_meier(times, seen)


def test_the_median_ratio_is_each_variant_over_no_stopping():
    from evo_iupg.master.analysis.cost_model import Median

    def med(x):
        return Median(x, None, None, 3, 3)

    ratios = median_ratios(
        {"ws0bs0": [med(10.0), med(None)], "ws1bs0": [med(5.0), med(3.0)],
         "ws0bs1": [med(8.0), med(None)], "ws1bs1": [med(4.0), med(2.0)]}
    )  # fmt: skip
    assert ratios["ws1bs1"] == [0.4, None] and ratios["ws0bs1"] == [0.8, None]
    assert ratios["ws0bs0"] == [1.0, None]


# ------------------------------------------------------------------- slopes, by hand
def test_the_slope_is_over_the_sizes_with_enough_genomes():
    sizes = (1, 2, 3, 4, 5)
    genomes = (100, 50, 30, 40, 29)  # size 5 has too few: its outlier is left out
    m = (0.5 + 0.25 * np.array(sizes)).tolist()
    m[-1] = 40.0
    envs = {v: [g * x for g, x in zip(genomes, m, strict=True)] for v in VARIANTS}
    [run] = rows_of(table("a", [1], 2, sizes, genomes, envs))
    assert run_slope(run, "ws1bs1") == pytest.approx(0.25)
    assert run_slope(run, "ws1bs1", min_children=29) > 1  # the outlier counted
    # fewer than three counted sizes: no slope
    assert run_slope(run, "ws1bs1", min_children=45) is None
    assert run_slope(run, "ws1bs1", min_children=45, min_sizes=2) == pytest.approx(0.25)
    assert least_squares_slope([1, 2, 3], [1, 3, 2]) == pytest.approx(0.5)
    with pytest.raises(BadInput):
        least_squares_slope([2, 2], [1, 3])


def test_the_mean_slope_over_runs_has_a_t_interval():
    runs = []
    for name, b in (("a", 0.2), ("b", 0.3), ("c", 0.4)):
        m = [1 + b * (k - 1) for k in (1, 2, 3)]
        envs = {v: [40 * x for x in m] for v in VARIANTS}
        runs.append(run_rows(*table(name, [1], 2, envs=envs)))
    runs.append(run_rows(*table("short", [1], 2, (1, 2), (40, 40), None)))  # two sizes
    s = variant_slopes(runs, "ws1bs1")
    assert s.per_run == pytest.approx({"a": 0.2, "b": 0.3, "c": 0.4})
    half = 4.302652729911275 * 0.1 / math.sqrt(3)  # t(2) at 0.975, sd 0.1
    assert s.mean.n == 3 and s.mean.mean == pytest.approx(0.3)
    assert (s.mean.lo, s.mean.hi) == pytest.approx((0.3 - half, 0.3 + half))
    assert s.sd == pytest.approx(0.1)
    assert student_t_quantile(0.975, 2) == pytest.approx(4.302652729911275)
    one = t_interval([0.5])
    assert one.mean == 0.5 and math.isnan(one.lo) and one.n == 1


def test_the_per_k_table_pools_by_genomes_and_averages_over_runs():
    a = run_rows(*table("a", [1, 2], 3, (1, 2), (30, 90), {v: [30, 90 * 2] for v in VARIANTS}))
    b = run_rows(*table("b", [1], 3, (1, 2), (40, 10), {v: [40, 10 * 1] for v in VARIANTS}))
    rows = per_k_table([a, b])
    k2 = rows[1]
    assert k2["k"] == 2 and k2["runs_at_k"] == 2 and k2["genomes_pooled"] == 100
    # b evaluated only 10 genomes at k = 2: out of the mean over runs, in the pooled rate
    assert k2["m"]["ws1bs1"]["mean"] == 2.0 and k2["m"]["ws1bs1"]["runs"] == 1
    assert k2["m"]["ws1bs1"]["pooled"] == pytest.approx((180 + 10) / 100)
    # E_k over the runs that conquered k: only a conquered 2
    assert k2["genomes"]["mean"] == 90 and k2["genomes"]["runs"] == 1
    assert rows[0]["genomes"]["mean"] == 35 and rows[0]["genomes"]["runs"] == 2


# --------------------------------------------------- per-epoch rows of a real run
@pytest.fixture(scope="module")
def tiny_pair(tmp_path_factory):
    """A real tiny quadruped run without and with stopping (serial, deterministic), each with
    its cost.json."""
    root = tmp_path_factory.mktemp("cost-model")
    dirs = {mode: root / f"q-{mode}" for mode in ("none", "both")}
    done = evo_all(
        *(
            ["run", "quadruped", "--preset", "tiny", "--workers", "0", "--deterministic",
             "--seed", "3", "--stopping", mode, "--quiet", "--out", str(out),
             "--set", "budget.evaluations=160"]
            for mode, out in dirs.items()
        )
    )  # fmt: skip
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    for out in dirs.values():
        write_cost_table(out)
    return dirs


def assert_rows_sum_to_totals(run_dir, epochs=4):
    t, s = read(run_dir / COST_FILE), read(run_dir / "summary.json")
    e = t["epochs"]
    assert len(e["k"]) >= epochs and e["k"] == list(range(1, len(e["k"]) + 1))
    assert sum(e["evaluations"]) == s["evaluations"]
    assert sum(e["steps_simulated"]) == s["steps_simulated"]
    reevals = sum(e["evaluations"]) - sum(e["genomes"])
    assert reevals > 0
    steps_per_env = t["config"]["steps_per_env"]
    for v in VARIANTS:
        steps = sum(e["steps_by_variant"][v]) + sum(e["stale_steps_by_variant"][v])
        assert steps + reevals * steps_per_env == s["steps_by_variant"][v]
        envs = sum(e["envs_by_variant"][v]) + sum(e["stale_envs_by_variant"][v])
        assert envs + reevals == s["envs_by_variant"][v]
    return t, s, e


def test_the_per_epoch_rows_sum_to_the_runs_totals(tiny_pair):
    for d in tiny_pair.values():
        t, s, e = assert_rows_sum_to_totals(d)
        assert not any(sum(x) for x in e["stale_steps_by_variant"].values())  # serial
        # the run's own variant is what it simulated; Fig. 6's counts are the same rows
        reevals = (sum(e["evaluations"]) - sum(e["genomes"])) * t["config"]["steps_per_env"]
        assert sum(e["steps_by_variant"][t["variant"]]) + reevals == s["steps_simulated"]
        envs = t["envs_per_genome"]
        for v in VARIANTS:
            by_size = dict(zip(e["k"], e["envs_by_variant"][v], strict=True))
            assert [by_size[n] for n in envs["training_set_size"]] == envs["envs_by_variant"][v]
        events = events_of(d)
        children = [x for x in events if x["type"] == "evaluation" and x["kind"] == "child"]
        assert sum(e["children"]) == len(children) > 0
        # the front when the run ended is its best.json
        front = np.array([m["fitness"] for m in read(d / "best.json")])
        assert e["front_best"][-1] == front.max(axis=0).tolist() == t["front_best"]
        assert e["front_min"][-1] == front.min(axis=0).tolist()
        assert e["front_mean"][-1] == pytest.approx(front.mean(axis=0).tolist())
        assert e["front_size"][-1] == len(front)
        levels = np.array([e["front_best"], e["front_mean"], e["front_min"]])
        assert np.all(levels[0] >= levels[1]) and np.all(levels[1] >= levels[2])
    # the exactness invariant: the run without stopping counted what the other simulated
    none, both = (read(tiny_pair[m] / COST_FILE)["epochs"] for m in ("none", "both"))
    for key in ("k", "evaluations", "genomes", "children", "envs_by_variant", "steps_by_variant",
                "front_best", "front_min"):  # fmt: skip
        assert none[key] == both[key], key
    assert none["steps_simulated"] != both["steps_simulated"]


def test_the_rows_of_a_distributed_run_sum_to_its_totals(tmp_path):
    """Two workers: results of an earlier epoch arrive and are discarded, and stops are void;
    their steps and every variant's cost are in the rows."""
    out = tmp_path / "q"
    res = evo("run", "quadruped", "--preset", "tiny", "--workers", "2", "--seed", "5", "--quiet",
              "--set", "budget.evaluations=200", "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    write_cost_table(out)
    # how far a distributed run gets varies with the order results arrive in: two epochs at least
    t, s, _ = assert_rows_sum_to_totals(out, epochs=2)
    run = run_rows("q", t)
    for v in VARIANTS:
        check = cost_check(run, v)
        assert check["modelled"] == check["measured"]
        assert check["end_modelled"] == s["steps_by_variant"][v]


def test_the_front_replayed_from_the_events_is_the_logged_one(tiny_pair):
    events = events_of(tiny_pair["both"])
    replay = FrontReplay()
    sizes = []
    for e in events:
        replay.take(e)
        if e["type"] == "evaluation":
            sizes.append((len(replay.front), e["front_size"]))
        if e["type"] == "front_rebuilt":
            assert len(replay.front) == len(e["members"])
    assert sizes and all(a == b for a, b in sizes)
    # the rows' front at each conquest is the front then
    rows = read(tiny_pair["both"] / COST_FILE)["epochs"]
    at_conquest = []
    front = FrontReplay()
    for e in events:
        front.take(e)
        if e["type"] == "shaping":
            at_conquest.append(front.matrix().max(axis=0).tolist())
    assert rows["front_best"][: len(at_conquest)] == at_conquest


def test_the_cost_model_reproduces_the_measured_cost_from_the_rows(tiny_pair):
    t = read(tiny_pair["both"] / COST_FILE)
    run = run_rows("both", t)
    assert run.has_epochs
    for v in VARIANTS:
        check = cost_check(run, v)
        assert check["modelled"] == check["measured"] == t["conquered"]["steps"][v]
        assert check["end_modelled"] == check["end_measured"] == t["steps_by_variant"][v]
    # from envs_per_genome alone (a table from before the rows) the model is approximate:
    # no re-evaluations, the run's mean steps per environment
    old = {**t}
    del old["epochs"]
    approx = cost_check(run_rows("old", old), "ws1bs1")
    assert approx["end_modelled"] == pytest.approx(approx["end_measured"], rel=0.2)
    assert approx["end_modelled"] != approx["end_measured"]


def hand_events():
    """A few events of a distributed run: a stale result and a void stop between results."""

    def ev(job, kind, size, cum, slot, fitness, joined, fd=None, envs=(0,)):
        return {"type": "evaluation", "kind": kind, "training_set_size": size, "genome_id": job,
                "slot": slot, "envs": list(envs), "first_dominated": fd, "fitness": fitness,
                "joined_front": joined, "steps_simulated": cum, "front_size": 1}  # fmt: skip

    return [
        {"type": "start", "training_set": [0]},
        ev(0, "init", 1, 10, 0, [0.5, 0.5], True),
        ev(1, "child", 1, 14, 1, [0.2, 0.2], False, fd=[0, 4]),
        {"type": "shaping", "k": 1, "steps": 14},
        {"type": "new_environment", "k": 2, "epoch": 1, "env": 1},
        {
            "type": "dropped_result",
            "reason": "stale epoch",
            "steps_simulated": 7,
            "envs": [0],
            "first_dominated": [0, 7],
        },
        {"type": "dropped_result", "reason": "duplicate", "steps_simulated": 2},
        ev(0, "reeval", 2, 33, 0, [0.5, 0.5], False, envs=(1,)),
        {"type": "front_rebuilt", "epoch": 1, "members": [{"genome_id": 0, "fitness": [0.4, 0.6]}]},
        {"type": "void_stop", "job_id": 9, "base": 0, "steps_simulated": 3},
        ev(2, "child", 2, 52, 1, [0.5, 0.3], True, envs=(1, 0)),
    ]


def test_discarded_results_count_toward_their_epochs_steps():
    rows = epoch_rows(hand_events(), steps_per_env=10)
    assert rows["k"] == [1, 2]
    assert (
        rows["evaluations"] == [2, 2] and rows["genomes"] == [2, 1] and rows["children"] == [1, 1]
    )
    assert rows["steps_simulated"] == [14, 7 + 2 + 10 + 3 + 16]
    assert sum(rows["steps_simulated"]) == 52  # the last cumulative count, and no more
    # the stale result is accounted in every variant where it arrived; the duplicate in none
    assert rows["stale_steps_by_variant"]["ws1bs1"] == [0, 7]
    assert rows["stale_steps_by_variant"]["ws0bs0"] == [0, 10]
    assert rows["stale_envs_by_variant"]["ws0bs1"] == [0, 1]
    assert rows["envs_by_variant"]["ws1bs1"] == [2, 2]
    assert rows["steps_by_variant"]["ws1bs1"] == [14, 20]
    assert rows["steps_by_variant"]["ws0bs0"] == [20, 20]
    # at k = 1's conquest the front held genome 0; at the end the rebuilt front and genome 2
    assert rows["front_best"] == [[0.5, 0.5], [0.5, 0.6]]
    assert rows["front_min"] == [[0.5, 0.5], [0.4, 0.3]] and rows["front_size"] == [1, 2]
    # events without where each bound was dominated make no rows
    bare = [{k: v for k, v in e.items() if k != "first_dominated"} for e in hand_events()]
    assert epoch_rows(bare, steps_per_env=10) is None


def test_cost_files_with_and_without_rows_load_and_bad_rows_are_one_line(tiny_pair, tmp_path):
    # a committed cost.json of the medium campaign (no rows) loads as it stands
    committed = CAMPAIGNS[0] / "runs" / "quadruped-medium-s1-both"
    old = load_run_costs(committed, cache=False)
    assert "epochs" not in old and run_rows("s1", old) is not None
    t = read(tiny_pair["both"] / COST_FILE)
    assert checked_shaping_table(t, "x")["epochs"] == t["epochs"]
    bad = json.loads(json.dumps(t))
    bad["epochs"]["steps_by_variant"]["ws0bs1"] = [1]
    with pytest.raises(BadInput, match="epochs' steps_by_variant lacks"):
        checked_shaping_table(bad, "x")
    bad = json.loads(json.dumps(t))
    bad["epochs"]["front_best"][0] = ["high"]
    with pytest.raises(BadInput, match="front levels"):
        checked_shaping_table(bad, "x")


def test_the_model_of_a_run_with_rows_has_its_steps_and_front_per_k(tiny_pair):
    tables = [(m, read(d / COST_FILE)) for m, d in tiny_pair.items()]
    model = task_cost_model(tables[1:], min_children=1, min_sizes=2)
    assert model["sources"] == ["epochs"] and model["runs"] == 1
    row = model["per_k"][0]
    assert {"evaluations", "steps_per_genome", "front"} <= row.keys()
    run = model["per_run"]["both"]
    t = tables[1][1]
    i = t["epochs"]["k"].index(row["k"])
    if t["epochs"]["genomes"][i]:
        assert run["steps_per_genome"]["ws1bs1"][i] == pytest.approx(
            t["epochs"]["steps_by_variant"]["ws1bs1"][i] / t["epochs"]["genomes"][i]
        )
    assert row["front"]["front_best"] == t["epochs"]["front_best"][i]
    json.dumps(model, allow_nan=False)


# ---------------------------------------------------- the committed medium campaigns
def quadruped_model():
    runs = load_campaigns(CAMPAIGNS).runs
    [group] = [g for g in group_tasks([r for r in runs if r.shaping]) if g.label == "quadruped"]
    result = task_result(group)
    return task_cost_model([(r.name, r.table) for r in result.seed_runs])


def test_the_committed_quadruped_runs_give_the_issues_slope():
    model = quadruped_model()
    assert model["runs"] == 23 and model["sources"] == ["envs_per_genome"]
    v = model["variants"]["ws1bs1"]
    assert v["runs"] == 20 and 0.55 <= v["slope_mean"] <= 0.68
    assert v["slope_ci"][0] < v["slope_mean"] < v["slope_ci"][1]
    assert 0.04 < v["slope_sd"] < 0.07
    assert min(v["slopes"].values()) > 0.5 and max(v["slopes"].values()) < 0.75
    line = v["pooled_line"]
    assert line["slope"] == pytest.approx(0.62, abs=0.01)
    assert line["intercept"] == pytest.approx(0.46, abs=0.01)
    # without between stopping every genome starts the whole set: slope 1 exactly
    assert model["variants"]["ws0bs0"]["slope_mean"] == pytest.approx(1.0)
    # stopping scales the cost to conquer k: both kinds cost about 0.6 of none's median
    km = model["kaplan_meier"]
    assert [m["conquered"] for m in km["ws0bs0"][:5]] == [23, 21, 17, 12, 9]
    assert all(m["runs"] == 23 for m in km["ws1bs1"])
    ratios = model["median_ratio"]["ws1bs1"][1:5]
    assert all(0.5 < r < 0.7 for r in ratios)


def test_evo_report_over_the_three_campaigns_writes_the_cost_model(tmp_path):
    out = tmp_path / "cm"
    res = evo("report", *map(str, CAMPAIGNS), "--out", str(out), timeout=300)
    assert res.returncode == 0, res.stderr
    model = read(out / COST_MODEL_FILE)
    v = model["tasks"]["quadruped"]["variants"]["ws1bs1"]
    assert v["runs"] == 20 and 0.55 <= v["slope_mean"] <= 0.68
    assert v == quadruped_model()["variants"]["ws1bs1"]
    text = (out / "report.md").read_text(encoding="utf-8")
    assert "## Cost model" in text and "### quadruped" in text
    assert "| ws1bs1 | 20 | 0.615 [0.591, 0.640] | 0.053 | 0.521-0.720 |" in text
    assert (out / "cost-model-quadruped.png").stat().st_size > 10_000
    assert "source: 3 campaigns" in text
    # a campaign beside a run directory is still refused, in one line
    res = evo("report", str(CAMPAIGNS[0]), str(CAMPAIGNS[0] / "runs" / "quadruped-medium-s1-both"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
