"""The arm in real pybullet: the coupled A bound, stability, sensors, exactness, replay."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from cli_runner import evo, evo_all
from evo_iupg.common.core.bound import bound
from evo_iupg.common.core.rng import evaluation_rng
from evo_iupg.common.tasks.arm import (
    FOREARM,
    HAND_RADIUS,
    JOINT_LIMITS,
    N_ENVS,
    N_FINGERS,
    N_HIDDEN,
    N_MOTORS,
    OBJECT_Y,
    UPPER_ARM,
    categorisation_step,
    categorisation_values,
    sense,
    shape_of,
)
from evo_iupg.common.tasks.bullet import p
from evo_iupg.master.analysis.costs import run_cost_table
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


@given(hidden_traces(), st.randoms(use_true_random=False))
@settings(max_examples=50, deadline=None)
def test_a_does_not_depend_on_the_order_of_the_training_set(case, random):
    """A replay lists the environments sorted, the run in the order shaping added them."""
    envs, traces = case
    shuffled = random.sample(envs, len(envs))
    assert categorisation_values(traces, envs) == categorisation_values(traces, shuffled)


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
    task = make_task(steps_per_env=300, sensor_noise=0.01)  # the paper's noise, not tiny's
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


def _logit(q: float) -> float:
    return math.log(q / (1.0 - q))


def grasping_genome(task, side: float) -> np.ndarray:
    """A hand built to grasp: Table I's phalanges (0.3 m long, 0.075 m radius), fingers a
    quarter turn apart, and a CTRNN without sensor inputs that lowers the arm at once (shoulder
    -28 deg, wrist +28 deg to keep the claw vertical, swung toward the object's side) with the
    fingers open, then closes them as a slow "clock" neuron switches on (~15 control steps).

    Motor neuron outputs are sigma(y - theta); a neuron without inputs keeps y = 0, so its
    target angle is lo + sigma(-theta) (hi - lo)."""
    s = task.space.slices()
    genome = np.zeros(task.space.size)
    genome[s["phalanx_length"]] = 0.3
    genome[s["phalanx_radius"]] = 0.075
    genome[s["finger_spacing"]] = math.pi / 2
    n = N_MOTORS + N_HIDDEN
    tau, theta, w = np.full(n, 1e-4), np.zeros(n), np.zeros((n, n))
    lo, hi = np.array(JOINT_LIMITS).T

    def share(joint: int, degrees: float) -> float:
        return (math.radians(degrees) - lo[joint]) / (hi[joint] - lo[joint])

    clock, on = N_MOTORS, N_MOTORS + 1  # two hidden neurons
    theta[on] = -4.0  # no inputs: a constant output of sigma(4) = 0.98
    tau[clock], w[on, clock], theta[clock] = 1.0, 16.0, 4.0  # slow ramp, switches at ~15 steps
    swing = math.degrees(math.atan2(OBJECT_Y, UPPER_ARM[1] + FOREARM[1] + HAND_RADIUS))
    for joint, degrees in {0: -28.0, 1: side * swing, 3: 28.0}.items():
        theta[joint] = -_logit(share(joint, degrees))
    for f in range(N_FINGERS):
        for k, (opened, closed) in enumerate([(-40.0, 20.0), (0.0, 58.0), (0.0, 58.0)]):
            joint = 6 + 3 * f + k
            theta[joint] = -_logit(share(joint, opened))
            w[clock, joint] = _logit(share(joint, closed)) - _logit(share(joint, opened))
    genome[s["tau"]], genome[s["bias"]], genome[s["w"]] = tau, theta, w.reshape(-1)
    assert task.space.contains(genome)
    return genome


def mean_values(task, genome, env: int) -> np.ndarray:
    return np.mean(list(task.episode_in(genome, env, evaluation_rng(0, 0, env), (env,), {})), 0)


def test_a_hand_made_grasp_closes_on_the_object_and_scores_g():
    """The real episode (small preset: 100 steps, 0.5 m rays): the hand-made hand lowers, closes
    its fingers around the object and holds it, on every object and side."""
    task = make_task("small", objectives="111")
    held = []
    for env in (0, 1, 6, 4, 2):  # large sphere left / right, small sphere, large cube, cylinder
        genome = grasping_genome(task, 1.0 if env % 2 == 0 else -1.0)
        g, _, _ = mean_values(task, genome, env)
        held.append(g)
        touching, _ = sense(task.sim.cid, task._robot, task._object, task._layout)
        assert len(touching) >= 4, (env, touching)  # fingers are on the object at the end
    task.close()
    assert min(held) > 0.4, held  # measured 0.69-0.79 over 100 steps (0.83-0.98 once closed)


def test_random_hands_barely_see_the_object():
    """So that the grasp above means something: random genomes score G near 0."""
    task = make_task("small", objectives="100")
    rng = np.random.default_rng(5)
    g = [mean_values(task, task.random_genome(rng), env)[0] for env in range(N_ENVS)]
    task.close()
    assert max(g) < 0.2 and float(np.mean(g)) < 0.05, g


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    """A tiny run of all three objectives with stopping (its exactness pairs, under every
    order and both dominance rules, are in tests/test_orders.py)."""
    out = tmp_path_factory.mktemp("arm") / "both"
    args = ["run", "arm", "--preset", "tiny", "--set", "objectives=111", "--seed", "1"]
    args += ["--workers", "0", "--deterministic", "--quiet", "--stopping", "both"]
    args += ["--set", "budget.evaluations=30"]  # 4 environments by then
    res = evo(*args, "--out", str(out))
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["training_set"]) >= 2  # shaping grew the set, so A coupled environments
    return out


# Categorisation alone (A, the coupled objective), seed 5: within 40 evaluations the front
# stands far enough above a weak child that its bound is dominated before its last environment.
# On 111 the first dominated point always falls in the last environment (G and L tie near 0).
BETWEEN = ["--set", "objectives=010", "--set", "budget.evaluations=40", "--seed", "5"]


def test_arm_exactness_pair_where_between_stopping_cuts_environments(tmp_path):
    args = ["run", "arm", "--preset", "tiny", *BETWEEN, "--workers", "0", "--deterministic"]
    modes = ("none", "both")
    done = evo_all(
        *([*args, "--quiet", "--stopping", m, "--out", str(tmp_path / m)] for m in modes)
    )
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    a, b = (json.loads((tmp_path / m / "summary.json").read_text()) for m in modes)
    assert a["front_history_sha256"] == b["front_history_sha256"]
    assert a["steps_by_variant"]["ws1bs1"] == b["steps_simulated"] < a["steps_simulated"]
    variant = a["steps_by_variant"]
    assert variant["ws0bs1"] < variant["ws0bs0"]  # between stopping cut whole environments
    # the cost table counts the environments each run started: the cut run fewer, exactly
    # what the full run's counterfactual says it would (Fig. 6's counts)
    envs = {m: run_cost_table(tmp_path / m)["envs_per_genome"] for m in modes}
    assert envs["both"]["envs_started"] != envs["none"]["envs_started"]
    assert envs["both"]["envs_started"] == envs["none"]["envs_by_variant"]["ws1bs1"]
    assert envs["none"]["envs_started"] == envs["none"]["envs_by_variant"]["ws0bs0"]


def test_arm_replay_reproduces_and_renders(arm_run, tmp_path):
    gif = tmp_path / "arm.gif"
    res = evo("replay", str(arm_run), "--gif", str(gif))
    assert res.returncode == 0, res.stderr + res.stdout
    assert "= logged" in res.stdout and "!=" not in res.stdout
    assert gif.read_bytes()[:3] == b"GIF"
    # an environment the genome was not logged in is simulated on its own: A couples the
    # environments it is simulated with, and would otherwise change every logged value
    logged = json.loads((arm_run / "best.json").read_text())[0]["values"]
    other = next(e for e in range(12) if str(e) not in logged)
    res = evo("replay", str(arm_run), "--env", str(other))
    assert res.returncode == 0, res.stderr + res.stdout
    assert "!=" not in res.stdout and f"env {other}" in res.stdout, res.stdout


@pytest.mark.parametrize("bits", ["000", "11", "1a1"])
def test_bad_objective_subsets_are_rejected(bits, tmp_path):
    res = evo(
        "run", "arm", "--preset", "tiny", "--set", f"objectives={bits}", "--out", str(tmp_path)
    )
    assert res.returncode == 2 and "objectives" in res.stderr


def test_the_small_preset_the_readme_suggests_conquers_and_stops_within_a_few_evaluations(
    tmp_path,
):
    """`evo run arm --preset small` must show the method at work: its preset evolves A alone,
    which conquers environments at once (seed 1: the first within 1 evaluation, the third by
    11) and stops children from the fifth evaluation on. The first 30 evaluations, serially."""
    out = tmp_path / "small"
    budget = ["--set", "budget.wall_s=0", "--set", "budget.evaluations=30"]
    res = evo("run", "arm", "--preset", "small", "--seed", "1", "--workers", "0", "--quiet",
              *budget, "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["objectives"] == "010"
    assert len(summary["conquered"]) >= 1
    assert summary["stopped_evaluations"] > 0
    assert summary["steps_simulated"] < summary["steps_by_variant"]["ws0bs0"]
