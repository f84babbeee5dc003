"""Symbolic regression trees, variation operators and the crowding search."""

from __future__ import annotations

import re

import numpy as np
import pytest
from evo_iupg.common.core.errors import BadInput, RunFailed
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Stopping
from evo_iupg.common.core.task import load_task_class
from evo_iupg.common.tasks.symreg import ADD, CONST, COS, SIN, SymbolicRegressionTask, Tree, X, grow
from evo_iupg.common.tasks.symreg import evaluate_tree as run_tree
from evo_iupg.master.run import build, resolve_spec, run_serial
from hypothesis import given, settings
from hypothesis import strategies as st

seeds = st.integers(0, 2**32 - 1)


def task(**overrides) -> SymbolicRegressionTask:
    sets = {k: str(v) for k, v in overrides.items()}
    return build(resolve_spec("symreg", "tiny", "both", None, sets, seed=4))[0]


def test_tree_evaluation_matches_the_expression():
    # sin(x + 0.5) + cos(x) in prefix order
    tree = Tree((ADD, SIN, ADD, X, CONST, COS, X), (0, 0, 0, 0, 0.5, 0, 0))
    x = np.linspace(-1, 1, 11)
    assert np.allclose(run_tree(tree, x), np.sin(x + 0.5) + np.cos(x))
    assert str(tree) == "(sin((x + 0.5)) + cos(x))"
    assert tree.depth() == 3
    assert run_tree(Tree((CONST,), (0.25,)), x).shape == x.shape


@given(seeds, st.integers(0, 7))
@settings(max_examples=100, deadline=None)
def test_grow_respects_depth_and_wire_round_trip(seed, depth):
    tree = grow(np.random.default_rng(seed), depth)
    assert tree.depth() <= depth
    assert tree.subtree_end(0) == len(tree)
    assert Tree.from_wire(tree.to_wire()) == tree


@given(seeds)
@settings(max_examples=60, deadline=None)
def test_mutation_and_crossover_give_valid_trees_within_the_cap(seed):
    t = task(max_depth=6)
    rng = np.random.default_rng(seed)
    a, b = t.random_genome(rng), t.random_genome(rng)
    for _ in range(5):
        a = t.mutate(a, rng)
        assert a.subtree_end(0) == len(a) and a.depth() <= 6
    c, d = t.crossover(a, b, rng)
    for tree in (c, d):
        assert tree.subtree_end(0) == len(tree) and tree.depth() <= 6
    # crossover swaps material: node counts are conserved
    assert len(c) + len(d) == len(a) + len(b)
    # replay's check of a stored genome accepts every tree the search makes
    assert all(t.genome_problem(tree) == "" for tree in (a, b, c, d))


@pytest.mark.parametrize(
    ("tree", "needle"),
    [
        (Tree((), ()), "1 operands missing"),
        (Tree((ADD,), (0.0,)), "2 operands missing"),
        (Tree((X, X), (0.0, 0.0)), "nodes after the tree's end at node 1"),
        (Tree((SIN, X), (0.0,)), "2 nodes but 1 constants"),
        (Tree((9,), (0.0,)), "unknown operators [9]"),
    ],
)
def test_a_tree_that_is_no_expression_is_named_as_such_before_a_replay(tree, needle):
    assert task().genome_problem(tree) == needle


def test_target_has_exactly_the_configured_depth_and_points_are_deterministic():
    t = task(target_depth=4)
    assert t.target.depth() == 4
    again = task(target_depth=4)
    assert np.array_equal(t.point(3), again.point(3))
    assert not np.array_equal(t.point(3), t.point(4))


def test_episode_value_is_minus_the_mean_squared_error():
    t = task(steps_per_env=4)
    tree = Tree((SIN, X), (0, 0))
    from evo_iupg.common.core.jobs import Job, Stopping

    job = Job(0, 0, tree, 0, 0, envs=(2,), training_set=(2,))
    res = evaluate(t, job, 4, Stopping.parse("none"))
    mse = float(np.mean((np.sin(t.point(2)) - t.target_output(2)) ** 2))
    assert np.isclose(res.values[2][0], -mse, rtol=1e-12)
    assert res.steps[2] == 4


