"""Any Gymnasium or MO-Gymnasium environment as a task with safe early stopping.

The training set is a list of environment instances: by default ``environments`` reset seeds
0, 1, ...; or explicit reset seeds (``env_seeds``); or one ``gymnasium.make`` keyword table per
instance (``env_kwargs``, e.g. different goal positions), each reset with its own seed.

Objectives are the reward vector (a scalar reward is one objective), clipped into declared
bounds and normalised per step into [0, 1]: ``h_k = clip((r_k - lo_k) / (hi_k - lo_k), 0, 1)``.
The bounds come from the environment's ``reward_space`` where it is finite, else from
``reward_bounds`` (required then). Clipping makes ``h_k <= 1 = Hmax`` hold by construction, so
the bound of the core is safe for any environment; the objective is the clipped, normalised
reward, not the raw return.

Episodes have the fixed horizon ``steps_per_env`` (the environment is made with that time
limit). An episode that terminates earlier yields its remaining steps at a constant value
without stepping the environment: the lower bound 0 (``after_termination = lower``, for
environments whose termination is a failure, as CartPole's) or the upper bound 1 (``upper``,
for environments whose termination is reaching the goal, as mountain car's). Those remaining
steps count as steps of the episode's horizon but cost no environment step.

Policies map observations (Box: finite dimensions scaled to [-1, 1], unbounded ones through
tanh; Discrete: one-hot) to actions (Box: outputs in [0, 1] scaled to the action range;
Discrete: the most active output) with a CTRNN like the robots' (``policy = ctrnn``) or a
sigmoid linear map (``linear``); both are flat genomes mutated as in the paper (III-E).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
import os
import re
import sys
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field, one_of
from evo_iupg.common.core.errors import BadInput, one_line
from evo_iupg.common.core.evaluator import BrokenEpisode
from evo_iupg.common.core.genome import BoxSpace, GeneBlock
from evo_iupg.common.core.task import Episode, Task
from evo_iupg.common.tasks.ctrnn import CTRNN, CTRNNShape

EXTRA_HINT = "pip install -e '.[gym]' (gymnasium and mo-gymnasium)"
MUJOCO_HINT = "pip install -e '.[mujoco]' (gymnasium[mujoco])"
LINEAR_RANGE = 8.0  # the linear policy's default gene range: [-8, 8]

log = logging.getLogger("evo.gym")


def import_gymnasium() -> Any:
    """gymnasium, with MO-Gymnasium's environments registered when it is installed."""
    try:
        gym = importlib.import_module("gymnasium")
    except ImportError as exc:
        raise BadInput(f"task gym needs the optional extra: {EXTRA_HINT} ({exc})") from None
    # gymnasium's advice (float32 casts, unbounded spaces, vector rewards) is not the run's
    # business; errors still show
    gym.logger.min_level = gym.logger.ERROR
    with contextlib.suppress(ImportError):
        importlib.import_module("mo_gymnasium")  # registers the mo-* ids
    importlib.import_module("evo_iupg.common.tasks.targets")  # registers evo_iupg/Targets-v0
    return gym


def make_env(
    gym: Any, env_id: str, kwargs: Mapping[str, Any], steps: int, instance: int = 0, **extra: Any
) -> Any:
    """``gymnasium.make`` with the run's horizon; BadInput names an unknown or broken id, or
    the instance's keywords."""
    where = f" (instance {instance}, keywords {dict(kwargs)})" if kwargs else ""
    if ":" in env_id and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # module:Env-v0 from the current directory, as for tasks
    if env_id.startswith("mo-") and "mo_gymnasium" not in sys.modules:
        raise BadInput(f"env_id {env_id!r} is an MO-Gymnasium environment: {EXTRA_HINT}")
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            env = gym.make(
                env_id, max_episode_steps=steps, disable_env_checker=True, **dict(kwargs), **extra
            )
        for warning in said:
            warn_once(f"{env_id}: {warning.message}")
        return env
    except (ImportError, gym.error.DependencyNotInstalled) as exc:
        raise BadInput(missing_package(gym, env_id, exc)) from None
    except gym.error.Error as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BadInput(f"config key 'env_id': {env_id!r}: {first}") from None
    except TypeError as exc:
        key = "env_kwargs" if kwargs else "env_id"  # most likely a keyword it does not take
        raise BadInput(f"config key {key!r}: cannot make {env_id!r}{where}: {exc}") from None
    except Exception as exc:  # the environment's own constructor
        raise BadInput(
            f"config key 'env_id': cannot make {env_id!r}{where}: {one_line(exc)}"
        ) from None


