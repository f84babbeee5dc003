"""What defines a run (task, preset, stopping, resolved config): built by the master, sent to
workers as the ``config`` message and read back here, so both sides share one definition."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from evo_iupg.common.core.jobs import Stopping


@dataclass
class RunSpec:
    """Everything that defines a run, resolved and validated."""

    task_name: str
    preset: str
    stopping: Stopping
    config: dict[str, Any]

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    def to_json(self) -> dict[str, Any]:
        return {
            "task": self.task_name,
            "preset": self.preset,
            "stopping": self.stopping.name,
            "config": self.config,
        }

    @classmethod
    def from_json(cls, data: Any) -> RunSpec:
        """The spec :meth:`to_json` gave; raises KeyError, TypeError or ValueError on
        anything else (a worker drops such a config and asks again)."""
        task, preset, config = data["task"], data["preset"], data["config"]
        if not isinstance(task, str) or not isinstance(preset, str):
            raise TypeError(f"task {task!r} and preset {preset!r} must be strings")
        if not isinstance(config, dict):
            raise TypeError(f"config must be a map, not {type(config).__name__}")
        seed = config["seed"]  # every worker seeds its evaluations from it: checked here
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise TypeError(f"seed {seed!r} is not an integer")
        return cls(task, preset, Stopping.parse(data["stopping"]), config)
