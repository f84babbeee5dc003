"""Design measurements of the robots that docs/tasks.md quotes, with seeds.

Each check builds its task from a preset (``resolve_spec`` / ``build``, as the tests do), draws
random genomes from ``numpy.random.default_rng(--seed)``, drives the real episode generator step
by step and inspects the pybullet state between yields. Environment ``g % 12`` for genome g.
The tactile flips an episode draws come from the same generator, after the genome.

- ``quadruped-flips``: random quadruped controllers at the default torque cap (50 N m), 12
  genomes of 400 control steps at each motor gain (0.1, 0.2, 0.3; the same genomes at each):
  how many end flipped, i.e. the body-frame z axis of the torso (the base, the rear trunk half)
  has a negative world z component. The front half's count is printed next to it.
- ``arm-start-contact``: 300 random arm genomes, each built in all 12 environments (preset
  ``small``): does any phalanx touch the object at rest, i.e. a contact point between a phalanx
  and the object after the build's collision detection (no physics step), and at the first
  yield (after one control step, the episode's own ``sense``)?
- ``arm-random-grasp``: 60 random arm genomes, preset ``small`` (100 steps, 0.5 m rays),
  ``objectives=100``: G of a genome is the mean over steps of its G contribution; prints the mean
  and max over genomes and the share above 0.
- ``arm-joint-limits``: 20 random arm genomes, preset ``small`` with 300 steps: the largest
  excursion beyond any of the 18 joint limits (degrees) per genome, read after every step;
  prints the max and median over genomes.

    python bench/design_checks.py                      # all four checks, seed 1
    python bench/design_checks.py quadruped-flips arm-start-contact arm-random-grasp \
        arm-joint-limits --seed 1
    python bench/design_checks.py arm-random-grasp --genomes 120 --steps 200
    python bench/design_checks.py quadruped-flips --gains 0.1 0.5

``--genomes`` and ``--steps`` override every selected check's own default (``--steps`` does
not apply to ``arm-start-contact``, which looks at rest and after one step). Each check prints
one markdown table row: its figure, its parameters and its CPU and wall seconds.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable

import numpy as np
from evo_iupg.common.tasks import arm, quadruped
from evo_iupg.common.tasks.bullet import p
from evo_iupg.master.run import build, resolve_spec


def make_task(name: str, preset: str, seed: int, **sets: object):
    spec = resolve_spec(name, preset, "none", None, {k: str(v) for k, v in sets.items()}, seed)
    return build(spec)[0]


def up_z(cid: int, body: int, link: int | None = None) -> float:
    """World z component of the body-frame z axis of the base (``link`` None) or a link."""
    if link is None:
        _, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
    else:
        orn = p.getLinkState(body, link, physicsClientId=cid)[1]
    return p.getMatrixFromQuaternion(orn)[8]  # row 2, column 2


def quadruped_flips(seed: int, genomes: int | None, steps: int | None, gains: list[float]):
    genomes = genomes or 12
    steps = steps or 400
    parts = []
    total = flipped_total = 0
    for gain in gains:
        task = make_task(
            "quadruped", "small", seed, steps_per_env=steps, **{"robot.motor_gain": gain}
        )
        force = task.body.motor_force
        rng = np.random.default_rng(seed)  # the same genomes at every gain
        base_flips = front_flips = 0
        for g in range(genomes):
            genome = task.random_genome(rng)
            for _ in task.episode(genome, g % quadruped.N_ENVS, rng):
                pass
            cid = task.sim.cid
            base_flips += up_z(cid, task._robot) < 0.0
            front_flips += up_z(cid, task._robot, quadruped.FRONT_HALF_LINK) < 0.0
        task.close()
        parts.append(f"gain {gain:g}: {base_flips}/{genomes} (front half {front_flips})")
        total += genomes
        flipped_total += base_flips
    figure = "; ".join(parts) + f"; all {flipped_total}/{total} = {flipped_total / total:.0%}"
    params = f"preset small, {genomes} genomes x {steps} steps, {force:g} N m, seed {seed}"
    return figure, params


def arm_start_contact(seed: int, genomes: int | None, steps: int | None, gains: list[float]):
    genomes = genomes or 300
    task = make_task("arm", "small", seed, steps_per_env=1)  # one step is all it looks at
    rng = np.random.default_rng(seed)
    rest_genomes = first_genomes = palm_genomes = 0
    rest_pairs = first_pairs = 0
    for _ in range(genomes):
        genome = task.random_genome(rng)
        at_rest = at_first = palm = False
        for env in range(arm.N_ENVS):
            episode = task.episode(genome, env, rng)  # builds the world now
            cid, robot, obj, layout = task.sim.cid, task._robot, task._object, task._layout
            phalanges = set(layout.phalanx_links)
            p.performCollisionDetection(physicsClientId=cid)
            links = {c[3] for c in p.getContactPoints(robot, obj, physicsClientId=cid)}
            if links & phalanges:
                at_rest = True
                rest_pairs += 1
            palm = palm or layout.tactile_links[-1] in links
            next(episode)  # one control step
            touching, _ = arm.sense(cid, robot, obj, layout)
            if touching & phalanges:
                at_first = True
                first_pairs += 1
            episode.close()
        rest_genomes += at_rest
        first_genomes += at_first
        palm_genomes += palm
    task.close()
    pairs = genomes * arm.N_ENVS
    figure = (
        f"at rest {rest_genomes}/{genomes} genomes ({rest_pairs}/{pairs} genome-env pairs); "
        f"after step 1 {first_genomes}/{genomes} ({first_pairs}/{pairs}); "
        f"palm at rest {palm_genomes}/{genomes}"
    )
    params = f"preset small, {genomes} genomes x {arm.N_ENVS} envs, seed {seed}"
    return figure, params


def arm_random_grasp(seed: int, genomes: int | None, steps: int | None, gains: list[float]):
    genomes = genomes or 60
    sets = {"objectives": "100"}
    if steps:
        sets["steps_per_env"] = str(steps)
    task = make_task("arm", "small", seed, **sets)
    rng = np.random.default_rng(seed)
    g_values = []
    for g in range(genomes):
        genome = task.random_genome(rng)
        g_values.append(float(np.mean([h[0] for h in task.episode(genome, g % arm.N_ENVS, rng)])))
    task.close()
    above = sum(v > 0.0 for v in g_values)
    figure = (
        f"G mean {statistics.fmean(g_values):.4f}, max {max(g_values):.3f}, "
        f"median {statistics.median(g_values):.4f}, above 0 {above}/{genomes}"
    )
    params = (
        f"preset small, objectives 100, {genomes} genomes x {task.steps_per_env} steps, "
        f"ray_range {task.ray_range:g} m, seed {seed}"
    )
    return figure, params


def arm_joint_limits(seed: int, genomes: int | None, steps: int | None, gains: list[float]):
    genomes = genomes or 20
    steps = steps or 300
    task = make_task("arm", "small", seed, steps_per_env=steps)
    rng = np.random.default_rng(seed)
    lo, hi = np.array(arm.JOINT_LIMITS).T
    joints = list(range(len(arm.JOINT_LIMITS)))
    worst_per_genome = []
    worst_joint = (0.0, -1, -1)
    for g in range(genomes):
        genome = task.random_genome(rng)
        worst = 0.0
        for _ in task.episode(genome, g % arm.N_ENVS, rng):
            states = p.getJointStates(task._robot, joints, physicsClientId=task.sim.cid)
            pos = np.array([s[0] for s in states])
            over = np.maximum(lo - pos, pos - hi)
            k = int(np.argmax(over))
            if over[k] > worst:
                worst = float(over[k])
                if worst > worst_joint[0]:
                    worst_joint = (worst, g, k)
        worst_per_genome.append(math.degrees(worst))
    task.close()
    _, g_worst, j_worst = worst_joint
    figure = (
        f"max {max(worst_per_genome):.2f} deg (genome {g_worst}, joint {j_worst}), "
        f"median {statistics.median(worst_per_genome):.2f} deg"
    )
    params = f"preset small, {genomes} genomes x {steps} steps, {len(joints)} joints, seed {seed}"
    return figure, params


CHECKS: dict[str, Callable] = {
    "quadruped-flips": quadruped_flips,
    "arm-start-contact": arm_start_contact,
    "arm-random-grasp": arm_random_grasp,
    "arm-joint-limits": arm_joint_limits,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("checks", nargs="*", help=f"any of {', '.join(CHECKS)} (default: all)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--genomes", type=int, default=None, help="override each check's count")
    parser.add_argument("--steps", type=int, default=None, help="override each check's steps")
    parser.add_argument(
        "--gains", type=float, nargs="+", default=[0.1, 0.2, 0.3], help="quadruped motor gains"
    )
    args = parser.parse_args()
    unknown = [c for c in args.checks if c not in CHECKS]
    if unknown:
        parser.error(f"unknown check(s) {', '.join(unknown)}; known: {', '.join(CHECKS)}")
    print("| check | measured | parameters | CPU s | wall s |")
    print("|---|---|---|---|---|")
    for name in args.checks or list(CHECKS):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        figure, params = CHECKS[name](args.seed, args.genomes, args.steps, args.gains)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        print(f"| {name} | {figure} | {params} | {cpu:.1f} | {wall:.1f} |", flush=True)


if __name__ == "__main__":
    main()