_SAID: set[str] = set()


def warn_once(message: str) -> None:
    """A warning of gymnasium's or an environment's, through the run's one-line warning
    channel (the ``evo.gym`` log), once per process whatever the instance that raised it."""
    line = one_line_text(message)
    if line not in _SAID:
        _SAID.add(line)
        log.warning("%s", line)


def one_line_text(message: str) -> str:
    """The first line of a message, without gymnasium's terminal colour codes."""
    first = str(message).strip().splitlines()[0] if str(message).strip() else ""
    return re.sub(r"\x1b\[[0-9;]*m", "", first)


def missing_package(gym: Any, env_id: str, exc: BaseException) -> str:
    """One line for an environment that cannot be made for want of a package: the package,
    and the command that installs it (MuJoCo environments: the project's ``[mujoco]`` extra)."""
    spec = gym.envs.registry.get(env_id)
    entry = str(getattr(spec, "entry_point", "") or "")
    name = getattr(exc, "name", None)
    what = f"the package {name!r}" if name else "a package"
    if "mujoco" in entry:
        hint = MUJOCO_HINT
    elif name:
        hint = f"pip install {name.split('.')[0]}"
    else:
        hint = "install what the message names"
    return f"{env_id} needs {what}, which is not installed ({one_line_text(str(exc))}): {hint}"


def reward_bounds(
    reward_space: Any, given: list[float], env_id: str
) -> tuple[np.ndarray, np.ndarray]:
    """Per-objective (lo, hi): ``given`` (lo1, hi1, lo2, hi2, ...) wins, else a finite
    ``reward_space``; a scalar reward without either is an error naming the key."""
    if given:
        if len(given) % 2:
            raise BadInput("config key 'reward_bounds': give lo,hi per objective (an even count)")
        pairs = np.asarray(given, dtype=np.float64).reshape(-1, 2)
        lo, hi = pairs[:, 0], pairs[:, 1]
        if reward_space is not None and lo.size != int(np.prod(reward_space.shape)):
            raise BadInput(
                f"config key 'reward_bounds': {lo.size} objectives given, {env_id} has "
                f"{int(np.prod(reward_space.shape))}"
            )
    else:
        space_lo = getattr(reward_space, "low", None)
        space_hi = getattr(reward_space, "high", None)
        if (
            space_lo is None
            or space_hi is None
            or not (np.all(np.isfinite(space_lo)) and np.all(np.isfinite(space_hi)))
        ):
            raise BadInput(
                f"config key 'reward_bounds' is required: {env_id} declares no finite reward "
                "range; give lo,hi per objective (e.g. --set reward_bounds=0,1)"
            )
        lo = np.asarray(space_lo, dtype=np.float64).ravel()
        hi = np.asarray(space_hi, dtype=np.float64).ravel()
        flat = np.flatnonzero(hi <= lo)
        if flat.size:
            k = int(flat[0])
            pairs = ",".join(f"{a:g},{b:g}" for a, b in zip(lo, hi, strict=True))
            raise BadInput(
                f"{env_id} declares a degenerate reward range for objective {k} (its "
                f"reward_space gives lo = {lo[k]:g}, hi = {hi[k]:g}): override it with "
                f"reward_bounds, lo,hi per objective (now {pairs})"
            )
    if np.any(hi <= lo):
        raise BadInput("config key 'reward_bounds': every objective needs lo < hi")
    return lo, hi


