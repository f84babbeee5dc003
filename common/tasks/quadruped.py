"""Quadruped locomotion toward 12 targets (Bongard 2011, III-A-1).

Two 2 x 1 x 0.25 m trunk halves on a 2-DOF waist, four legs (radius 0.1 m, length 1 m) on
2-DOF hips: ten motors driven by a 10-neuron CTRNN fed by 4 tactile and 3 distance sensors.
Environment i places a target 10 m away at angle a_i = -pi/4 + i pi/22 from straight ahead.
Objectives f1..f3: the mean over the evaluation of the left-shoulder, right-shoulder and
midpoint distance sensors, max(0, 1 - d / 10 m).

Frames: pybullet's z is up; the robot faces +y, so the paper's ground coordinates (x, z) are
our (x, y). Joint-axis and physics choices are explained in docs/tasks.md.

Per control step (the paper's order): read sensors, yield H = the three distance sensors,
update the CTRNN once, set the ten desired angles, advance the physics. The loop is kept lean:
the evaluator's per-step cost should stay within 1.25x raw physics stepping (``evo bench``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.task import Episode
from evo_iupg.common.tasks.bullet import p
from evo_iupg.common.tasks.ctrnn import CTRNN, CTRNNShape
from evo_iupg.common.tasks.sim import PAPER_ROBOT_PRESET, LinkTable, PhysicsSettings, SimulatedTask

N_ENVS = 12
TARGET_DISTANCE = 10.0
SENSOR_RANGE = 10.0

# Body plan (metres, kilograms).
HALF_EXTENTS = (1.0, 0.5, 0.125)  # each trunk half: 2 m wide (x), 1 m long (y), 0.25 m thick
LEG_RADIUS = 0.1
LEG_LENGTH = 1.0
HIP_X = 0.9  # legs hang from the outer corners of the body
HIP_Y = 0.4
DEG = math.pi / 180.0

# Joint order = motor order = CTRNN motor neuron order.
JOINT_NAMES = (
    "waist_coronal",
    "waist_sagittal",
    "front_left_coronal",
    "front_left_sagittal",
    "front_right_coronal",
    "front_right_sagittal",
    "rear_left_coronal",
    "rear_left_sagittal",
    "rear_right_coronal",
    "rear_right_sagittal",
)
JOINT_LIMITS = (
    (-50 * DEG, 50 * DEG),
    (-10 * DEG, 10 * DEG),
    *(((-50 * DEG, 50 * DEG), (-20 * DEG, 20 * DEG)) * 4),
)
FRONT_HALF_LINK = 1
LEG_LINKS = (3, 5, 7, 9)  # the links that carry the tactile sensors
N_SENSORS = 7  # 3 distance, then 4 tactile
SHAPE = CTRNNShape(neurons=10, sensors=N_SENSORS)


def target_position(env_id: int, distance: float = TARGET_DISTANCE) -> tuple[float, float]:
    """Target i on the arc from -45 deg (left) to +45 deg (right) of straight ahead (+y)."""
    angle = -math.pi / 4 + env_id * math.pi / (2 * (N_ENVS - 1))
    return distance * math.sin(angle), distance * math.cos(angle)


@dataclass(frozen=True)
class Body:
    trunk_mass: float
    leg_mass: float
    motor_force: float
    motor_gain: float
    friction: float


class QuadrupedTask(SimulatedTask):
    name: ClassVar[str] = "quadruped"
    camera: ClassVar[tuple[float, float, float]] = (9.0, 200.0, -30.0)
    fields: ClassVar[dict[str, Field]] = {
        "thresholds": Field("floats", [0.5, 0.4, 0.5], 0.0, 1.0, "f1, f2, f3 success thresholds"),
        "physics.dt": Field(float, 0.01, 1e-4, 0.05, "physics time step (s)"),
        "physics.substeps": Field(int, 5, 1, 50, "physics steps per control step"),
        "physics.solver_iterations": Field(int, 10, 1, 500, "PGS solver iterations"),
        "robot.trunk_mass": Field(float, 5.0, 0.01, 1000.0, "mass of each trunk half (kg)"),
        "robot.leg_mass": Field(float, 1.0, 0.01, 1000.0, "mass of each leg (kg)"),
        "robot.motor_force": Field(float, 50.0, 0.1, 10_000.0, "motor torque cap (N m)"),
        "robot.motor_gain": Field(float, 0.1, 0.001, 1.0, "position gain of the motors"),
        "robot.friction": Field(float, 1.2, 0.0, 10.0, "lateral friction of feet and ground"),
        "sensor_noise": Field(float, 0.01, 0.0, 0.5, "tactile flip probability per step"),
        "target_distance": Field(
            float, TARGET_DISTANCE, 0.5, 100.0, "distance of each target from the start (m)"
        ),
        "sensor_range": Field(
            float, SENSOR_RANGE, 0.1, 100.0, "distance at which a distance sensor reads 0 (m)"
        ),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": PAPER_ROBOT_PRESET,
        # the paper's population, mutation and thresholds over a 25 s episode (500 control
        # steps of 0.05 s) and 40 CPU minutes: calibration in docs/tasks.md
        "medium": {
            "population": 200,
            "steps_per_env": 500,
            "mutation_rate": 0.05,
            "thresholds": [0.5, 0.4, 0.5],
            "budget.cpu_s": 2400.0,
        },
        "small": {
            "population": 40,
            "steps_per_env": 200,
            "mutation_rate": 0.05,
            "thresholds": [0.2, 0.15, 0.2],
            "budget.wall_s": 600.0,
        },
        "tiny": {
            "population": 8,
            "steps_per_env": 30,
            "mutation_rate": 0.1,
            "thresholds": [0.03, 0.03, 0.03],
            "budget.evaluations": 80,
        },
    }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        thresholds = list(config["thresholds"])
        if len(thresholds) != 3:
            raise BadInput("config key 'thresholds': the quadruped needs 3 values (f1, f2, f3)")
        self._thresholds = tuple(float(x) for x in thresholds)
        self.physics = PhysicsSettings(
            dt=float(config["physics.dt"]),
            substeps=int(config["physics.substeps"]),
            solver_iterations=int(config["physics.solver_iterations"]),
        )
        self.body = Body(
            trunk_mass=float(config["robot.trunk_mass"]),
            leg_mass=float(config["robot.leg_mass"]),
            motor_force=float(config["robot.motor_force"]),
            motor_gain=float(config["robot.motor_gain"]),
            friction=float(config["robot.friction"]),
        )
        self.flip_probability = float(config["sensor_noise"])
        self.target_distance = float(config["target_distance"])
        self.sensor_range = float(config["sensor_range"])
        self.space = SHAPE.space()
        lo = np.array([lim[0] for lim in JOINT_LIMITS])
        hi = np.array([lim[1] for lim in JOINT_LIMITS])
        self._joint_lo, self._joint_span = lo, hi - lo

    # ---------------------------------------------------------------- declarations
    @property
    def objectives(self) -> tuple[Objective, ...]:
        names = ("left_shoulder", "right_shoulder", "midpoint")
        return tuple(Objective(n, 1.0, t) for n, t in zip(names, self._thresholds, strict=True))

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(N_ENVS))

    # ---------------------------------------------------------------- the world
    def motor_forces(self) -> list[float]:
        return [self.body.motor_force] * len(JOINT_NAMES)

    def build(
        self, env_id: int, visual: bool = False, genome: np.ndarray | None = None
    ) -> tuple[int, int]:
        """Reset the world and build ground, robot and target; returns (robot, target).
        (The body does not depend on the genome.)"""
        sim = self.sim
        sim.reset()
        cid = sim.cid
        sim.ground(self.body.friction)
        robot = build_robot(cid, self.body, visual)
        tx, ty = target_position(env_id, self.target_distance)
        shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.5, height=1.0, physicsClientId=cid)
        vis = (
            p.createVisualShape(
                p.GEOM_CYLINDER,
                radius=0.5,
                length=1.0,
                rgbaColor=(0.9, 0.2, 0.1, 1),
                physicsClientId=cid,
            )
            if visual
            else -1
        )
        target = p.createMultiBody(0, shape, vis, basePosition=(tx, ty, 0.5), physicsClientId=cid)
        return robot, target

    # ---------------------------------------------------------------- simulation
    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        robot, _ = self.build(env_id, self.visual)
        self._robot = robot
        return self._run(robot, env_id, genome, rng, None)

    def traced_episode(
        self, genome: np.ndarray, env_id: int, rng: np.random.Generator, trace: list
    ) -> Episode:
        """As :meth:`episode`, appending each step's sensor vector to ``trace``."""
        robot, _ = self.build(env_id, self.visual)
        self._robot = robot
        return self._run(robot, env_id, genome, rng, trace)

    def camera_target(self) -> tuple[float, float, float]:
        """Follow the robot, from behind and above."""
        (x, y, _), _ = p.getBasePositionAndOrientation(self._robot, physicsClientId=self.sim.cid)
        return (x, y + 2.0, 0.5)

    def _run(
        self,
        robot: int,
        env_id: int,
        genome: np.ndarray,
        rng: np.random.Generator,
        trace: list | None,
    ) -> Episode:
        cid = self.sim.cid
        t = self.steps_per_env
        net = CTRNN(SHAPE, genome, self.physics.control_dt)
        # the whole episode's tactile flips, drawn up front: a stopped evaluation has used a
        # prefix of exactly the noise a full one sees
        flips = (rng.random((t, 4)) < self.flip_probability).tolist()
        tx, ty = target_position(env_id, self.target_distance)
        joints = list(range(len(JOINT_NAMES)))
        forces = [self.body.motor_force] * len(joints)
        gains = [self.body.motor_gain] * len(joints)
        lo, span = self._joint_lo, self._joint_span
        legs = LEG_LINKS
        get_contacts = p.getContactPoints
        get_link = p.getLinkState
        to_matrix = p.getMatrixFromQuaternion
        set_motors = p.setJointMotorControlArray
        step = self.sim.stepper()
        position_control = p.POSITION_CONTROL
        inv_range = 1.0 / self.sensor_range
        sensors = [0.0] * N_SENSORS
        for j in range(t):
            touching = {c[3] for c in get_contacts(bodyA=robot, physicsClientId=cid)}
            flip = flips[j]
            for k in range(4):
                on = legs[k] in touching
                if flip[k]:
                    on = not on
                sensors[3 + k] = 1.0 if on else -1.0
            (cx, cy, _), orn = get_link(robot, FRONT_HALF_LINK, physicsClientId=cid)[:2]
            m = to_matrix(orn)
            # lateral axis (column 0) and forward axis (column 1) of the front half, in x, y
            ax, ay, fx, fy = m[0], m[3], m[1], m[4]
            d_left = math.hypot(cx - ax - tx, cy - ay - ty)
            d_right = math.hypot(cx + ax - tx, cy + ay - ty)
            d_mid = math.hypot(cx - 0.5 * fx - tx, cy - 0.5 * fy - ty)
            h = (
                max(0.0, 1.0 - d_left * inv_range),
                max(0.0, 1.0 - d_right * inv_range),
                max(0.0, 1.0 - d_mid * inv_range),
            )
            sensors[0], sensors[1], sensors[2] = h
            if trace is not None:
                trace.append(tuple(sensors))
            out = net.step(sensors)
            desired = (lo + out * span).tolist()
            set_motors(
                robot,
                joints,
                position_control,
                targetPositions=desired,
                forces=forces,
                positionGains=gains,
                physicsClientId=cid,
            )
            step(physicsClientId=cid)
            yield h


