"""The arm in real pybullet: the coupled A bound, stability, sensors, exactness, replay."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from cli_runner import evo
from evo_iupg.common.core.bound import bound
from evo_iupg.common.core.rng import evaluation_rng
from evo_iupg.common.tasks.arm import (
    JOINT_LIMITS,
    N_ENVS,
    N_HIDDEN,
    categorisation_step,
    categorisation_values,
    sense,
    shape_of,
)
from evo_iupg.common.tasks.bullet import p
from evo_iupg.master.run import build, resolve_spec
from hypothesis import given, settings
from hypothesis import strategies as st


def make_task(preset: str = "tiny", **sets):
    spec = resolve_spec("arm", preset, "none", None, {k: str(v) for k, v in sets.items()}, 3)
    return build(spec)[0]


@st.composite
def hidden_traces(draw):
    envs = draw(st.lists(st.integers(0, N_ENVS - 1), min_size=1, max_size=6, unique=True))
    t = draw(st.integers(1, 8))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return envs, {e: rng.random((t, N_HIDDEN)) for e in envs}


@given(hidden_traces())
@settings(max_examples=150, deadline=None)
def test_the_a_bound_never_rises_and_ends_at_the_exact_a(case):
    envs, traces = case
    t = next(iter(traces.values())).shape[0]
    e = len(envs)
    sums, done = [[0.0] for _ in envs], [0] * e
    trajectory = [bound(sums, done, t, [1.0])[0]]
    for pos, env in enumerate(envs):  # evaluated in this order
        earlier = envs[:pos]
        stack = np.stack([traces[n] for n in earlier]) if earlier else np.zeros((0, t, 3))
        same = np.array([shape_of(n) == shape_of(env) for n in earlier], dtype=bool)
        for j in range(t):
            h = categorisation_step(traces[env][j], stack[:, j, :], same, e)
            assert h <= 1.0
            sums[pos][0] += h
            done[pos] += 1
            trajectory.append(bound(sums, done, t, [1.0])[0])
    assert trajectory[0] == 1.0
    for before, after in itertools.pairwise(trajectory):
        assert after <= before + 1e-12
    exact = categorisation_values(traces, envs)
    assert math.isclose(trajectory[-1], float(np.mean(list(exact.values()))), abs_tol=1e-12)
    assert all(0.0 <= v <= 1.0 for v in exact.values())


def test_a_rewards_same_shape_nearness_and_other_shape_distance():
    t = 5
    same_a, same_b, other = 0, 1, 2  # env 0 and 1: large sphere left/right; env 2: cylinder
    assert shape_of(same_a) == shape_of(same_b) != shape_of(other)
    near = {same_a: np.full((t, 3), 0.2), same_b: np.full((t, 3), 0.2), other: np.full((t, 3), 0.9)}
    far = {same_a: np.full((t, 3), 0.2), same_b: np.full((t, 3), 0.9), other: np.full((t, 3), 0.2)}
    good = categorisation_values(near, [0, 1, 2])
    bad = categorisation_values(far, [0, 1, 2])
    assert all(good[e] > bad[e] for e in (0, 1, 2))


def test_random_morphologies_are_stable():
    task = make_task(steps_per_env=300)
    rng = np.random.default_rng(4)
    cid = task.sim.cid
    worst = 0.0
    for g in range(4):
        genome = task.random_genome(rng)
        episode = task.episode_in(genome, 3 * g, evaluation_rng(0, g, 3 * g), (3 * g,), {})
        for h in episode:
            assert all(math.isfinite(x) and x <= 1.0 for x in h)
            for (pos, *_), (lo, hi) in zip(
                p.getJointStates(task._robot, range(18), physicsClientId=cid),
                JOINT_LIMITS,
                strict=True,
            ):
                assert math.isfinite(pos)
                worst = max(worst, lo - pos, pos - hi)
    assert worst < math.radians(5.0), math.degrees(worst)
    task.close()


def test_a_finger_on_an_object_fires_its_tactile_and_its_ray_reads_nearer():
    task = make_task()
    genome = task.random_genome(np.random.default_rng(0))
    s = task.space.slices()
    genome[s["phalanx_length"]] = 0.3
    genome[s["phalanx_radius"]] = 0.075
    genome[s["finger_spacing"]] = math.pi / 2
    robot, obj, layout = task.build(0, genome=genome)
    cid = task.sim.cid
    link = layout.phalanx_links[1]
    p.resetBasePositionAndOrientation(obj, (0, 10, 5), (0, 0, 0, 1), physicsClientId=cid)
    p.performCollisionDetection(physicsClientId=cid)
    _, free = sense(cid, robot, obj, layout)
    # put the large sphere right against the phalanx's inner side
    centre, orn = p.getLinkState(robot, link, physicsClientId=cid)[:2]
    inward = np.array(layout.ray_local[1][1]) - np.array(layout.ray_local[1][0])
    inward /= np.linalg.norm(inward)
    local = tuple(inward * (0.075 + 0.35 - 0.01))
    where = p.multiplyTransforms(centre, orn, local, (0, 0, 0, 1))[0]
    p.resetBasePositionAndOrientation(obj, where, (0, 0, 0, 1), physicsClientId=cid)
    p.performCollisionDetection(physicsClientId=cid)
    touching, ranges = sense(cid, robot, obj, layout)
    assert link in touching
    assert ranges[1] > 0.9 and ranges[1] > free[1]
    task.close()


@pytest.fixture(scope="module")
def arm_pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("arm")
    args = ["run", "arm", "--preset", "tiny", "--set", "objectives=111", "--seed", "1"]
    args += ["--workers", "0", "--deterministic", "--quiet"]
    for mode in ("none", "both"):
        res = evo(*args, "--stopping", mode, "--out", str(root / mode))
        assert res.returncode == 0, res.stderr
    return root


def test_arm_exactness_pair_for_all_three_objectives(arm_pair):
    a = json.loads((arm_pair / "none" / "summary.json").read_text())
    b = json.loads((arm_pair / "both" / "summary.json").read_text())
    assert a["front_history_sha256"] == b["front_history_sha256"]
    assert b["steps_simulated"] < a["steps_simulated"]
    assert a["steps_by_variant"]["ws1bs1"] == b["steps_simulated"]
    assert len(b["training_set"]) >= 2  # shaping grew the set, so A coupled environments


def test_arm_replay_reproduces_and_renders(arm_pair, tmp_path):
    gif = tmp_path / "arm.gif"
    res = evo("replay", str(arm_pair / "both"), "--gif", str(gif))
    assert res.returncode == 0, res.stderr + res.stdout
    assert "= logged" in res.stdout and "!=" not in res.stdout
    assert gif.read_bytes()[:3] == b"GIF"


@pytest.mark.parametrize("bits", ["000", "11", "1a1"])
def test_bad_objective_subsets_are_rejected(bits, tmp_path):
    res = evo(
        "run", "arm", "--preset", "tiny", "--set", f"objectives={bits}", "--out", str(tmp_path)
    )
    assert res.returncode == 2 and "objectives" in res.stderr