@dataclass(frozen=True)
class Spaces:
    """What a policy needs to know of an environment's observation and action spaces. An
    observation or action that breaks what the spaces declare raises :class:`BrokenEpisode`
    naming the environment: broadcasting it instead would give a run that looks right."""

    env_id: str
    obs_size: int
    obs_discrete: int  # > 0: Discrete(n) observations, one-hot coded
    obs_lo: np.ndarray
    obs_hi: np.ndarray
    act_size: int  # outputs of the policy
    act_discrete: bool
    act_lo: np.ndarray
    act_hi: np.ndarray
    act_dtype: Any
    act_shape: tuple[int, ...]

    def __post_init__(self) -> None:
        # what encode needs per step, worked out once
        finite = np.isfinite(self.obs_lo) & np.isfinite(self.obs_hi)
        object.__setattr__(self, "_finite", finite)
        object.__setattr__(self, "_offset", np.where(finite, self.obs_lo, 0.0))
        object.__setattr__(self, "_span", np.where(finite, self.obs_hi - self.obs_lo, 1.0))

    @classmethod
    def of(cls, gym: Any, env: Any, env_id: str) -> Spaces:
        box, discrete = gym.spaces.Box, gym.spaces.Discrete
        obs, act = env.observation_space, env.action_space
        if isinstance(obs, discrete):
            n = int(obs.n)
            empty = np.zeros(0)
            obs_fields = (n, n, empty, empty)
        elif isinstance(obs, box):
            lo, hi = obs.low.astype(np.float64).ravel(), obs.high.astype(np.float64).ravel()
            obs_fields = (lo.size, 0, lo, hi)
        else:
            raise BadInput(f"{env_id}: observation space {obs} is not supported (Box, Discrete)")
        if isinstance(act, discrete):
            n = int(act.n)
            act_fields = (n, True, np.zeros(n), np.ones(n), np.int64, ())
        elif isinstance(act, box):
            lo, hi = act.low.astype(np.float64).ravel(), act.high.astype(np.float64).ravel()
            finite = np.isfinite(lo) & np.isfinite(hi)
            lo, hi = np.where(finite, lo, -1.0), np.where(finite, hi, 1.0)
            act_fields = (lo.size, False, lo, hi, act.dtype, tuple(act.shape))
        else:
            raise BadInput(f"{env_id}: action space {act} is not supported (Box, Discrete)")
        return cls(env_id, *obs_fields, *act_fields)

    def encode(self, observation: Any) -> np.ndarray:
        """Observation -> policy input: one-hot, or finite dims in [-1, 1] and tanh for the rest."""
        if self.obs_discrete:
            x = np.zeros(self.obs_discrete)
            index = int(observation)
            if not 0 <= index < self.obs_discrete:
                raise BrokenEpisode(
                    f"{self.env_id}: observation {index} is outside its Discrete"
                    f"({self.obs_discrete}) observation space"
                )
            x[index] = 1.0
            return x
        x = np.asarray(observation, dtype=np.float64).ravel()
        if x.size != self.obs_size:
            raise BrokenEpisode(
                f"{self.env_id}: an observation of shape {np.shape(observation)} holds "
                f"{x.size} values, its observation space declares {self.obs_size}"
            )
        if np.isnan(x).any():
            raise BrokenEpisode(f"{self.env_id}: an observation holds NaN")
        scaled = 2.0 * (x - self._offset) / self._span - 1.0
        return np.where(self._finite, np.clip(scaled, -1.0, 1.0), np.tanh(x))

    def decode(self, out: np.ndarray) -> Any:
        """Policy outputs in [0, 1] -> an action of the environment."""
        if self.act_discrete:
            return int(np.argmax(out[: self.act_size]))
        action = self.act_lo + out[: self.act_size] * (self.act_hi - self.act_lo)
        return action.astype(self.act_dtype).reshape(self.act_shape)


class LinearPolicy:
    """``sigma(W x + b)``: one output per action dimension (or per discrete action)."""

    def __init__(self, genes: np.ndarray, inputs: int, outputs: int) -> None:
        genes = np.asarray(genes, dtype=np.float64)
        self.w = genes[: inputs * outputs].reshape(inputs, outputs)
        self.b = genes[inputs * outputs :]

    def step(self, x: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-(x @ self.w + self.b)))


