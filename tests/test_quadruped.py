"""The quadruped in real pybullet (DIRECT): determinism, stability, exactness, replay, report."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_runner import command, evo, evo_all
from evo_iupg.common.core.rng import evaluation_rng
from evo_iupg.common.tasks import quadruped
from evo_iupg.common.tasks.bullet import p
from evo_iupg.common.tasks.quadruped import JOINT_LIMITS, N_ENVS, QuadrupedTask, target_position
from evo_iupg.master.run import build, resolve_spec


def make_task(preset: str = "tiny", **sets) -> QuadrupedTask:
    spec = resolve_spec("quadruped", preset, "none", None, {k: str(v) for k, v in sets.items()}, 7)
    return build(spec)[0]


def traced(task: QuadrupedTask, genome, env: int, genome_id: int = 3):
    trace: list = []
    hs = list(task.traced_episode(genome, env, evaluation_rng(7, genome_id, env), trace))
    return np.array(trace), np.array(hs)


TRACE_SNIPPET = """
import sys, numpy as np
sys.path.insert(0, "tests")  # the helpers conftest.py makes importable
from tests.test_quadruped import make_task, traced
task = make_task(steps_per_env=200)
genome = task.random_genome(np.random.default_rng(11))
trace, hs = traced(task, genome, 4)
sys.stdout.write(trace.tobytes().hex() + " " + hs.tobytes().hex())
"""


def test_same_genome_and_seed_give_bit_identical_traces_in_and_across_processes():
    task = make_task(steps_per_env=200)
    genome = task.random_genome(np.random.default_rng(11))
    first, h1 = traced(task, genome, 4)
    other_task = make_task(steps_per_env=200)
    traced(other_task, task.random_genome(np.random.default_rng(5)), 9)  # unrelated history
    second, h2 = traced(other_task, genome, 4)
    assert first.tobytes() == second.tobytes() and h1.tobytes() == h2.tobytes()
    assert np.any(first[:, 3:] == 1.0) and np.any(first[:, 3:] == -1.0)  # tactile varies
    out = subprocess.run(
        [sys.executable, "-c", TRACE_SNIPPET],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
        cwd=Path(__file__).parent.parent,
    ).stdout.split()
    assert out == [first.tobytes().hex(), h1.tobytes().hex()]
    task.close()
    other_task.close()


def test_noise_is_from_the_evaluation_generator():
    task = make_task(steps_per_env=200, sensor_noise=0.5)
    genome = task.random_genome(np.random.default_rng(2))
    a, _ = traced(task, genome, 4, genome_id=1)
    b, _ = traced(task, genome, 4, genome_id=2)
    assert not np.array_equal(a[:, 3:], b[:, 3:])  # other genome id, other flips
    task.close()


def test_random_genomes_are_stable_for_1000_steps():
    task = make_task(steps_per_env=1000)
    rng = np.random.default_rng(0)
    cid = task.sim.cid
    worst = 0.0
    for g in range(4):
        for h in task.episode(task.random_genome(rng), g * 3, evaluation_rng(0, g, g)):
            assert all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in h)
            states = p.getJointStates(task._robot, range(10), physicsClientId=cid)
            for (pos, *_), (lo, hi) in zip(states, JOINT_LIMITS, strict=True):
                assert math.isfinite(pos)
                worst = max(worst, lo - pos, pos - hi)
        base, _ = p.getBasePositionAndOrientation(task._robot, physicsClientId=cid)
        assert all(math.isfinite(x) for x in base) and abs(base[2]) < 5.0
    assert worst < math.radians(5.0), math.degrees(worst)
    task.close()


def test_targets_lie_on_the_arc_ten_metres_away():
    points = [target_position(i) for i in range(N_ENVS)]
    assert all(math.isclose(math.hypot(x, y), 10.0) for x, y in points)
    assert math.isclose(points[0][0], -7.0710678, rel_tol=1e-6)
    assert math.isclose(points[-1][0], 7.0710678, rel_tol=1e-6)
    assert all(y > 7.0 for _, y in points)


def test_a_robot_near_the_target_scores_higher(monkeypatch):
    task = make_task(steps_per_env=5)
    genome = task.random_genome(np.random.default_rng(1))
    far = np.mean(list(task.episode(genome, 5, evaluation_rng(0, 0, 5))), axis=0)
    assert np.all(far < 0.15)  # 10 m away: little signal
    # the same robot and controller with the target 1 m ahead instead of 10 m
    monkeypatch.setattr(quadruped, "target_position", lambda env_id, distance=10.0: (0.0, 1.0))
    near = np.mean(list(task.episode(genome, 5, evaluation_rng(0, 0, 5))), axis=0)
    assert np.all(near > 0.8) and np.all(near > far + 0.6)
    task.close()


# Targets within reach and a short sensor range: values start near 0.5 and spread, so the
# front rises far enough above weak children that their bound falls below it before their
# last environment. With the tiny preset's own 10 m targets every front sits near 0.05 and
# the first dominated point always falls in the last environment: no between stop to test.
REACHABLE = ["target_distance=1.5", "sensor_range=3", "thresholds=0.55,0.55,0.55"]


@pytest.fixture(scope="module")
def exactness_pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("quad")
    args = ["run", "quadruped", "--preset", "tiny", "--seed", "1", "--workers", "0"]
    args += ["--deterministic", "--quiet", "--set", "budget.evaluations=100"]
    for item in REACHABLE:
        args += ["--set", item]
    modes = ("none", "both")
    done = evo_all(*([*args, "--stopping", m, "--out", str(root / m)] for m in modes))
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    return {m: root / m for m in modes}


def test_exactness_pair_through_the_cli(exactness_pair):
    a = json.loads((exactness_pair["none"] / "summary.json").read_text())
    b = json.loads((exactness_pair["both"] / "summary.json").read_text())
    assert a["front_history_sha256"] == b["front_history_sha256"]
    assert b["steps_simulated"] < a["steps_simulated"]
    assert a["steps_by_variant"]["ws1bs1"] == b["steps_simulated"]
    assert len(b["conquered"]) >= 2  # shaping happened: there were environments to cut
    variant = a["steps_by_variant"]
    assert variant["ws0bs1"] < variant["ws0bs0"]  # between stopping cut whole environments


def test_replay_reproduces_the_logged_fitness_and_renders(exactness_pair, tmp_path):
    gif = tmp_path / "best.gif"
    res = evo("replay", str(exactness_pair["both"]), "--gif", str(gif))
    assert res.returncode == 0, res.stderr
    assert "= logged" in res.stdout and "!=" not in res.stdout
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames >= 2
        colours = im.convert("RGB").getcolors(maxcolors=1 << 16)
        assert colours is None or len(colours) > 10  # not a blank frame


def test_replay_gui_without_a_display_says_so_in_one_line(exactness_pair):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    res = subprocess.run(
        [*command("evo"), "replay", str(exactness_pair["both"]), "--gui"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 2, res.stderr
    (line,) = res.stderr.strip().splitlines()  # no pybullet banner, no X error
    assert "--gui needs a display" in line, line


def test_report_writes_its_figures(exactness_pair, tmp_path):
    res = evo("report", str(exactness_pair["both"]), "--out", str(tmp_path / "r"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "r" / "fig3.png").stat().st_size > 1000
    text = (tmp_path / "r" / "summary.txt").read_text()
    s = json.loads((exactness_pair["both"] / "summary.json").read_text())
    assert f"success: {s['success']}  stop_reason: {s['stop_reason']}" in text
    assert (
        f"evaluations: {s['evaluations']}  stopped evaluations: {s['stopped_evaluations']}" in text
    )
    assert f"steps simulated: {s['steps_simulated']}" in text


def test_bench_prints_both_figures():
    res = evo("bench", "quadruped", "--episodes", "3", "--preset", "tiny", "--json")
    assert res.returncode == 0, res.stderr
    figures = json.loads(res.stdout)
    assert figures["raw_steps_per_s"] > 0 and figures["evaluator_steps_per_s"] > 0


def test_replay_fails_loudly_when_the_log_does_not_match(exactness_pair, tmp_path):
    import shutil

    run = tmp_path / "tampered"
    shutil.copytree(exactness_pair["both"], run)
    best = json.loads((run / "best.json").read_text())
    for entry in best:
        for env in entry["values"]:
            entry["values"][env][0] += 1e-9
    (run / "best.json").write_text(json.dumps(best))
    res = evo("replay", str(run))
    assert res.returncode == 1 and "did not reproduce" in res.stderr


def _copy_run(exactness_pair, tmp_path: Path, **files: object) -> Path:
    """The run with stopping, copied, with ``files`` (name: JSON content) written over."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(exactness_pair["both"], run)
    for name, content in files.items():
        (run / f"{name}.json").write_text(json.dumps(content))
    return run


