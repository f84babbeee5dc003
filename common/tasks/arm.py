"""Anthropomorphic arm with evolved hand morphology (Bongard 2011, III-A-2, Table I).

A fixed trunk, upper arm, forearm, hand and four fingers of three phalanges: 16 bodies, 18
actuated DOF (shoulder 2, elbow 1, wrist 3, one per phalanx joint). Each genome carries, next to
its CTRNN (18 motor + 3 hidden neurons, eq. 2), the length and radius of every phalanx and the
angular spacing of neighbouring fingers, so the hand is rebuilt for every evaluation.

The fingers leave the hand's lower hemisphere and curl toward its vertical axis: a claw facing
down. Environments: six objects (Table I: two spheres, two cylinders, two cubes, 1 kg) on the
ground directly below the hand, slightly to its left or right; environment i holds object i // 2
on side i % 2. Objectives, any non-empty subset of (``objectives`` = "GAL" bits):

- G (eq. 4): mean of the 12 range sensors (rays out of each phalanx's inner side that see only
  the object);
- A (eq. 5): active categorical perception over the hidden neurons' traces, normalised over the
  training set: terms toward environments with the same shape reward nearness, others
  distance. A couples environments; see :meth:`ArmTask.episode_in` for how its bound keeps the
  core's contract;
- L (eq. 6): [any tactile sensor on] x shoulder lift, max(0, angle / 30 deg).

Frames: z up; the trunk stands at the origin, the arm points along +x from the shoulder at the
trunk's top. Choices are recorded in docs/tasks.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode
from evo_iupg.common.tasks.bullet import p
from evo_iupg.common.tasks.ctrnn import CTRNN, CTRNNShape
from evo_iupg.common.tasks.sim import PAPER_ROBOT_PRESET, LinkTable, PhysicsSettings, SimulatedTask

DEG = math.pi / 180.0
N_FINGERS = 3 + 1
N_PHALANGES = 3 * N_FINGERS
N_TACTILE = N_PHALANGES + 1  # every phalanx and the palm
N_RAYS = N_PHALANGES
N_SENSORS = N_TACTILE + N_RAYS + 1  # + shoulder proprioception
N_MOTORS = 18
N_HIDDEN = 3
SHAPE = CTRNNShape(neurons=N_MOTORS + N_HIDDEN, sensors=N_SENSORS)

TRUNK = (0.05, 2.0)  # radius, length
UPPER_ARM = (0.1, 1.0)
FOREARM = (0.1, 1.0)
HAND_RADIUS = 0.25
LIMB_MASS = 1.0
FINGER_LATITUDE = 45 * DEG  # fingers leave the hand this far off its vertical (claw) axis
RAY_RANGE = 0.5  # beyond the phalanx surface; short rays are cheap (notes)
LIFT_RANGE = 30 * DEG
# the links that only carry a second or third DOF: light, but not so light that the solver
# struggles with the 13 kg hand hanging from them (0.01 kg gave 6 deg wrist overshoot)
DUMMY_MASS = 0.1
DUMMY_INERTIA = 1e-3

# (name, shape, size): radius for spheres, (radius, length) for cylinders, side for cubes
OBJECTS = (
    ("large sphere", "sphere", 0.35),
    ("large cylinder", "cylinder", (0.35, 0.7)),
    ("large cube", "cube", 0.7),
    ("small sphere", "sphere", 0.315),
    ("small cylinder", "cylinder", (0.315, 0.63)),
    ("small cube", "cube", 0.63),
)
N_ENVS = 2 * len(OBJECTS)
OBJECT_X = 2.25  # directly below the hand centre at rest
OBJECT_Y = 0.3  # "slightly to the left / right"

# joints: shoulder sagittal (lift), shoulder coronal, elbow coronal, wrist x3, then fingers
ARM_LIMITS = ((-30 * DEG, 30 * DEG),) * 6
PHALANX_LIMITS = ((-90 * DEG, 90 * DEG), (-60 * DEG, 60 * DEG), (-60 * DEG, 60 * DEG))
JOINT_LIMITS = ARM_LIMITS + PHALANX_LIMITS * N_FINGERS
SHOULDER_LIFT_JOINT = 0

OBJECTIVE_NAMES = ("G", "A", "L")
WORLD_GROUP, ROBOT_GROUP, OBJECT_GROUP = 1, 2, 4


def shape_of(env_id: int) -> str:
    return OBJECTS[env_id // 2][1]


def object_position(env_id: int) -> tuple[float, float]:
    return OBJECT_X, OBJECT_Y if env_id % 2 == 0 else -OBJECT_Y


@dataclass(frozen=True)
class Morphology:
    lengths: np.ndarray  # (12,) phalanx lengths, finger-major
    radii: np.ndarray  # (12,)
    azimuths: np.ndarray  # (4,) finger angles around the hand's vertical axis


def category_terms(trace: np.ndarray, others: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Eq. 5's terms of one environment's hidden trace (t, 3) against others (m, t, 3).

    ``same[n]``: environment n holds an object of the same shape. Returns (m, t) terms in [0, 1].
    """
    d = np.sqrt(np.sum((others - trace[None, :, :]) ** 2, axis=2)) / math.sqrt(N_HIDDEN)
    return np.where(same[:, None], 1.0 - d, d)