class GymTask(Task):
    name: ClassVar[str] = "gym"
    fields: ClassVar[dict[str, Field]] = {
        "env_id": Field(str, "", help="a registered Gymnasium id, e.g. CartPole-v1"),
        "environments": Field(
            int, 12, 1, 10_000, "instances when env_seeds/env_kwargs are not given (seeds 0..n-1)"
        ),
        "env_seeds": Field("ints", [], 0, 2**31 - 1, "reset seed of each instance"),
        "env_kwargs": Field(
            "tables", [], help="gymnasium.make keywords of each instance (a TOML list of tables)"
        ),
        "reward_bounds": Field(
            "floats", [], help="lo,hi per objective (default: the env's finite reward_space)"
        ),
        "thresholds": Field(
            "floats", [0.9], 0.0, 1.0, "success threshold per objective (one value: all)"
        ),
        "after_termination": Field(
            str,
            "lower",
            help="value of the steps after an early termination: lower (0) or upper (1)",
            check=one_of("lower", "upper"),
        ),
        "policy": Field(str, "ctrnn", help="ctrnn or linear", check=one_of("ctrnn", "linear")),
        "policy.hidden": Field(int, 2, 0, 256, "CTRNN neurons besides the output neurons"),
        "policy.dt": Field(float, 0.05, 1e-4, 10.0, "CTRNN integration step per env step (s)"),
        "policy.range": Field(
            float,
            LINEAR_RANGE,
            1e-3,
            1e6,
            "linear policy: every weight and bias in [-range, range] (mutation's spread is the "
            "square root of the range's width, III-E)",
        ),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {"population": 200, "steps_per_env": 500, "mutation_rate": 0.05},
        "small": {
            "population": 40,
            "steps_per_env": 200,
            "mutation_rate": 0.05,
            "budget.evaluations": 2000,
        },
        "tiny": {
            "population": 8,
            "steps_per_env": 50,
            "mutation_rate": 0.1,
            "budget.evaluations": 80,
        },
    }

    def __init__(self, config: Mapping[str, Any]) -> None:
        super().__init__(config)
        self.env_id = str(config["env_id"]).strip()
        if not self.env_id:
            raise BadInput(
                "config key 'env_id' is required: a registered Gymnasium id "
                "(e.g. --set env_id=CartPole-v1)"
            )
        self._gym = import_gymnasium()
        self._instances = instances(config)
        self._envs: dict[int, Any] = {}
        self._rendered: Any = None  # the environment last simulated: the one frames show
        self._ended_at: dict[int, int] = {}  # per instance, the step its last episode ended
        probe = self._env(0)
        self.spaces = Spaces.of(self._gym, probe, self.env_id)
        self._reward_space = getattr(probe.unwrapped, "reward_space", None)
        self._lo, self._hi = reward_bounds(
            self._reward_space, list(config["reward_bounds"]), self.env_id
        )
        self._said_clipped: set[tuple[int, str]] = set()  # see _say_clipped
        k = self._lo.size
        given = [float(x) for x in config["thresholds"]]
        if len(given) not in (1, k):
            counts = "1 value" if k == 1 else f"1 or {k} values"
            raise BadInput(f"config key 'thresholds': give {counts} ({self.env_id})")
        self._thresholds = given * k if len(given) == 1 else given
        self._fill = 0.0 if config["after_termination"] == "lower" else 1.0
        s = self.spaces
        sensors = s.obs_discrete or s.obs_size
        if config["policy"] == "ctrnn":
            self._shape: CTRNNShape | None = CTRNNShape(
                neurons=s.act_size + int(config["policy.hidden"]), sensors=sensors
            )
            self.space = self._shape.space()
        else:
            self._shape = None
            width = float(config["policy.range"])
            self.space = BoxSpace.of(
                [
                    GeneBlock("w", sensors * s.act_size, -width, width),
                    GeneBlock("b", s.act_size, -width, width),
                ]
            )
        self._sensors = sensors
        for env_id in self._distinct():
            self._probe(env_id)
            if env_id != 0:  # made again when simulated: a master never simulates
                self._envs.pop(env_id).close()

    def _distinct(self) -> list[int]:
        """One instance per distinct ``gymnasium.make`` keyword table (the first of each)."""
        first: dict[str, int] = {}
        for i, (kwargs, _) in enumerate(self._instances):
            first.setdefault(repr(sorted(kwargs.items())), i)
        return list(first.values())

    def _probe(self, env_id: int) -> None:
        """Make, reset and step the instance once before the run: an environment that cannot
        be made with its keywords, that raises, or whose observations or rewards break what
        it declares fails here, in one line, rather than after the run has started."""
        env = self._env(env_id)
        where = f"{self.env_id} (instance {env_id})"
        try:
            observation, _ = env.reset(seed=self._instances[env_id][1])
            self.spaces.encode(observation)
            action = self.spaces.decode(np.full(self.spaces.act_size, 0.5))
            observation, reward, *_ = env.step(action)
            self.spaces.encode(observation)
            self.normalise(reward)
        except BrokenEpisode as exc:
            raise BadInput(f"{where}: {str(exc).split(': ', 1)[-1]}") from None
        except Exception as exc:  # the environment's own code
            raise BadInput(f"{where} raises on its first reset and step: {one_line(exc)}") from None

    # ---------------------------------------------------------------- declarations
    @property
    def objectives(self) -> tuple[Objective, ...]:
        return tuple(
            Objective(f"reward_{k}" if len(self._thresholds) > 1 else "reward", 1.0, t)
            for k, t in enumerate(self._thresholds)
        )

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(len(self._instances)))

    def _env(self, env_id: int) -> Any:
        env = self._envs.get(env_id)
        if env is not None and self.visual and not env.render_mode:
            env.close()  # made before frames were asked for (the constructor's probe)
            env = None
        if env is None:
            kwargs, _ = self._instances[env_id]
            extra = {}
            if self.visual:
                # off-screen frames only: no window, no sound device (SDL asks for both)
                os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
                os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
                if self._is_mujoco() and not os.environ.get("DISPLAY"):
                    # GLFW needs a display; EGL renders off-screen (docs/tasks.md)
                    os.environ.setdefault("MUJOCO_GL", "egl")
                extra = {"render_mode": "rgb_array"}
            env = make_env(self._gym, self.env_id, kwargs, self.steps_per_env, env_id, **extra)
            self._envs[env_id] = env
        return env

    def _is_mujoco(self) -> bool:
        spec = self._gym.envs.registry.get(self.env_id)
        return "mujoco" in str(getattr(spec, "entry_point", "") or "")

    def policy(self, genome: np.ndarray) -> Any:
        if self._shape is not None:
            return CTRNN(self._shape, genome, float(self.config["policy.dt"]))
        return LinearPolicy(genome, self._sensors, self.spaces.act_size)

    def normalise(self, reward: Any) -> tuple[float, ...]:
        """Reward (scalar or vector) -> per-objective contributions in [0, 1]."""
        r = np.asarray(reward, dtype=np.float64).ravel()
        if r.size != self._lo.size:
            source = "its reward_space" if self._reward_space is not None else "reward_bounds"
            raise BrokenEpisode(
                f"{self.env_id}: a step's reward has {r.size} values, {source} gives "
                f"{self._lo.size} objectives"
            )
        if np.isnan(r).any():  # a broken environment: no score would be its own
            raise BrokenEpisode(f"{self.env_id}: a step's reward is NaN")
        h = (r - self._lo) / (self._hi - self._lo)
        # per step: checked only until every objective's both sides have been said
        if len(self._said_clipped) < 2 * h.size and (h.max() > 1.0 or h.min() < 0.0):
            self._say_clipped(r)
        return tuple(float(x) for x in np.clip(h, 0.0, 1.0))

    def _say_clipped(self, r: np.ndarray) -> None:
        """Say, once per objective and side, that a reward fell outside its bounds: clipped,
        every step above ``hi`` is the best there is, and a run may succeed at once with
        genomes no better than random (``evo check`` measures how often)."""
        for k, x in enumerate(r):
            for side, out, bound in (
                ("hi", x > self._hi[k], self._hi[k]),
                ("lo", x < self._lo[k], self._lo[k]),
            ):
                if out and (k, side) not in self._said_clipped:
                    self._said_clipped.add((k, side))
                    which = "a reward" if r.size == 1 else f"reward value {k}"
                    log.warning(
                        "%s: %s of %g is %s reward_bounds' %s = %g and counts as %s; "
                        "widen reward_bounds (evo check says how often)",
                        self.env_id,
                        which,
                        x,
                        "above" if side == "hi" else "below",
                        side,
                        bound,
                        side,
                    )

    # ---------------------------------------------------------------- simulation
    def episode(self, genome: np.ndarray, env_id: int, rng: np.random.Generator) -> Episode:
        t = self.steps_per_env
        self._ended_at[env_id] = t
        for done, (reward, ended) in enumerate(self._rewards(genome, env_id), start=1):
            yield self.normalise(reward)
            if ended:
                self._ended_at[env_id] = done  # the rest of the horizon costs no env.step
                # the episode is over: the rest of the horizon is known without simulating it
                rest = (self._fill,) * len(self._thresholds)
                for _ in range(t - done):
                    yield rest
                return None
        return None

    def _rewards(self, genome: np.ndarray, env_id: int) -> Iterator[tuple[Any, bool]]:
        """The environment's own reward at each step of an episode, and whether it ended."""
        env = self._rendered = self._env(env_id)
        _, reset_seed = self._instances[env_id]
        net = self.policy(genome)
        spaces = self.spaces
        observation, _ = env.reset(seed=reset_seed)
        for _ in range(self.steps_per_env):
            action = spaces.decode(net.step(spaces.encode(observation)))
            observation, reward, terminated, truncated, _ = env.step(action)
            ended = bool(terminated or truncated)
            yield reward, ended
            if ended:
                return

    def simulated_steps(self, env_id: int, steps: int) -> int:
        return min(steps, self._ended_at.get(env_id, steps))

    def render_frame(self, width: int, height: int) -> np.ndarray:
        from PIL import Image

        env = self._rendered
        try:
            frame = env.render() if env is not None and env.render_mode else None
        except Exception as exc:  # MuJoCo without an OpenGL platform raises a FatalError
            if self._is_mujoco() and "OpenGL" in str(exc):
                raise BadInput(
                    f"{self.env_id} cannot render here ({one_line(exc)}): set MUJOCO_GL=egl "
                    "(or osmesa, with its library installed) and run again"
                ) from None
            raise
        if frame is None:
            raise BadInput(f"{self.env_id} renders no rgb_array frames")
        image = Image.fromarray(np.asarray(frame, dtype=np.uint8)).resize((width, height))
        return np.asarray(image, dtype=np.uint8)

    def own_checks(self) -> list[str]:
        """Gymnasium's own checker on each distinct instance (``gymnasium.utils.env_checker``)."""
        from gymnasium.utils.env_checker import check_env

        problems = []
        for env_id in self._distinct():
            try:
                self._warn_of_clipping(env_id)
            except Exception as exc:  # the environment's code, or a breach of its spaces
                problems.append(f"instance {env_id}: an episode raised {one_line(exc)}")
                continue
            try:
                with _gymnasium_warnings(self._gym, vector_reward=self._reward_space is not None):
                    check_env(self._env(env_id).unwrapped, skip_render_check=True)
            except Exception as exc:  # the checker raises assertion and other errors
                problems.append(f"gymnasium check_env on instance {env_id}: {exc}")
        return problems

    def _warn_of_clipping(self, env_id: int, genomes: int = 2) -> None:
        """Warn when random genomes' rewards fall outside the bounds. Clipped, they all count
        alike: above ``hi`` every such step is the best there is, and a run may succeed at
        once with genomes no better than random."""
        rng = np.random.default_rng(0)
        rows = []
        for _ in range(genomes):
            for reward, _ in self._rewards(self.random_genome(rng), env_id):
                self.normalise(reward)  # the right number of values
                rows.append(np.asarray(reward, dtype=np.float64).ravel())
        r = np.array(rows)
        for k in range(r.shape[1]):
            column = r[:, k]
            which = "the reward" if r.shape[1] == 1 else f"reward value {k}"
            for share, what in (
                (np.mean(column > self._hi[k]), f"above hi = {self._hi[k]:g}: counted as hi"),
                (np.mean(column < self._lo[k]), f"below lo = {self._lo[k]:g}: counted as lo"),
            ):
                if share > 0:
                    warnings.warn(
                        f"instance {env_id}: in {share:.0%} of {len(column)} steps of {genomes} "
                        f"random genomes {which} is {what} (reward_bounds)",
                        stacklevel=2,
                    )

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        self._rendered = None


