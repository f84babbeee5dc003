"""Small Gymnasium environments of our own, for the gym task's tests (``gym_envs:Corridor-v0``).

``Corridor``: a cart on a line, pushed left or right; reward 1 per step while inside
[-limit, limit], and the episode terminates on leaving it. From the reset position the policy
that always pushes right leaves after exactly ``ceil((limit - start) / speed)`` steps.
``NoSeed`` ignores the reset seed (not reproducible): the checkers must say so. ``Breaks``
breaks what its spaces declare, one way per keyword.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class Corridor(gym.Env):
    def __init__(self, limit: float = 1.0, speed: float = 0.1) -> None:
        self.limit, self.speed = limit, speed
        self.observation_space = gym.spaces.Box(-limit, limit, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.x = 0.0
        self.steps_taken = 0  # every call of step, for the tests

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-0.05, 0.05))
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action):
        self.steps_taken += 1
        self.x += self.speed if int(action) == 1 else -self.speed
        out = abs(self.x) > self.limit
        obs = np.clip(np.array([self.x], dtype=np.float32), -self.limit, self.limit)
        return obs, 1.0, out, False, {}


class NoSeed(Corridor):
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._rng = np.random.default_rng()  # ignores the seed
        self.x = float(self._rng.uniform(-0.05, 0.05))
        return np.array([self.x], dtype=np.float32), {}

    def step(self, action):
        obs, _, out, truncated, info = super().step(action)
        return obs, float(self._rng.random()), out, truncated, info


class Breaks(Corridor):
    """A corridor that breaks one promise of its declared spaces, as its keywords say: its
        observations hold ``obs_values`` values (1 declared), its reward ``reward_values`` (0: a
        scalar), or it raises in step ``raise_at`` or its observations hold 2 values from step
    ``wide_from`` on (both counted over the instance's life). ``action_shape``
        declares a Box action of that shape instead (pushing right while the first value is > 0)."""

    def __init__(
        self, obs_values=1, reward_values=0, raise_at=0, action_shape=None, wide_from=0, **kw
    ):
        super().__init__(**kw)
        self.obs_values, self.reward_values, self.raise_at = obs_values, reward_values, raise_at
        self.wide_from = wide_from
        self.action_shape = tuple(action_shape) if action_shape else None
        if self.action_shape:
            self.action_space = gym.spaces.Box(-1.0, 1.0, self.action_shape, dtype=np.float32)

    def _obs(self, obs):
        wide = self.wide_from and self.steps_taken >= self.wide_from
        return np.full(2 if wide else self.obs_values, obs[0], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed)
        return self._obs(obs), info

    def step(self, action):
        if self.raise_at and self.steps_taken + 1 >= self.raise_at:
            raise RuntimeError("physics exploded")
        if self.action_shape:
            assert np.shape(action) == self.action_shape, np.shape(action)
            action = int(np.ravel(action)[0] > 0)
        obs, reward, out, truncated, info = super().step(action)
        if self.reward_values:
            reward = np.full(self.reward_values, reward)
        return self._obs(obs), reward, out, truncated, info


gym.register(id="Corridor-v0", entry_point="gym_envs:Corridor")
gym.register(id="Breaks-v0", entry_point="gym_envs:Breaks")
gym.register(id="NoSeed-v0", entry_point="gym_envs:NoSeed")


def corridor_task_class():
    """The docs' example of a task of one's own: the gym task with its environment preset."""
    from evo_iupg.common.tasks.gym import GymTask

    class CorridorTask(GymTask):
        name = "corridor"
        presets = {  # noqa: RUF012 - as a user writes it
            name: {**values, "env_id": "gym_envs:Corridor-v0", "reward_bounds": [0.0, 1.0]}
            for name, values in GymTask.presets.items()
        }

    return CorridorTask


CorridorTask = corridor_task_class()


class NeedsAPackage(Corridor):
    """Made only where a package that does not exist is installed (a missing extra)."""

    def __init__(self, **kw):
        import evo_iupg_no_such_package  # noqa: F401

        super().__init__(**kw)


class FlatReward(Corridor):
    """Declares a reward_space whose second objective has lo = hi (a constant penalty)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.reward_space = gym.spaces.Box(np.array([0.0, -1.0]), np.array([1.0, -1.0]))

    def step(self, action):
        obs, _, out, truncated, info = super().step(action)
        return obs, np.array([1.0, -1.0]), out, truncated, info


class Grumbles(Corridor):
    """Warns on construction, as gymnasium's spaces do when they cast bounds."""

    def __init__(self, **kw):
        import warnings

        warnings.warn(
            "Box high's precision lowered by casting to float32", UserWarning, stacklevel=2
        )
        super().__init__(**kw)


gym.register(id="NeedsAPackage-v0", entry_point="gym_envs:NeedsAPackage")
gym.register(id="FlatReward-v0", entry_point="gym_envs:FlatReward")
gym.register(id="Grumbles-v0", entry_point="gym_envs:Grumbles")