def categorisation_step(
    y: np.ndarray, earlier: np.ndarray, same: np.ndarray, training_set_size: int
) -> float:
    """The A value yielded at one step: 1 - (2 / |TS|) sum_n (1 - term(m, n, j)) over the
    environments ``earlier`` (rows: their hidden values at this step) already simulated.

    Knowing step j of environment m fixes the ordered pairs (m, n) and (n, m); until then the
    bound counts them at 1. So this is how far the bound's A falls, in units of one step."""
    if earlier.shape[0] == 0:
        return 1.0
    d = np.sqrt(np.sum((earlier - y) ** 2, axis=1)) / math.sqrt(N_HIDDEN)
    terms = np.where(same, 1.0 - d, d)
    return 1.0 - 2.0 / training_set_size * float(np.sum(1.0 - terms))


def categorisation_values(traces: Mapping[int, np.ndarray], training_set: Sequence[int]) -> dict:
    """Exact per-environment A (eq. 5) over the training set, from every environment's trace."""
    envs = list(training_set)
    stack = np.stack([np.asarray(traces[e], dtype=np.float64) for e in envs])
    out = {}
    for a, env in enumerate(envs):
        same = np.array([shape_of(env) == shape_of(n) for n in envs])
        terms = category_terms(stack[a], stack, same)  # self term: d = 0, same shape -> 1
        # fsum rounds once, so the value does not depend on the order of the training set
        # (a replay lists the environments sorted, the run in the order they were added)
        out[env] = math.fsum(terms.ravel().tolist()) / (terms.shape[1] * len(envs))
    return out