def _box(cid: int, half: tuple[float, float, float], offset: tuple[float, float, float]) -> int:
    return p.createCollisionShape(
        p.GEOM_BOX, halfExtents=half, collisionFramePosition=offset, physicsClientId=cid
    )


def build_robot(cid: int, body: Body, visual: bool = False) -> int:
    """The quadruped as one multibody; base = rear trunk half.

    Links: 0 waist (dummy), 1 front half, then per leg a hip dummy and the leg. Dummy links
    carry no collider and a tiny mass with explicit inertia (else pybullet gives them none).
    """
    _, hy, hz = HALF_EXTENTS
    leg_offset = (0.0, 0.0, -LEG_LENGTH / 2)
    leg_shape = p.createCollisionShape(
        p.GEOM_CAPSULE,
        radius=LEG_RADIUS,
        height=LEG_LENGTH - 2 * LEG_RADIUS,
        collisionFramePosition=leg_offset,
        physicsClientId=cid,
    )
    rear_shape = _box(cid, HALF_EXTENTS, (0.0, 0.0, 0.0))
    front_shape = _box(cid, HALF_EXTENTS, (0.0, hy, 0.0))

    def vis(kind: int, color: tuple[float, ...], **kw: Any) -> int:
        if not visual:
            return -1
        return p.createVisualShape(kind, rgbaColor=color, physicsClientId=cid, **kw)

    trunk_color, leg_color = (0.3, 0.4, 0.8, 1.0), (0.2, 0.2, 0.2, 1.0)
    rear_vis = vis(p.GEOM_BOX, trunk_color, halfExtents=HALF_EXTENTS)
    front_vis = vis(
        p.GEOM_BOX, trunk_color, halfExtents=HALF_EXTENTS, visualFramePosition=(0, hy, 0)
    )
    leg_vis = vis(
        p.GEOM_CAPSULE,
        leg_color,
        radius=LEG_RADIUS,
        length=LEG_LENGTH - 2 * LEG_RADIUS,
        visualFramePosition=leg_offset,
    )

    links = LinkTable(dummy_mass=0.01, dummy_inertia=1e-4)
    # waist: coronal (yaw, about z) then sagittal (pitch, about x), at the front edge of the rear
    waist = links.carrier((0, hy, 0), 0, (0, 0, 1))
    front = links.add(
        body.trunk_mass, front_shape, front_vis, (0, 0, 0), (0, hy, 0), waist, (1, 0, 0)
    )
    # at the outer corners: a support polygon as long and wide as the body
    hips = (
        (front, (-HIP_X, hy + HIP_Y, -hz)),
        (front, (HIP_X, hy + HIP_Y, -hz)),
        (0, (-HIP_X, -HIP_Y, -hz)),
        (0, (HIP_X, -HIP_Y, -hz)),
    )
    for parent, pos in hips:
        # coronal: sideways swing (about the forward axis y), sagittal: fore-aft (about x)
        hip = links.carrier(pos, parent, (0, 1, 0))
        links.add(body.leg_mass, leg_shape, leg_vis, (0, 0, 0), leg_offset, hip, (1, 0, 0))
    z0 = hz + LEG_LENGTH + 0.01
    robot = links.create(
        cid,
        body.trunk_mass,
        rear_shape,
        rear_vis,
        (0, -hy, z0),
        JOINT_LIMITS,
        friction={leg_shape: body.friction},  # the feet
    )
    return robot
