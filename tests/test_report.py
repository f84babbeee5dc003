"""Run reports: figures and summary.txt from real run directories, and the series behind them."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from cli_runner import evo
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.report import (
    draw_fig3,
    envs_started,
    evaluations,
    fig3_series,
    generation_series,
    is_pareto,
    is_stopped,
    load_run,
    parse_event_lines,
    product_fitness,
    saved_percent,
    scalar_fitness,
    shaping_indices,
    steps_per_env_of,
    steps_per_genome,
    steps_without_within,
    window_stats,
    write_report,
)
from evo_iupg.master.run import resolve_spec, run_serial

SYNTHETIC = "synthetic:SyntheticTask"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def make_run(out: Path, task: str, sets: dict[str, str]) -> dict:
    spec = resolve_spec(task, "tiny", "both", None, sets, seed=3)
    return run_serial(spec, out, show_progress=False)


@pytest.fixture(scope="module")
def pareto_run(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("pareto") / "run"
    return out, make_run(out, SYNTHETIC, {"budget.evaluations": "200"})


@pytest.fixture(scope="module")
def symreg_run(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("symreg") / "run"
    return out, make_run(out, "symreg", {"generations": "3"})


def assert_images(paths: list[Path], stem: str) -> None:
    png = next(p for p in paths if p.name == f"{stem}.png")
    svg = next(p for p in paths if p.name == f"{stem}.svg")
    data = png.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC)
    text = svg.read_text(encoding="utf-8")
    assert text.lstrip().startswith("<?xml") and "<svg" in text and text.rstrip().endswith("</svg>")


# -------------------------------------------------------------- real run directories
def test_pareto_run_gets_fig3_and_summary(pareto_run):
    run_dir, summary = pareto_run
    paths = write_report(run_dir)
    assert [p.name for p in paths] == [
        *("fig3.png", "fig3.svg", "hypervolume.png", "hypervolume.svg", "front.png", "front.svg"),
        "summary.txt",
    ]
    assert all(p.parent == run_dir / "report" and p.stat().st_size > 0 for p in paths)
    assert_images(paths, "fig3")
    text = (run_dir / "report" / "summary.txt").read_text(encoding="utf-8")
    assert f"stop_reason: {summary['stop_reason']}" in text
    assert f"evaluations: {summary['evaluations']} " in text
    assert f"stopped evaluations: {summary['stopped_evaluations']}" in text
    assert summary["front_history_sha256"] in text
    assert "stopping: both" in text and "seed: 3" in text
    for entry in summary["conquered"]:
        assert (
            f"k={entry['k']}: at {entry['evaluations']} evaluations, {entry['steps']} steps" in text
        )
    base = summary["steps_by_variant"]["ws0bs0"]
    ws1bs1 = summary["steps_by_variant"]["ws1bs1"]
    assert f"ws1bs1: {ws1bs1} steps, saved {100 * (base - ws1bs1) / base:.1f}%" in text
    assert "malformed event lines skipped: 0" in text


def test_pareto_series_agree_with_the_summary(pareto_run):
    run_dir, summary = pareto_run
    events, bad = parse_event_lines((run_dir / "events.jsonl").read_text().splitlines())
    assert bad == 0 and is_pareto(events)
    series = fig3_series(events, population=12)
    assert len(series.x) == summary["evaluations"] == len(evaluations(events))
    # a shaping event is logged right after the evaluation that conquered the training set
    assert series.shaping == [c["evaluations"] for c in summary["conquered"]]
    started = [n for n in envs_started(evaluations(events)) if n is not None]
    assert started and max(started) <= len(summary["training_set"])
    known = np.isfinite(series.envs)
    assert np.all(series.envs[known] <= series.envs_without_between[known] + 1e-12)


def test_a_crowding_run_gets_its_generations_figure(symreg_run, tmp_path):
    run_dir, summary = symreg_run
    out = tmp_path / "elsewhere"
    paths = write_report(run_dir, out)
    assert [p.name for p in paths] == ["generations.png", "generations.svg", "summary.txt"]
    assert all(p.parent == out for p in paths)
    assert_images(paths, "generations")
    text = (out / "summary.txt").read_text(encoding="utf-8")
    assert "stop_reason: generations" in text
    assert f"evaluations: {summary['evaluations']} " in text
    assert "generations (3):" in text
    assert not (run_dir / "report").exists()


def test_interrupted_run_is_reported_from_events_and_bad_lines_are_counted(tmp_path):
    run_dir = tmp_path / "run"
    summary = make_run(run_dir, SYNTHETIC, {"budget.evaluations": "20"})
    assert summary["stop_reason"] == "budget.evaluations"
    (run_dir / "summary.json").unlink()
    lines = (run_dir / "events.jsonl").read_text().splitlines()
    lines.insert(3, "{not json")
    lines.append('{"type": "evaluation", "job_id": 9')  # a torn last line
    (run_dir / "events.jsonl").write_text("\n".join(lines) + "\n")
    paths = write_report(run_dir)
    assert_images(paths, "fig3")
    text = (run_dir / "report" / "summary.txt").read_text(encoding="utf-8")
    assert "no summary.json" in text
    assert "stop_reason: budget.evaluations" in text
    assert f"evaluations: {summary['evaluations']} " in text
    assert f"steps simulated: {summary['steps_simulated']}" in text
    assert "malformed event lines skipped: 2" in text


# ----------------------------------------------------------------------- bad input
def test_missing_run_dir_raises_bad_input(tmp_path):
    with pytest.raises(BadInput, match="does not exist") as info:
        write_report(tmp_path / "nope")
    assert "nope" in str(info.value) and "\n" not in str(info.value)


def test_missing_or_empty_events_raise_bad_input(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(BadInput, match=r"events\.jsonl: no such file"):
        write_report(tmp_path)
    (tmp_path / "events.jsonl").write_text("")
    with pytest.raises(BadInput, match=r"events\.jsonl: no events"):
        write_report(tmp_path)
    (tmp_path / "events.jsonl").write_text("garbage\n")
    with pytest.raises(BadInput, match=r"events\.jsonl: no events \(1 malformed"):
        write_report(tmp_path)


def test_missing_config_raises_bad_input(pareto_run, tmp_path):
    run_dir = tmp_path / "copy"
    shutil.copytree(pareto_run[0], run_dir)
    (run_dir / "config.json").unlink()
    with pytest.raises(BadInput, match=r"config\.json: no such file"):
        write_report(run_dir)


def test_parse_event_lines_skips_and_counts_malformed_lines():
    lines = ['{"type": "a"}', "not json", "", "   ", "[1, 2]", '{"x": 1}', '{"type": "b"}', "{"]
    events, bad = parse_event_lines(lines)
    assert [e["type"] for e in events] == ["a", "b"]
    assert bad == 4


# ------------------------------------------------------------------ pure extraction
def ev(kind: str, fitness, steps: dict[str, int], epoch: int, tss: int, front: int, **kw) -> dict:
    return {
        "type": "evaluation",
        "kind": kind,
        "fitness": fitness,
        "steps": steps,
        "epoch": epoch,
        "training_set_size": tss,
        "front_size": front,
        "stopped_env": kw.get("stopped_env"),
        "stopped_reason": kw.get("stopped_reason"),
    }


EVENTS = [
    {"type": "start", "training_set": [0]},
    ev("init", [0.5, 0.4], {"0": 6}, 0, 1, 1),
    ev("init", [0.9, 0.9], {"0": 3}, 0, 1, 1, stopped_env=0, stopped_reason="within"),
    ev("child", [0.5, 0.8], {"0": 6}, 0, 1, 2),
    {"type": "shaping", "k": 1, "evaluations": 3},
    {"type": "new_environment", "epoch": 1, "env": 1, "k": 2},
    ev("reeval", [0.5, 0.8], {"1": 6}, 1, 2, 2),
    ev("child", [0.25, 0.5], {"1": 6, "0": 2}, 1, 2, 1),
    {"type": "budget", "reason": "budget.evaluations"},
]


def test_product_fitness_and_scalar_series():
    assert product_fitness([0.5, 0.4, 0.5]) == pytest.approx(0.1)
    assert product_fitness(None) is None
    evals = evaluations(EVENTS)
    assert len(evals) == 5 and is_pareto(EVENTS)
    # stopped evaluations carry a bound, re-evaluations the old set's fitness: both left out
    assert scalar_fitness(evals) == pytest.approx([0.2, None, 0.4, None, 0.125])


def test_window_stats_reach_back_over_unknown_values():
    values = [0.2, None, 0.4, None, 0.125]
    mean, best = window_stats(values, 1)
    assert mean == pytest.approx([0.2, 0.2, 0.4, 0.4, 0.125])  # no gap where a value is unknown
    assert best == pytest.approx([0.2, 0.2, 0.4, 0.4, 0.125])
    mean, best = window_stats(values, 2)
    assert mean == pytest.approx([0.2, 0.2, 0.3, 0.3, 0.2625])
    assert best == pytest.approx([0.2, 0.2, 0.4, 0.4, 0.4])
    mean, best = window_stats(values, 100)
    assert mean == pytest.approx([0.2, 0.2, 0.3, 0.3, 0.725 / 3])
    mean, best = window_stats([None, 0.5, None], 2)  # NaN only before the first known value
    assert mean == pytest.approx([math.nan, 0.5, 0.5], nan_ok=True)
    assert all(np.isnan(window_stats([None, None], 2)[1]))
    assert len(window_stats([], 3)[0]) == 0
    with pytest.raises(ValueError):
        window_stats([1.0], 0)


def test_window_stats_are_mean_and_max_of_the_same_window():
    rng = np.random.default_rng(5)
    values = [None if rng.random() < 0.4 else float(rng.random()) for _ in range(300)]
    values += [0.1] * 50  # equal values: a rounded mean must not exceed their maximum
    for window in (1, 3, 8, 40):
        mean, best = window_stats(values, window)
        for i in range(len(values)):
            seen = [v for v in values[: i + 1] if v is not None][-window:]
            assert mean[i] == pytest.approx(sum(seen) / len(seen))
            assert best[i] == max(seen)
        assert np.all(best >= mean)


def test_shaping_indices_count_evaluations_before_each_shaping_event():
    assert shaping_indices(EVENTS) == [3]
    assert shaping_indices([{"type": "shaping"}, *EVENTS, {"type": "shaping"}]) == [0, 3, 5]


def test_environments_and_steps_per_genome():
    evals = evaluations(EVENTS)
    assert envs_started(evals) == [1.0, 1.0, 1.0, None, 2.0]
    assert steps_per_genome(evals) == [6.0, 3.0, 6.0, None, 8.0]
    assert steps_per_env_of(evals) == 6
    assert steps_without_within(evals, 6) == [6.0, 6.0, 6.0, None, 12.0]
    s = fig3_series(EVENTS, population=2)
    assert list(s.x) == [1, 2, 3, 4, 5] and s.window == 2
    # the last 2 completed evaluations: 0.2; 0.2; 0.2, 0.4; the same; 0.4, 0.125
    assert s.mean == pytest.approx([0.2, 0.2, 0.3, 0.3, 0.2625])
    assert s.best == pytest.approx([0.2, 0.2, 0.4, 0.4, 0.4])
    assert list(s.front_size) == [1, 1, 2, 2, 1]
    # the same genomes' training sets: nothing was cut between environments here, and the
    # shaping step at 3 shows as no saving
    assert s.envs_without_between == pytest.approx([1.0, 1.0, 1.0, 1.0, 1.5])
    # the last 2 init/child evaluations (the re-evaluation is not a genome's)
    assert s.envs == pytest.approx([1.0, 1.0, 1.0, 1.0, 1.5])
    assert s.steps == pytest.approx([6.0, 4.5, 4.5, 4.5, 7.0])
    assert s.steps_without_within == pytest.approx([6.0, 6.0, 6.0, 6.0, 9.0])
    assert fig3_series(EVENTS, 2, steps_per_env=10).steps_without_within == pytest.approx(
        [10.0, 10.0, 10.0, 10.0, 15.0]
    )
    assert s.shaping == [3]


def test_generation_series_and_saved_percent():
    events = [
        {"type": "evaluation", "kind": "member", "fitness": -0.5, "steps": 8},
        {"type": "generation", "generation": 1, "steps": 60, "cpu_s": 0.5, "best_error": 0.1,
         "mean_error": 2.0},
        {"type": "generation", "generation": 2, "steps": 110, "cpu_s": 0.9, "best_error": 0.05,
         "mean_error": 1.5},
    ]  # fmt: skip
    assert not is_pareto(events)
    g = generation_series(events)
    assert list(g["generation"]) == [1, 2]
    assert list(g["steps"]) == [60, 110]
    assert list(g["best_error"]) == [0.1, 0.05]
    assert saved_percent(75, 100) == pytest.approx(25.0)
    assert saved_percent(5, 0) is None


def test_report_of_handcrafted_events_without_summary(tmp_path):
    (tmp_path / "config.json").write_text(
        json.dumps({"task": "t", "preset": "p", "stopping": "both", "config": {"population": 2}})
    )
    (tmp_path / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in EVENTS))
    paths = write_report(tmp_path)
    assert [p.name for p in paths] == ["fig3.png", "fig3.svg", "summary.txt"]
    text = paths[-1].read_text(encoding="utf-8")
    assert "stop_reason: budget.evaluations" in text
    assert "evaluations: 5  stopped evaluations: 1 (20.0%)" in text
    assert "k=1: at 3 evaluations" in text


# ------------------------------------------------------------ Fig. 3 of a real run
@pytest.fixture(scope="module")
def quadruped_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("quadruped") / "run"
    make_run(out, "quadruped", {})
    return out


def test_fig3_panel_a_has_no_gaps_and_best_is_never_below_mean(quadruped_run):
    run = load_run(quadruped_run)
    evals = evaluations(run.events)
    fit = scalar_fitness(evals)
    # the run has what used to open gaps: stopped evaluations and re-evaluations after shaping
    assert any(is_stopped(e) for e in evals) and any(e["kind"] == "reeval" for e in evals)
    assert len({e["epoch"] for e in evals}) > 1 and fit[0] is not None
    s = fig3_series(run.events, run.population, 30)
    assert len(s.x) == len(evals) > 50
    assert np.all(np.isfinite(s.best)) and np.all(np.isfinite(s.mean))
    assert np.all(s.best >= s.mean)
    assert np.any(s.best > s.mean)
    for series in (s.envs, s.steps, s.steps_without_within):  # (c), (d) continuous too
        assert np.all(np.isfinite(series))


def test_fig3_reference_lines_are_at_or_above_what_was_evaluated(quadruped_run):
    run = load_run(quadruped_run)
    evals = evaluations(run.events)
    t = int(run.spec["config"]["steps_per_env"])
    assert steps_per_env_of(evals) == t
    s = fig3_series(run.events, run.population, t)
    # (c) without between stopping every genome starts the whole training set; the grey line
    # lies above the black one only where between stopping cut environments
    assert np.all(s.envs_without_between >= s.envs - 1e-12)
    by_variant = json.loads((quadruped_run / "summary.json").read_text())["envs_by_variant"]
    cut = by_variant["ws0bs1"] < by_variant["ws0bs0"]
    assert bool(np.any(s.envs_without_between > s.envs + 1e-9)) == cut
    assert np.all(s.envs >= 1.0)
    # (d) without within stopping every started environment runs its t steps
    assert np.all(s.steps_without_within >= s.steps)
    assert np.any(s.steps_without_within > s.steps)  # within stopping saved steps here
    genomes = [e for e in evals if e["kind"] in ("init", "child")]
    assert s.steps_without_within[-1] == pytest.approx(
        np.mean([len(e["steps"]) * t for e in genomes[-run.population :]])
    )


def test_fig3_draws_grey_reference_lines_and_names_its_window(quadruped_run):
    run = load_run(quadruped_run)
    s = fig3_series(run.events, run.population, 30)
    fig = draw_fig3(s, "t")
    a, _, c, d = fig.axes
    assert f"last {run.population} completed evaluations" in a.get_title(loc="left")
    assert [t.get_text() for t in a.get_legend().get_texts()][:2] == [
        f"best of the last {run.population} completed",
        f"mean of the same {run.population}",
    ]
    for ax, label, reference in (
        (c, "without between stopping", s.envs_without_between),
        (d, "without within stopping", s.steps_without_within),
    ):
        grey = [line for line in ax.get_lines() if line.get_label() == label]
        assert len(grey) == 1 and grey[0].get_color() == "0.6"
        assert np.array_equal(grey[0].get_ydata(), reference)


def test_a_campaign_of_symreg_runs_with_stopping_only_gets_each_runs_savings(tmp_path):
    """No seed has a run without stopping, so there is no Fig. 7; every run still records all
    four variants' costs, and the report prints them per run and says what Fig. 7 needs."""
    plan = tmp_path / "plan.toml"
    plan.write_text('seeds = [1, 2]\npreset = "tiny"\n[[runs]]\ntask = "symreg"\n')
    camp = tmp_path / "camp"
    res = evo("campaign", str(plan), "--out", str(camp), "--workers", "0", "--quiet")
    assert res.returncode == 0, res.stderr
    res = evo("report", str(camp), "--out", str(tmp_path / "rep"))
    assert res.returncode == 0, res.stderr
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "## Savings per run" in text and 'stopping = ["none", "both"]' in text
    rows = [line for line in text.splitlines() if line.startswith("| symreg-tiny-s")]
    assert len(rows) == 2
    for row in rows:
        name = row.split("|")[1].strip()
        summary = json.loads((camp / "runs" / name / "summary.json").read_text())
        full = summary["steps_by_variant"]["ws0bs0"]
        both = 100.0 * (1.0 - summary["steps_by_variant"]["ws1bs1"] / full)
        assert f"| {full} |" in row and f"{both:.1f} %" in row


def test_a_symreg_runs_summary_names_its_best_expression(tmp_path):
    run = tmp_path / "s"
    res = evo("run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--out", str(run))
    assert res.returncode == 0, res.stderr
    assert evo("report", str(run), "--out", str(tmp_path / "rep")).returncode == 0
    best = json.loads((run / "best.json").read_text())[0]
    text = (tmp_path / "rep" / "summary.txt").read_text()
    assert f"best: {best['expression']} (error {best['error']:.6g})" in text.splitlines()
