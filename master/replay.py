"""``evo replay``: re-simulate a stored genome and check it reproduces its logged values.

Replay runs the evaluator itself (stopping off, a per-step hook for frames). The per-evaluation
generator is keyed by (run seed, genome id, environment), so a replay sees exactly the noise of
the logged evaluation, and a full episode gives bit-identical values on the same
machine. Frames come from the task's headless renderer (pybullet TinyRenderer).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.task import load_task_class
from evo_iupg.common.tasks.sim import SimulatedTask
from evo_iupg.master.run import spec_from_run_dir
from evo_iupg.master.rundir import BEST, read_json


@dataclass
class ReplayResult:
    genome_id: int
    values: dict[int, list[float]]
    logged: dict[int, list[float]]
    frames: int = 0

    @property
    def reproduced(self) -> bool:
        return all(self.values[e] == self.logged[e] for e in self.logged if e in self.values)


def choose(best: Any, genome_id: int | None) -> dict[str, Any]:
    """The stored genome ``genome_id``, or the best: highest product of its objectives."""
    if not isinstance(best, list) or not all(
        isinstance(e, dict)
        and isinstance(e.get("genome_id"), int)
        and not isinstance(e["genome_id"], bool)
        and "genome" in e
        for e in best
    ):
        raise BadInput("best.json: not a list of stored genomes (each with genome_id and genome)")
    if not best:
        raise BadInput("best.json holds no genomes")
    if genome_id is not None:
        for entry in best:
            if entry["genome_id"] == genome_id:
                return entry
        ids = ", ".join(str(e["genome_id"]) for e in best)
        raise BadInput(f"--genome {genome_id}: not among the stored genomes ({ids})")

    def product(entry: dict[str, Any]) -> float:
        return float(np.prod(entry["fitness"])) if entry.get("fitness") else -np.inf

    try:
        return max(best, key=product)
    except (TypeError, ValueError) as exc:
        raise BadInput(f"best.json: a fitness that is not a list of numbers ({exc})") from None


def _stored(task: Any, entry: dict[str, Any]) -> tuple[Any, dict[int, list[float]]]:
    """The entry's genome and logged values, decoded; BadInput when they are not the task's
    (another task's best.json, or one edited by hand)."""
    where = f"best.json: genome {entry['genome_id']}"
    try:
        genome = task.decode_genome(entry["genome"])
        # one of another shape or out of range would build some other body, or fail inside
        # the simulator
        if problem := task.genome_problem(genome):
            raise ValueError(problem)
        values = entry.get("values") or {}
        logged = {int(k): [float(x) for x in v] for k, v in values.items()}
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise BadInput(f"{where} is not one of task {task.name}'s ({exc})") from None
    if unknown := sorted(set(logged) - set(task.environments)):
        raise BadInput(f"{where}: values for environments {unknown} the task does not have")
    return genome, logged


def replay(
    run_dir: Path,
    genome_id: int | None = None,
    env: int | None = None,
    gif: Path | None = None,
    frame_every: int = 0,
    size: tuple[int, int] = (320, 240),
    gui: bool | None = False,
) -> ReplayResult:
    """Re-simulate; frames go to ``gif`` (.gif, or .mp4 with ffmpeg), or to the pybullet GUI
    in real time when ``gui`` (None: when a display exists and no file is asked for)."""
    spec = spec_from_run_dir(run_dir)
    task = load_task_class(spec.task_name)(spec.config)
    entry = choose(read_json(Path(run_dir) / BEST), genome_id)
    genome, logged = _stored(task, entry)
    if env is not None and env not in task.environments:
        raise BadInput(f"--env {env}: task {task.name} has environments {task.environments}")
    # every logged environment is simulated together (objectives may couple them), as the
    # check; an --env outside them on its own after it, where coupled objectives would
    # otherwise count it into the logged ones; frames of --env only
    envs = sorted(logged) or [env if env is not None else task.environments[0]]
    sets = [tuple(envs)]
    if env is not None and env not in envs:
        if task.couples_environments:
            sets.append((env,))
        else:
            sets[0] = (*envs, env)
    if gif is not None:
        _check_video_target(gif)  # before the simulation, not after it
    # on Linux pybullet's window needs an X or Wayland display; elsewhere it opens its own
    display = not sys.platform.startswith("linux") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
    if gui is None:
        gui = gif is None and display and isinstance(task, SimulatedTask)
    task.visual = gif is not None or gui
    if gui:
        if not isinstance(task, SimulatedTask):
            raise BadInput(f"--gui: task {task.name} has nothing to show")
        if not display:
            raise BadInput("--gui needs a display (DISPLAY is not set); --gif FILE writes frames")
        task.gui = True
    pace = task.physics.control_dt if gui and isinstance(task, SimulatedTask) else 0.0
    every = frame_every or max(1, task.steps_per_env // 100)
    frames: list[np.ndarray] = []
    steps_seen: dict[int, int] = {}

    def on_step(e: int, _h: object) -> None:
        step = steps_seen.get(e, 0)
        steps_seen[e] = step + 1
        if gif is not None and (env is None or e == env) and step % every == 0:
            frames.append(task.render_frame(*size))
        if pace:
            time.sleep(pace)

    # the very evaluator of the run, stopping off: what it computes is what was logged
    values: dict[int, list[float]] = {}
    try:
        for training_set in sets:
            job = Job(0, int(entry["genome_id"]), genome, 0, 0, training_set, training_set,
                      stoppable=False)  # fmt: skip
            result = evaluate(task, job, spec.seed, Stopping(False, False), on_step=on_step)
            values.update(result.values)
    finally:
        task.close()
    if gif is not None:
        write_video(frames, gif)
    return ReplayResult(entry["genome_id"], values, logged, len(frames))


def _check_video_target(path: Path) -> None:
    """A file :func:`write_video` can write, or BadInput."""
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise BadInput(f"--gif {path}: give a .gif or .mp4 file")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise BadInput(f"--gif {path}: no MP4 encoder (ffmpeg) on this machine; use a .gif")


def write_video(frames: list[np.ndarray], path: Path, fps: int = 20) -> None:
    """A GIF with Pillow, or an MP4 when ``ffmpeg`` is on the PATH."""
    if not frames:
        raise BadInput("nothing was rendered")
    _check_video_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
        )
        return
    ffmpeg = shutil.which("ffmpeg")
    assert ffmpeg is not None  # _check_video_target
    height, width, _ = frames[0].shape
    command = [
        ffmpeg,
        "-loglevel",
        "error",
        "-y",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{width}x{height}",
        "-r",
        str(fps),
        "-i",
        "-",
        "-pix_fmt",
        "yuv420p",
        str(path),
    ]
    subprocess.run(command, input=b"".join(f.tobytes() for f in frames), check=True)