@contextlib.contextmanager
def _gymnasium_warnings(gym: Any, vector_reward: bool) -> Iterator[None]:
    """Let gymnasium's warnings through (runs silence them), but not its advice that a reward
    be a scalar where the task takes a vector reward on purpose."""
    level = gym.logger.min_level
    gym.logger.min_level = gym.logger.WARN
    try:
        with warnings.catch_warnings():
            if vector_reward:
                warnings.filterwarnings("ignore", message=r".*reward returned by `step\(\)` must")
            yield
    finally:
        gym.logger.min_level = level


def instances(config: Mapping[str, Any]) -> list[tuple[dict[str, Any], int]]:
    """(make keywords, reset seed) of each environment of the training set."""
    seeds = [int(s) for s in config["env_seeds"]]
    kwargs = [dict(k) for k in config["env_kwargs"]]
    if kwargs and seeds and len(kwargs) != len(seeds):
        raise BadInput(
            f"config keys 'env_kwargs' ({len(kwargs)} tables) and 'env_seeds' "
            f"({len(seeds)} seeds) must have the same length"
        )
    n = len(kwargs) or len(seeds) or int(config["environments"])
    made = [(kwargs[i] if kwargs else {}, seeds[i] if seeds else i) for i in range(n)]
    first: dict[str, int] = {}
    for i, instance in enumerate(made):
        same = first.setdefault(json.dumps(instance, sort_keys=True, default=str), i)
        if same != i:  # a training set of the same environment twice says nothing new
            raise BadInput(
                f"environments {same} and {i} are the same instance (seed {instance[1]}"
                f"{', keywords ' + json.dumps(instance[0]) if instance[0] else ''}): give "
                "each its own env_seeds or env_kwargs"
            )
    return made