def _one_line_exit_2(*args: str) -> str:
    res = evo(*args, timeout=120)
    assert res.returncode == 2, (res.stdout, res.stderr)
    (line,) = res.stderr.strip().splitlines()
    assert "internal error" not in line and "Traceback" not in res.stderr
    return line


def test_replay_of_another_tasks_best_json_is_refused_in_one_line(exactness_pair, tmp_path):
    # a symreg genome (a tree) where the quadruped's vector of weights belongs
    best = [{"genome_id": 4, "fitness": [0.5], "values": {"0": [0.5]}, "genome": {"ops": [1]}}]
    line = _one_line_exit_2("replay", str(_copy_run(exactness_pair, tmp_path, best=best)))
    assert "best.json: genome 4 is not one of task quadruped's" in line, line


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda best: [1, 2], "not a list of stored genomes"),
        (lambda best: [{"genome_id": 1}], "not a list of stored genomes"),
        (lambda best: [{**best[0], "genome": best[0]["genome"][:-1]}], "genes, each within"),
        (lambda best: [{**best[0], "genome": None}], "not one of task quadruped's"),
        # the right length, a gene out of its range (or NaN, as JSON's null decodes)
        (lambda best: [{**best[0], "genome": [9.9] * len(best[0]["genome"])}], "within its range"),
        (lambda best: [{**best[0], "genome": [None] * len(best[0]["genome"])}], "within its range"),
        (lambda best: [{**best[0], "values": "x"}], "is not one of task quadruped's"),
        (lambda best: [{**best[0], "values": {"99": [0.1, 0.1, 0.1]}}], "environments [99]"),
        (lambda best: [{**best[0], "fitness": ["a"]}], "fitness that is not a list of numbers"),
    ],
)
def test_replay_refuses_a_best_json_that_is_not_the_tasks(exactness_pair, tmp_path, edit, needle):
    from evo_iupg.common.core.errors import BadInput
    from evo_iupg.master.replay import replay

    best = json.loads((exactness_pair["both"] / "best.json").read_text())
    run = _copy_run(exactness_pair, tmp_path, best=edit(best))
    with pytest.raises(BadInput) as caught:
        replay(run)
    assert needle in str(caught.value), caught.value


