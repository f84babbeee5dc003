"""A synthetic Gymnasium environment for controlled tests of shaping's cost: ``Targets``.

Each instance (``reset(seed=i)``) draws a cue ``c`` in [-1, 1]; its target is
``y_k = sigmoid(s a_k c)`` for fixed slopes ``a = (1, -0.8, 0.6)`` (the same for every
instance) and the *spread* ``s``. The policy sees the cue (with small per-step noise) and acts
``x`` in [0, 1]^3; the reward has one objective per dimension, ``r_k = 1 - |x_k - y_k|`` in
[0, 1]. The spread is the transfer knob: at a small ``s`` every target lies near 0.5 and one
constant action solves many instances; at a large ``s`` targets spread over [0, 1] and a
policy solves a new instance only once it has fitted the map from cue to target closely (the
gym task's ``linear`` policy, ``sigmoid(w c + b)``, can represent it exactly: ``w_k = s a_k``,
``b = 0``; each objective depends on two genes, so the paper's mutation can climb it).

Registered as ``evo_iupg/Targets-v0`` (give ``spread`` with ``env_kwargs``), and at the two
spreads the controlled sweep uses as ``evo_iupg/TargetsNear-v0`` (s = 0.5) and
``evo_iupg/TargetsFar-v0`` (s = 2), so a plan needs no keyword table per instance.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

CUE_NOISE = 0.05
NEAR, FAR = 0.5, 2.0

#: per objective, the slope of the target's logit in the cue
SLOPES = np.array([1.0, -0.8, 0.6])


def target(cue: float, spread: float) -> np.ndarray:
    """The instance's target: ``sigmoid(spread * a * cue)``."""
    return 1.0 / (1.0 + np.exp(-spread * SLOPES * cue))


class Targets(gym.Env):
    """Reach the instance's target from its cue; three objectives, one per action value."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, spread: float = NEAR) -> None:
        if not spread >= 0.0:
            raise ValueError(f"spread must be >= 0, got {spread!r}")
        self.spread = float(spread)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float64)
        self.action_space = gym.spaces.Box(0.0, 1.0, (3,), dtype=np.float64)
        self.reward_space = gym.spaces.Box(0.0, 1.0, (3,), dtype=np.float64)
        self.cue = 0.0
        self.goal = target(self.cue, self.spread)

    def _observe(self) -> np.ndarray:
        noise = self.np_random.normal(0.0, CUE_NOISE)
        return np.array([min(1.0, max(-1.0, self.cue + noise))])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.cue = float(self.np_random.uniform(-1.0, 1.0))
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
