"""Shared pybullet plumbing for the robot tasks: a private DIRECT client and per-evaluation
rebuilds.

Each task instance owns one DIRECT client (clients are isolated; ``physicsClientId`` is passed
everywhere). Every evaluation starts with ``resetSimulation`` and a full rebuild, which is
bit-deterministic and history-independent; ``resetSimulation`` also resets gravity, time step
and solver settings, so :meth:`Sim.reset` re-applies all of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.task import Task
from evo_iupg.common.tasks.bullet import p

#: The paper's evolutionary settings for both robots (III-E, IV): 200 genomes, 1000 time steps
#: per environment, per-gene mutation probability 0.05, runs of 30 CPU hours.
PAPER_ROBOT_PRESET: dict = {
    "population": 200,
    "steps_per_env": 1000,
    "mutation_rate": 0.05,
    "budget.cpu_s": 30 * 3600.0,
}


@dataclass(frozen=True)
class PhysicsSettings:
    """One control step = ``substeps`` physics steps of ``dt``."""

    dt: float = 0.01
    substeps: int = 5
    solver_iterations: int = 10
    gravity: float = -9.81
    use_dantzig: bool = False

    @property
    def control_dt(self) -> float:
        return self.dt * self.substeps


class Sim:
    def __init__(self, settings: PhysicsSettings, gui: bool = False) -> None:
        self.settings = settings
        self.cid = p.connect(p.GUI if gui else p.DIRECT)

    def reset(self) -> None:
        s, cid = self.settings, self.cid
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, s.gravity, physicsClientId=cid)
        params = {
            "fixedTimeStep": s.control_dt,
            "numSubSteps": s.substeps,
            "numSolverIterations": s.solver_iterations,
            "deterministicOverlappingPairs": 1,
        }
        if s.use_dantzig:
            params["constraintSolverType"] = p.CONSTRAINT_SOLVER_LCP_DANTZIG
        p.setPhysicsEngineParameter(**params, physicsClientId=cid)

    def ground(self, friction: float) -> int:
        cid = self.cid
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        plane = p.createMultiBody(0, shape, physicsClientId=cid)
        p.changeDynamics(plane, -1, lateralFriction=friction, physicsClientId=cid)
        return plane

    #: seconds spent inside physics steps, counted only once set to a number (``evo bench``)
    physics_s: float | None = None

    def stepper(self) -> Callable[..., Any]:
        """The call that advances one control step (``substeps`` physics steps); tasks bind it
        once per episode. Timed when :attr:`physics_s` is a number, bare otherwise."""
        if self.physics_s is None:
            return p.stepSimulation
        clock = time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            out = p.stepSimulation(*args, **kwargs)
            self.physics_s = (self.physics_s or 0.0) + clock() - t0
            return out

        return timed

    def close(self) -> None:
        if self.cid is not None and p.isConnected(self.cid):
            p.disconnect(self.cid)
        self.cid = None


class LinkTable:
    """The link arrays of one ``createMultiBody`` call, built link by link.

    Every joint is revolute with its frame at the link frame; links without a collider are the
    carriers of a joint's second or third DOF (notes: they need an explicit inertia, else
    pybullet gives them none). :meth:`create` applies joint limits, switches the default
    velocity motors off (they would brake every joint) and returns the body.
    """

    def __init__(self, dummy_mass: float, dummy_inertia: float) -> None:
        self.dummy_mass = dummy_mass
        self.dummy_inertia = dummy_inertia
        self.masses: list[float] = []
        self.shapes: list[int] = []
        self.visuals: list[int] = []
        self.positions: list[tuple[float, float, float]] = []
        self.inertial: list[tuple[float, float, float]] = []
        self.parents: list[int] = []
        self.axes: list[tuple[float, float, float]] = []

    def add(
        self,
        mass: float,
        shape: int,
        visual: int,
        position: tuple[float, float, float],
        inertial: tuple[float, float, float],
        parent: int,
        axis: tuple[float, float, float],
    ) -> int:
        """Append a link; returns its index as a parent (pybullet counts the base as 0)."""
        self.masses.append(mass)
        self.shapes.append(shape)
        self.visuals.append(visual)
        self.positions.append(position)
        self.inertial.append(inertial)
        self.parents.append(parent)
        self.axes.append(axis)
        return len(self.masses)

    def carrier(
        self, position: tuple[float, float, float], parent: int, axis: tuple[float, float, float]
    ) -> int:
        """A collider-less link that only carries one more DOF of a joint."""
        return self.add(self.dummy_mass, -1, -1, position, (0.0, 0.0, 0.0), parent, axis)

    def create(
        self,
        cid: int,
        base_mass: float,
        base_shape: int,
        base_visual: int,
        base_position: tuple[float, float, float],
        limits: list[tuple[float, float]] | tuple[tuple[float, float], ...],
        friction: dict[int, float] | None = None,
    ) -> int:
        """``friction``: lateral friction per collision shape (links using that shape)."""
        n = len(self.masses)
        if len(limits) != n:
            raise ValueError(f"{len(limits)} joint limits for {n} links")
        body = p.createMultiBody(
            baseMass=base_mass,
            baseCollisionShapeIndex=base_shape,
            baseVisualShapeIndex=base_visual,
            basePosition=base_position,
            linkMasses=self.masses,
            linkCollisionShapeIndices=self.shapes,
            linkVisualShapeIndices=self.visuals,
            linkPositions=self.positions,
            linkOrientations=[(0, 0, 0, 1)] * n,
            linkInertialFramePositions=self.inertial,
            linkInertialFrameOrientations=[(0, 0, 0, 1)] * n,
            linkParentIndices=self.parents,
            linkJointTypes=[p.JOINT_REVOLUTE] * n,
            linkJointAxis=self.axes,
            physicsClientId=cid,
        )
        for j in range(n):
            lo, hi = limits[j]
            kw: dict = {"jointLowerLimit": lo, "jointUpperLimit": hi}
            if self.shapes[j] == -1:
                kw["localInertiaDiagonal"] = (self.dummy_inertia,) * 3
            elif friction and self.shapes[j] in friction:
                kw["lateralFriction"] = friction[self.shapes[j]]
            p.changeDynamics(body, j, physicsClientId=cid, **kw)
        p.setJointMotorControlArray(
            body, list(range(n)), p.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=cid
        )
        return body


class SimulatedTask(Task):
    """What the pybullet tasks share: a private client opened on first use and released by
    :meth:`close`, and headless frames from the TinyRenderer for ``evo replay``."""

    physics: PhysicsSettings
    _sim: Sim | None = None
    _robot: int = -1
    #: camera (distance, yaw, pitch) around the point :meth:`camera_target` returns
    camera: ClassVar[tuple[float, float, float]] = (5.0, 200.0, -30.0)

    #: open the pybullet GUI instead of a DIRECT client (``evo replay`` on a display)
    gui: bool = False

    @property
    def sim(self) -> Sim:
        if self._sim is None:
            self._sim = Sim(self.physics, gui=self.gui)
        return self._sim

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None

    def motor_forces(self) -> list[float]:
        """Torque caps of the motors in joint order (also used by ``evo bench``)."""
        raise NotImplementedError

    def camera_target(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.5)

    def render_frame(self, width: int, height: int) -> np.ndarray:
        cid = self.sim.cid
        distance, yaw, pitch = self.camera
        view = p.computeViewMatrixFromYawPitchRoll(
            self.camera_target(), distance, yaw, pitch, 0.0, 2, physicsClientId=cid
        )
        proj = p.computeProjectionMatrixFOV(60.0, width / height, 0.1, 100.0, physicsClientId=cid)
        _, _, rgba, _, _ = p.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