class ArmTask(SimulatedTask):
    name: ClassVar[str] = "arm"
    camera: ClassVar[tuple[float, float, float]] = (4.5, 60.0, -20.0)
    couples_environments: ClassVar[bool] = True
    _object: int = -1
    _layout: ArmLayout | None = None
    fields: ClassVar[dict[str, Field]] = {
        "objectives": Field("bits", "111", None, None, "which of G, A, L to evolve (e.g. 101)"),
        "thresholds": Field("floats", [0.85, 0.85, 0.85], 0.0, 1.0, "G, A, L success thresholds"),
        "physics.dt": Field(float, 0.01, 1e-4, 0.05, "physics time step (s)"),
        "physics.substeps": Field(int, 2, 1, 50, "physics steps per control step"),
        "physics.solver_iterations": Field(int, 100, 1, 500, "solver iterations"),
        "physics.dantzig": Field(bool, False, None, None, "Dantzig LCP solver (else PGS)"),
        "robot.arm_force": Field(
            float, 800.0, 1.0, 1e5, "shoulder torque cap (elbow 3/4, wrist 1/4)"
        ),
        "robot.finger_force": Field(float, 60.0, 0.1, 1e4, "phalanx joint torque cap"),
        "robot.motor_gain": Field(float, 0.05, 0.001, 1.0, "position gain of the motors"),
        "sensor_noise": Field(float, 0.01, 0.0, 0.5, "tactile flip probability per step"),
        "ray_range": Field(float, RAY_RANGE, 0.01, 10.0, "range sensor reach beyond the surface"),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": PAPER_ROBOT_PRESET,
        # A alone (010): the subset that conquers environments in minutes, so a first run
        # shows stopping at work (seed 1, 2 workers: 3 of 12 in its 150 s, 13 % of the steps
        # saved); with all three the front holds most of its 30 genomes and stops nothing
        "small": {
            "population": 30,
            "steps_per_env": 100,
            "mutation_rate": 0.05,
            "objectives": "010",
            "thresholds": [0.1, 0.55, 0.05],
            "budget.wall_s": 150.0,
        },
        # the paper's population, mutation and thresholds sized to a 2-core machine: 10 s
        # simulated per environment at a 0.05 s control step, 20 CPU minutes on each core;
        # Pareto dominance because A is 1 for everyone on a single environment (docs/tasks.md)
        "medium": {
            "population": 200,
            "steps_per_env": 200,
            "physics.substeps": 5,
            "mutation_rate": 0.05,
            "thresholds": [0.85, 0.85, 0.85],
            "dominance": "pareto",
            "budget.cpu_s": 2400.0,
        },
        "tiny": {
            "population": 6,
            "steps_per_env": 40,
            "mutation_rate": 0.1,
            "thresholds": [0.0, 0.5, 0.0],
            "ray_range": 3.0,
            "sensor_noise": 0.2,
            "budget.evaluations": 60,
        },
    }

    def __init__(self, config: Mapping[str, Any]) -> None:
        super().__init__(config)
        bits = str(config["objectives"])
        if len(bits) != 3 or set(bits) - {"0", "1"} or "1" not in bits:
            raise BadInput(f"config key 'objectives': {bits!r} is not one of 100, 010, ... 111")
        self.selected = tuple(i for i, b in enumerate(bits) if b == "1")
        thresholds = [float(x) for x in config["thresholds"]]
        if len(thresholds) != 3:
            raise BadInput("config key 'thresholds': the arm needs 3 values (G, A, L)")
        self._thresholds = thresholds
        self.physics = PhysicsSettings(
            dt=float(config["physics.dt"]),
            substeps=int(config["physics.substeps"]),
            solver_iterations=int(config["physics.solver_iterations"]),
            use_dantzig=bool(config["physics.dantzig"]),
        )
        self.arm_force = float(config["robot.arm_force"])
        self.finger_force = float(config["robot.finger_force"])
        self.gain = float(config["robot.motor_gain"])
        self.flip_probability = float(config["sensor_noise"])
        self.ray_range = float(config["ray_range"])
        self.space = BoxSpace.of(
            [
                GeneBlock("phalanx_length", N_PHALANGES, 0.01, 0.6),
                GeneBlock("phalanx_radius", N_PHALANGES, 0.015, 0.3),
                GeneBlock("finger_spacing", N_FINGERS - 1, -math.pi, math.pi),
                *SHAPE.gene_blocks(),
            ]
        )
        self._n_morph = 2 * N_PHALANGES + N_FINGERS - 1
        lo = np.array([lim[0] for lim in JOINT_LIMITS])
        hi = np.array([lim[1] for lim in JOINT_LIMITS])
        self._joint_lo, self._joint_span = lo, hi - lo

    # ---------------------------------------------------------------- declarations
    @property
    def objectives(self) -> tuple[Objective, ...]:
        return tuple(Objective(OBJECTIVE_NAMES[k], 1.0, self._thresholds[k]) for k in self.selected)

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(N_ENVS))

    def morphology(self, genome: np.ndarray) -> Morphology:
        s = self.space.slices()
        spacing = genome[s["finger_spacing"]]
        azimuths = np.concatenate([[0.0], np.cumsum(spacing)])
        return Morphology(genome[s["phalanx_length"]], genome[s["phalanx_radius"]], azimuths)

    def controller_genes(self, genome: np.ndarray) -> np.ndarray:
        return np.asarray(genome[self._n_morph :])

    # ---------------------------------------------------------------- the world
    def motor_forces(self) -> list[float]:
        """Torque caps: the shoulder carries the whole arm (~13 kg of hand at 2.5 m), the
        wrist only the hand; a wrist as strong as the shoulder slams into its limits."""
        a = self.arm_force
        return [a, a, 0.75 * a, 0.25 * a, 0.25 * a, 0.25 * a] + [self.finger_force] * N_PHALANGES

    def build(
        self, env_id: int, visual: bool = False, genome: np.ndarray | None = None
    ) -> tuple[int, int, Any]:
        """Reset the world and build ground, this genome's arm and the object of ``env_id``."""
        if genome is None:
            raise ValueError("the arm's body depends on the genome: pass genome=")
        sim = self.sim
        sim.reset()
        cid = sim.cid
        plane = sim.ground(1.0)
        p.setCollisionFilterGroupMask(plane, -1, WORLD_GROUP, -1, physicsClientId=cid)
        robot, layout = build_arm(cid, self.morphology(genome), visual, self.ray_range)
        obj = build_object(cid, env_id, visual)
        self._robot, self._object, self._layout = robot, obj, layout
        return robot, obj, layout

    # ---------------------------------------------------------------- simulation
    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        return self.episode_in(genome, env_id, rng, (env_id,), {})

    def episode_in(
        self,
        genome: np.ndarray,
        env_id: int,
        rng: np.random.Generator,
        training_set: Sequence[int],
        done: Mapping[int, Any],
    ) -> Episode:
        """Simulate; for A yield how far the bound falls once each step is known.

        With the pairwise terms of eq. 5 over ordered pairs of training environments, unknown
        terms count at 1. Step j of environment m turns the pairs (m, n) and (n, m) for every
        environment n already simulated into their true terms (the self term is 1), so the
        yielded value is 1 - (2 / |TS|) sum_n (1 - term(m, n, j)) <= 1: the bound falls, and
        after the last step the mean over environments is exactly the mean of eq. 5's A.
        :meth:`finish_values` then gives each environment its own exact A.
        """
        robot, obj, layout = self.build(env_id, self.visual, genome)
        traces, same = self._done_before(env_id, training_set, done)
        return self._run(robot, obj, layout, genome, rng, traces, same, len(training_set))

    def _done_before(
        self, env_id: int, training_set: Sequence[int], done: Mapping[int, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Hidden traces (m, t, 3) of the training environments simulated before ``env_id``
        and whether each holds an object of its shape: what A's per-step value is taken on."""
        earlier = [n for n in done if n != env_id and n in training_set]
        traces = (
            np.stack([np.asarray(done[n]["hidden"], dtype=np.float64) for n in earlier])
            if earlier
            else np.zeros((0, self.steps_per_env, N_HIDDEN))
        )
        same = np.array([shape_of(n) == shape_of(env_id) for n in earlier], dtype=bool)
        return traces, same

    def replay_contributions(
        self,
        env_id: int,
        steps: Sequence[Sequence[float]],
        extra: Any,
        training_set: Sequence[int],
        done: Mapping[int, Any],
    ) -> Sequence[Sequence[float]]:
        """A's per-step value depends on which environments ran before: recompute it from the
        recorded hidden trace against those of ``done``, exactly as :meth:`episode_in` does."""
        if 1 not in self.selected:
            return steps
        a = self.selected.index(1)
        hidden = np.asarray(extra["hidden"], dtype=np.float64)
        traces, same = self._done_before(env_id, training_set, done)
        out = []
        for j, h in enumerate(steps):
            row = list(h)
            row[a] = categorisation_step(hidden[j], traces[:, j, :], same, len(training_set))
            out.append(tuple(row))
        return out

    def _run(
        self,
        robot: int,
        obj: int,
        layout: Any,
        genome: np.ndarray,
        rng: np.random.Generator,
        traces: np.ndarray,
        same: np.ndarray,
        n_training: int,
    ) -> Episode:
        cid = self.sim.cid
        step = self.sim.stepper()
        t = self.steps_per_env
        net = CTRNN(SHAPE, self.controller_genes(genome), self.physics.control_dt)
        flips = (rng.random((t, N_TACTILE)) < self.flip_probability).tolist()
        joints = layout.joints
        forces = self.motor_forces()
        gains = [self.gain] * N_MOTORS
        lo, span = self._joint_lo, self._joint_span
        tactile_links = layout.tactile_links
        hidden = np.zeros((t, N_HIDDEN))
        selected = self.selected
        sensors = np.zeros(N_SENSORS)
        for j in range(t):
            touching, ranges = sense(cid, robot, obj, layout)
            # tactile readings, each flipped with the noise probability
            flip = flips[j]
            any_touch = False
            for k, link in enumerate(tactile_links):
                on = (link in touching) != flip[k]
                sensors[k] = 1.0 if on else 0.0
                any_touch = any_touch or on
            sensors[N_TACTILE : N_TACTILE + N_RAYS] = ranges
            g = sum(ranges) / N_RAYS
            lift = p.getJointState(robot, joints[SHOULDER_LIFT_JOINT], physicsClientId=cid)[0]
            sensors[-1] = lift / LIFT_RANGE
            out = net.step(sensors)
            y = out[N_MOTORS:]
            hidden[j] = y
            a_value = categorisation_step(y, traces[:, j, :], same, n_training)
            l_value = max(0.0, lift / LIFT_RANGE) if any_touch else 0.0
            full = (g, a_value, min(1.0, l_value))
            desired = (lo + out[:N_MOTORS] * span).tolist()
            p.setJointMotorControlArray(
                robot,
                joints,
                p.POSITION_CONTROL,
                targetPositions=desired,
                forces=forces,
                positionGains=gains,
                physicsClientId=cid,
            )
            step(physicsClientId=cid)
            yield tuple(full[k] for k in selected)
        return {"hidden": hidden}

    def coupled_objectives(self) -> tuple[int, ...]:
        return (self.selected.index(1),) if 1 in self.selected else ()

    def finish_values(
        self,
        values: dict[int, list[float]],
        extras: Mapping[int, Any],
        training_set: Sequence[int],
    ) -> dict[int, list[float]]:
        if 1 not in self.selected:
            return values
        position = self.selected.index(1)
        exact = categorisation_values({e: extras[e]["hidden"] for e in training_set}, training_set)
        out = {}
        for env, v in values.items():
            row = list(v)
            if env in exact:
                row[position] = exact[env]
            out[env] = row
        return out

    def camera_target(self) -> tuple[float, float, float]:
        return (1.6, 0.0, 1.0)


@dataclass(frozen=True)
class ArmLayout:
    joints: list[int]  # motor order: the 18 actuated joints
    tactile_links: list[int]  # 12 phalanges then the palm
    phalanx_links: list[int]
    ray_local: np.ndarray  # (12, 2, 3): each ray's start and end in its phalanx's frame
    ray_radius: np.ndarray  # (12,): the phalanx radius (the ray starts on its centre line)
    ray_range: float


def sense(cid: int, robot: int, obj: int, layout: ArmLayout) -> tuple[set[int], list[float]]:
    """Links touching the object, and the 12 range values. Each phalanx casts a ray from its
    centre line at mid-length out of its inner side; the value is 1 - d / ``ray_range`` for a hit
    on the object at distance d beyond the phalanx surface (1 when the object presses into the
    phalanx), 0 when the ray misses. The rays see only the object (its own collision group)."""
    touching = {c[3] for c in p.getContactPoints(robot, obj, physicsClientId=cid)}
    states = p.getLinkStates(robot, layout.phalanx_links, physicsClientId=cid)
    starts, ends = [], []
    for k, st in enumerate(states):
        pos, orn = st[0], st[1]  # the centre of mass: the phalanx's middle
        a, b = layout.ray_local[k]
        starts.append(p.multiplyTransforms(pos, orn, a, (0, 0, 0, 1))[0])
        ends.append(p.multiplyTransforms(pos, orn, b, (0, 0, 0, 1))[0])
    hits = p.rayTestBatch(starts, ends, collisionFilterMask=OBJECT_GROUP, physicsClientId=cid)
    reach, radius = layout.ray_range, layout.ray_radius
    ranges = []
    for k, hit in enumerate(hits):
        if hit[0] < 0:
            ranges.append(0.0)
        else:
            beyond = hit[2] * (radius[k] + reach) - radius[k]
            ranges.append(1.0 - min(1.0, max(0.0, beyond / reach)))
    return touching, ranges


def _quat_z_to_x() -> tuple[float, ...]:
    return tuple(p.getQuaternionFromEuler((0.0, math.pi / 2, 0.0)))


X_AXIS = np.array([1.0, 0.0, 0.0])


def _quat_z_to(direction: np.ndarray) -> tuple[float, ...]:
    """The shortest rotation taking +z (a capsule's axis) onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if direction[2] > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(s, float(np.dot(z, direction)))
    return tuple(p.getQuaternionFromAxisAngle(tuple(axis / s), angle))


def build_arm(
    cid: int, morph: Morphology, visual: bool, ray_range: float = RAY_RANGE
) -> tuple[int, ArmLayout]:
    """The arm as one multibody with a fixed trunk base; link frames sit at the joints."""
    links = LinkTable(dummy_mass=DUMMY_MASS, dummy_inertia=DUMMY_INERTIA)
    link = links.add
    along_x = _quat_z_to_x()

    def vis(kind: int, **kw: Any) -> int:
        if not visual:
            return -1
        return p.createVisualShape(kind, rgbaColor=(0.8, 0.6, 0.4, 1), physicsClientId=cid, **kw)

    def limb(
        radius: float,
        length: float,
        direction: np.ndarray = X_AXIS,
        orientation: tuple[float, ...] = along_x,
    ) -> tuple[int, int]:
        """A capsule from the link frame's origin along ``direction``."""
        off = tuple(direction * length / 2)
        shape = p.createCollisionShape(
            p.GEOM_CAPSULE,
            radius=radius,
            height=length,
            collisionFramePosition=off,
            collisionFrameOrientation=orientation,
            physicsClientId=cid,
        )
        v = vis(
            p.GEOM_CAPSULE,
            radius=radius,
            length=length,
            visualFramePosition=off,
            visualFrameOrientation=orientation,
        )
        return shape, v

    tr_r, tr_l = TRUNK
    trunk_shape = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=tr_r, height=tr_l, physicsClientId=cid
    )
    trunk_vis = vis(p.GEOM_CYLINDER, radius=tr_r, length=tr_l)
    lift_axis = (0.0, -1.0, 0.0)  # positive angle raises the arm
    yaw_axis = (0.0, 0.0, 1.0)
    roll_axis = (1.0, 0.0, 0.0)
    # shoulder: sagittal (lift) then coronal (horizontal swing), at the trunk's top
    sh = links.carrier((0, 0, tr_l / 2), 0, lift_axis)
    ua_shape, ua_vis = limb(*UPPER_ARM)
    upper = link(LIMB_MASS, ua_shape, ua_vis, (0, 0, 0), (UPPER_ARM[1] / 2, 0, 0), sh, yaw_axis)
    fa_shape, fa_vis = limb(*FOREARM)
    fore = link(
        LIMB_MASS,
        fa_shape,
        fa_vis,
        (UPPER_ARM[1], 0, 0),
        (FOREARM[1] / 2, 0, 0),
        upper,
        yaw_axis,
    )
    w1 = links.carrier((FOREARM[1], 0, 0), fore, lift_axis)
    w2 = links.carrier((0, 0, 0), w1, yaw_axis)
    hand_off = (HAND_RADIUS, 0.0, 0.0)
    hand_shape = p.createCollisionShape(
        p.GEOM_SPHERE, radius=HAND_RADIUS, collisionFramePosition=hand_off, physicsClientId=cid
    )
    hand_vis = vis(p.GEOM_SPHERE, radius=HAND_RADIUS, visualFramePosition=hand_off)
    hand = link(LIMB_MASS, hand_shape, hand_vis, (0, 0, 0), hand_off, w2, roll_axis)

    phalanx_links: list[int] = []
    ray_local = []
    ray_radius: list[float] = []
    lat_s, lat_c = math.sin(FINGER_LATITUDE), math.cos(FINGER_LATITUDE)
    for f in range(N_FINGERS):
        # fingers leave the hand's lower hemisphere around its vertical (claw) axis, FINGER_LATITUDE
        # off it, along the surface normal (down and outward); phi is the finger's angle around
        # that axis (0: forward, +x) and every phalanx joint curls the finger toward the axis
        phi = float(morph.azimuths[f])
        radial = np.array([math.cos(phi), math.sin(phi), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        along = lat_s * radial + lat_c * down  # the finger's direction at rest
        flexor = -lat_c * radial + lat_s * down  # its inner side: where curling moves it
        curl_axis = (-math.sin(phi), math.cos(phi), 0.0)  # positive angle curls inward
        orn = _quat_z_to(along)
        parent = hand
        pos = tuple(np.array(hand_off) + HAND_RADIUS * along)
        for k in range(3):
            i = 3 * f + k
            length, radius = float(morph.lengths[i]), float(morph.radii[i])
            shape, v = limb(radius, length, along, orn)
            parent = link(LIMB_MASS, shape, v, pos, tuple(along * length / 2), parent, curl_axis)
            phalanx_links.append(parent - 1)
            # the range ray, in the frame of the phalanx's centre of mass (its middle)
            ray_local.append(((0.0, 0.0, 0.0), tuple(flexor * (radius + ray_range))))
            ray_radius.append(radius)
            pos = tuple(along * length)

    robot = links.create(cid, 0.0, trunk_shape, trunk_vis, (0, 0, tr_l / 2), JOINT_LIMITS)
    n = len(links.masses)
    for j in range(-1, n):
        p.setCollisionFilterGroupMask(
            robot, j, ROBOT_GROUP, WORLD_GROUP | OBJECT_GROUP, physicsClientId=cid
        )
    layout = ArmLayout(
        joints=list(range(n)),
        tactile_links=[*phalanx_links, hand - 1],
        phalanx_links=phalanx_links,
        ray_local=np.array(ray_local),
        ray_radius=np.array(ray_radius),
        ray_range=ray_range,
    )
    return robot, layout


def build_object(cid: int, env_id: int, visual: bool) -> int:
    _, kind, size = OBJECTS[env_id // 2]
    x, y = object_position(env_id)
    if kind == "sphere":
        shape = p.createCollisionShape(p.GEOM_SPHERE, radius=size, physicsClientId=cid)
        v = p.createVisualShape(p.GEOM_SPHERE, radius=size, physicsClientId=cid) if visual else -1
        z = size
    elif kind == "cylinder":
        r, length = size
        shape = p.createCollisionShape(
            p.GEOM_CYLINDER, radius=r, height=length, physicsClientId=cid
        )
        v = (
            p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=length, physicsClientId=cid)
            if visual
            else -1
        )
        z = length / 2
    else:
        half = (size / 2,) * 3
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        v = p.createVisualShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid) if visual else -1
        z = size / 2
    obj = p.createMultiBody(1.0, shape, v, basePosition=(x, y, z), physicsClientId=cid)
    p.setCollisionFilterGroupMask(obj, -1, OBJECT_GROUP, -1, physicsClientId=cid)
    return obj
