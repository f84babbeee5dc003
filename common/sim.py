"""Shared pybullet plumbing for the robot tasks: a private DIRECT client and per-evaluation
rebuilds.

Each task instance owns one DIRECT client (clients are isolated; ``physicsClientId`` is passed
everywhere). Every evaluation starts with ``resetSimulation`` and a full rebuild, which is
bit-deterministic and history-independent; ``resetSimulation`` also resets gravity, time step
and solver settings, so :meth:`Sim.reset` re-applies all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import pybullet as p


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
    def __init__(self, settings: PhysicsSettings) -> None:
        self.settings = settings
        self.cid = p.connect(p.DIRECT)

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

    def step(self) -> None:
        """One control step (``substeps`` physics steps)."""
        p.stepSimulation(physicsClientId=self.cid)

    def close(self) -> None:
        if self.cid is not None and p.isConnected(self.cid):
            p.disconnect(self.cid)
        self.cid = None
