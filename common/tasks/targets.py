"""A synthetic Gymnasium environment for controlled tests of shaping's cost: ``Targets``.

Each instance (``reset(seed=i)``) draws a cue ``c`` in [-1, 1]^3; its target is
``y = sigmoid(s A c)`` for a fixed 3 x 3 matrix ``A`` (the same for every instance) and the
*spread* ``s``. The policy sees the cue (with small per-step noise) and acts ``a`` in [0, 1]^3;
the reward has one objective per dimension, ``r_k = 1 - |a_k - y_k|`` in [0, 1]. The spread is
the transfer knob: at a small ``s`` every target lies near 0.5 and one constant action solves
many instances; at a large ``s`` targets spread over [0, 1] and a policy solves a new instance
only once it has learnt the map from cue to target (the gym task's ``linear`` policy,
``sigmoid(W c + b)``, can represent it exactly: ``W = s A``, ``b = 0``).

Registered as ``evo_iupg/Targets-v0`` (give ``spread`` with ``env_kwargs``), and at the two
spreads the controlled sweep uses as ``evo_iupg/TargetsNear-v0`` (s = 0.5) and
``evo_iupg/TargetsFar-v0`` (s = 4), so a plan needs no keyword table per instance.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

CUE_NOISE = 0.05
NEAR, FAR = 0.5, 4.0

#: the fixed map from cue to target logit: rows of unit length, drawn once from a fixed seed
_A = np.random.default_rng(20111).normal(size=(3, 3))
MIXING = _A / np.linalg.norm(_A, axis=1, keepdims=True)


def target(cue: np.ndarray, spread: float) -> np.ndarray:
    """The instance's target: ``sigmoid(spread * A @ cue)``."""
    return 1.0 / (1.0 + np.exp(-spread * (MIXING @ cue)))


class Targets(gym.Env):
    """Reach the instance's target from its cue; three objectives, one per action value."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, spread: float = NEAR) -> None:
        if not spread >= 0.0:
            raise ValueError(f"spread must be >= 0, got {spread!r}")
        self.spread = float(spread)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float64)
        self.action_space = gym.spaces.Box(0.0, 1.0, (3,), dtype=np.float64)
        self.reward_space = gym.spaces.Box(0.0, 1.0, (3,), dtype=np.float64)
        self.cue = np.zeros(3)
        self.goal = target(self.cue, self.spread)

    def _observe(self) -> np.ndarray:
        noise = self.np_random.normal(0.0, CUE_NOISE, 3)
        return np.clip(self.cue + noise, -1.0, 1.0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.cue = self.np_random.uniform(-1.0, 1.0, 3)
        self.goal = target(self.cue, self.spread)
        return self._observe(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64).ravel(), 0.0, 1.0)
        reward = 1.0 - np.abs(a - self.goal)
        return self._observe(), reward, False, False, {}


def register() -> None:
    """Register the three ids (idempotent: gymnasium refuses nothing registered twice here)."""
    for name, kwargs in (
        ("Targets-v0", {}),
        ("TargetsNear-v0", {"spread": NEAR}),
        ("TargetsFar-v0", {"spread": FAR}),
    ):
        env_id = f"evo_iupg/{name}"
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=f"{__name__}:Targets", kwargs=kwargs)


register()