def test_resume_of_a_run_whose_summary_says_it_ended_but_is_torn_is_one_line(
    exactness_pair, tmp_path
):
    run = _copy_run(exactness_pair, tmp_path, summary={"stop_reason": "budget.evaluations"})
    line = _one_line_exit_2("run", "--resume", str(run))
    assert "summary.json: not a run summary ('success' missing or not bool)" in line, line


def test_a_summary_that_does_not_say_the_run_ended_leaves_resume_to_its_checkpoint(
    exactness_pair, tmp_path
):
    from evo_iupg.master.rundir import finished_summary

    for i, summary in enumerate(({}, [], {"stop_reason": "interrupted"})):
        run = _copy_run(exactness_pair, tmp_path / str(i), summary=summary)
        assert finished_summary(run) is None, summary
    assert finished_summary(exactness_pair["both"])["stop_reason"] == "budget.evaluations"


def test_report_on_a_summary_with_fields_of_the_wrong_type_is_one_line(exactness_pair, tmp_path):
    summary = json.loads((exactness_pair["both"] / "summary.json").read_text())
    run = _copy_run(exactness_pair, tmp_path, summary={**summary, "evaluations": "x"})
    line = _one_line_exit_2("report", str(run), "--out", str(tmp_path / "r"))
    assert f"{run}: malformed run data (ValueError:" in line, line


def test_report_on_a_run_dir_whose_name_is_not_utf8_writes_it_escaped(exactness_pair, tmp_path):
    import shutil

    run = tmp_path / os.fsdecode(b"run-\xff")  # such a name is legal on Linux
    shutil.copytree(exactness_pair["both"], run)
    env = {**os.environ, "PYTHONIOENCODING": "utf-8"}  # strict, as on a UTF-8 desktop
    res = subprocess.run(
        [*command("evo"), "report", str(run), "--out", str(tmp_path / "r")],
        capture_output=True,
        env=env,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "run-\\udcff" in (tmp_path / "r" / "summary.txt").read_text(encoding="utf-8")