def test_crowding_with_and_without_stopping_has_identical_history():
    hashes, steps, variants = {}, {}, {}
    for mode in ("none", "both", "within"):
        spec = resolve_spec("symreg", "tiny", mode, None, {"generations": "4"}, seed=2)
        t, search = build(spec)
        for _ in range(10_000):
            if search.done:
                break
            search.tell(evaluate(t, search.ask(), spec.seed, spec.stopping))
        assert search.done
        hashes[mode] = search.front_history_sha256
        steps[mode] = search.counters.steps_simulated
        variants[mode] = dict(search.counters.steps_by_variant)
    assert hashes["none"] == hashes["both"] == hashes["within"]
    assert steps["both"] < steps["none"]
    assert variants["none"]["ws1bs1"] == steps["both"]
    assert variants["none"] == variants["both"]


def test_crowding_distance_adds_each_points_summed_difference_in_point_order():
    rng = np.random.default_rng(4)
    points = [7, 2, 11, 5]
    a = {p: rng.normal(size=1000).astype(np.float32) for p in points}
    b = {p: rng.normal(size=1000).astype(np.float32) for p in reversed(points)}
    expected = 0.0
    for p in sorted(points):  # the definition, point by point
        expected += float(np.sum(np.abs(a[p].astype(np.float64) - b[p])))
    assert SymbolicRegressionTask.distance(a, b) == expected
    assert SymbolicRegressionTask.distance(a, a) == 0.0


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("TwoObjectiveCrowding", "deterministic crowding takes one objective"),
        ("TooFewPointsCrowding", "crowding uses points 0..5 (initial_points + generations - 1"),
    ],
)
def test_a_crowding_task_breaking_what_crowding_assumes_is_refused_before_the_run(name, needle):
    with pytest.raises(BadInput, match=re.escape(needle)):
        build(resolve_spec(f"failing_tasks:{name}", "tiny", "both", None, {}, 1))


def test_crowding_tasks_get_crowdings_own_config_keys():
    fields = load_task_class("failing_tasks:TwoObjectiveCrowding").config_fields()
    assert "crossover_rate" in fields and "crossover_rate" in SymbolicRegressionTask.config_fields()
    assert "crossover_rate" not in load_task_class("synthetic:SyntheticTask").config_fields()


def test_replay_of_a_crowding_run_checks_every_point_of_its_best(tmp_path):
    from evo_iupg.master.replay import replay

    out = tmp_path / "run"
    spec = resolve_spec("symreg", "tiny", "both", None, {"generations": "3"}, 2)
    run_serial(spec, out, show_progress=False)
    result = replay(out, None, None, None)
    assert sorted(result.logged) == list(range(len(result.logged))) and len(result.logged) > 3
    assert result.reproduced and result.values == result.logged


def test_a_crowding_run_whose_episodes_return_no_outputs_ends_in_one_line(tmp_path):
    spec = resolve_spec("failing_tasks:NoOutputsCrowding", "tiny", "both", None, {}, 1)
    with pytest.raises(RunFailed, match=r"on point \d+ returned no outputs, which deterministic"):
        run_serial(spec, tmp_path / "run", show_progress=False)
    assert (tmp_path / "run" / "summary.json").exists()


def test_a_crowding_result_without_outputs_leaves_its_job_out_for_a_resume():
    """Said before the result changes anything: the job is still out, so the generation can
    end once a mended task evaluates it again."""
    task, search = build(
        resolve_spec("failing_tasks:NoOutputsCrowding", "tiny", "both", None, {}, 1)
    )
    job = search.ask()
    result = evaluate(task, job, 1, Stopping.parse("both"))
    outstanding, evaluations = search._outstanding, search.counters.evaluations
    with pytest.raises(RunFailed):
        search.tell(result)
    assert job.job_id in search.jobs
    assert (search._outstanding, search.counters.evaluations) == (outstanding, evaluations)


def test_crowding_takes_a_lost_attempts_result_and_does_not_hand_its_job_out_again():
    spec = resolve_spec("symreg", "tiny", "both", None, {}, 1)
    task, search = build(spec)
    job = search.ask()
    result = evaluate(task, job, 1, Stopping.parse("both"))
    assert search.requeue(job.job_id, "lease expired")
    evaluations = search.counters.evaluations
    search.tell(result)  # the lost attempt, before its retry went out
    assert search.counters.evaluations == evaluations + 1
    assert search.counters.late_results_taken == 1
    asked = []
    while (nxt := search.ask()) is not None:
        asked.append(nxt.job_id)
    assert job.job_id not in asked
