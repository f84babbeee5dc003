"""The gym task: Gymnasium and MO-Gymnasium environments with safe early stopping, through the
command a user runs (real gymnasium environments, real processes)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_runner import command, evo, evo_all
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.evaluator import BrokenEpisode, evaluate
from evo_iupg.common.core.jobs import Job, Stopping
from evo_iupg.common.core.task import load_task_class

HERE = Path(__file__).parent
CARTPOLE = ["--set", "env_id=CartPole-v1", "--set", "reward_bounds=0,1"]
# goal-reaching: the steps after reaching the top count at the upper bound; with 200 steps some
# controllers of seed 4 get there early, so the front has something to stop against
MOUNTAINCAR = ["--set", "env_id=mo-mountaincarcontinuous-v0", "--set", "after_termination=upper"]
MOUNTAINCAR += ["--set", "steps_per_env=200", "--set", "budget.evaluations=160"]


def gym_task(**config):
    cls = load_task_class("gym")
    fields = cls.config_fields()
    values = {k: f.default for k, f in fields.items()}
    values.update({k: fields[k].parse(k, v) for k, v in config.items()})
    return cls(values)


def exactness_pair(root: Path, extra: list[str]) -> tuple[dict, dict]:
    args = ["run", "gym", "--preset", "tiny", "--seed", "4", "--workers", "0"]
    args += ["--deterministic", "--quiet", *extra]
    out = []
    for mode in ("none", "both"):
        res = evo(*args, "--stopping", mode, "--out", str(root / mode), cwd=HERE)
        assert res.returncode == 0, res.stderr
        out.append(json.loads((root / mode / "summary.json").read_text()))
    return out[0], out[1]


@pytest.mark.parametrize("extra", [CARTPOLE, MOUNTAINCAR], ids=["CartPole-v1", "mo-mountaincar"])
def test_exactness_pair_same_front_history_fewer_steps_counterfactual_exact(tmp_path, extra):
    full, cut = exactness_pair(tmp_path, extra)
    assert full["front_history_sha256"] == cut["front_history_sha256"]
    assert cut["steps_simulated"] < full["steps_simulated"]
    # what the run without stopping says stopping would have cost is what it cost
    assert full["steps_by_variant"]["ws1bs1"] == cut["steps_simulated"]
    assert cut["steps_by_variant"]["ws0bs0"] == full["steps_simulated"]
    assert full["evaluations"] == cut["evaluations"]


def test_exactness_pair_where_between_stopping_cuts_environments(tmp_path):
    # CartPole at its full 500 steps: a pole that falls in one environment sinks the bound
    # there; by evaluation 100 the first environment is conquered, and between stopping has
    # skipped 11 of the 122 environments the full run started
    args = ["run", "gym", "--preset", "small", "--seed", "1", "--workers", "0", "--deterministic"]
    args += ["--quiet", *CARTPOLE, "--set", "steps_per_env=500", "--set", "thresholds=0.99"]
    args += ["--set", "budget.evaluations=100"]
    modes = ("none", "both")
    done = evo_all(
        *([*args, "--stopping", m, "--out", str(tmp_path / m)] for m in modes), timeout=240
    )
    assert all(res.returncode == 0 for res in done), [res.stderr for res in done]
    full, cut = (json.loads((tmp_path / m / "summary.json").read_text()) for m in modes)
    assert full["front_history_sha256"] == cut["front_history_sha256"]
    variants = full["steps_by_variant"]
    assert variants["ws0bs1"] < variants["ws0bs0"]  # between stopping cut environments
    assert full["envs_by_variant"]["ws0bs1"] < full["envs_by_variant"]["ws0bs0"]
    assert cut["steps_simulated"] == variants["ws1bs1"] < variants["ws0bs1"]


def test_multi_objective_environment_has_one_objective_per_reward(tmp_path):
    task = gym_task(env_id="mo-mountaincarcontinuous-v0")
    assert [o.name for o in task.objectives] == ["reward_0", "reward_1"]
    assert list(task.hmax) == [1.0, 1.0]
    # reward_space (-1, 0) per objective: a time penalty of -1 is 0, no fuel used is 1
    assert task.normalise(np.array([-1.0, 0.0])) == (0.0, 1.0)
    assert task.normalise(np.array([-7.0, 3.0])) == (0.0, 1.0)  # clipped into the bounds
    task.close()


def test_distributed_tiny_run_with_two_workers(tmp_path):
    res = evo(
        "run", "gym", "--preset", "tiny", "--workers", "2", "--quiet", *CARTPOLE,
        "--out", str(tmp_path / "run"), timeout=240,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["task"] == "gym" and summary["evaluations"] >= 8  # the population, at least
    assert summary["stop_reason"] in ("success", "budget.evaluations")
    assert summary["dropped_messages"] == 0


def test_terminating_episode_yields_the_lower_bound_without_stepping(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))
    task = gym_task(env_id="gym_envs:Corridor-v0", reward_bounds=[0.0, 1.0], steps_per_env=40,
                    policy="linear")  # fmt: skip
    # weights 0, bias +8: always push right, so the cart leaves [-1, 1] after 10 or 11 steps
    genome = np.array([0.0, 0.0, 0.0, 8.0])
    env = task._env(0).unwrapped
    probed = env.steps_taken  # the one step the task takes when it is made
    assert probed == 1
    contributions = list(task.episode(genome, 0, np.random.default_rng(0)))
    m = env.steps_taken - probed
    assert len(contributions) == 40
    assert m in (10, 11)
    # every step up to termination earns the reward; the rest of the horizon is the lower bound
    assert contributions[:m] == [(1.0,)] * m
    assert contributions[m:] == [(0.0,)] * (40 - m)
    # against a front member at 0.9 the bound (m + 40 - j) / 40 of step j > m is dominated
    # from j = m + 5 on: the evaluator stops there, spending no environment step on the fill
    job = Job(0, 1, genome, 0, 0, (0,), (0,), bar=np.array([[0.9]]))
    result = evaluate(task, job, 0, Stopping(within=True, between=True))
    assert result.stopped is not None
    assert result.steps[0] == m + 5
    assert result.stopped.bound == [35 / 40]
    assert env.steps_taken == probed + 2 * m
    task.close()


def test_upper_fill_after_reaching_the_goal(monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))
    task = gym_task(env_id="gym_envs:Corridor-v0", reward_bounds=[0.0, 1.0], steps_per_env=40,
                    policy="linear", after_termination="upper")  # fmt: skip
    contributions = list(task.episode(np.array([0.0, 0.0, 0.0, 8.0]), 0, np.random.default_rng(0)))
    assert contributions == [(1.0,)] * 40
    task.close()


def test_check_passes_the_contract_and_gymnasium_checker_and_shows_its_warnings():
    res = evo("check", "gym", *CARTPOLE)
    assert res.returncode == 0, res.stderr
    assert "contract holds at preset tiny" in res.stdout
    # gymnasium's advice is shown, plain, and does not fail the check
    assert "gym: warning: A Box observation space minimum value is -infinity" in res.stdout


@pytest.mark.parametrize(("hi", "warned"), [(0.5, True), (1.0, False)])
def test_check_warns_when_random_genomes_rewards_are_clipped_at_a_bound(hi, warned):
    # the corridor pays 1 per step: above hi = 0.5 every step would count as the best
    task = gym_task(env_id="gym_envs:Corridor-v0", reward_bounds=[0.0, hi])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        task.own_checks()
    task.close()
    clipped = [str(w.message) for w in caught if "(reward_bounds)" in str(w.message)]
    if warned:
        assert (
            clipped and "in 100% of" in clipped[0] and "above hi = 0.5: counted as hi" in clipped[0]
        )
    else:
        assert clipped == []


BREAKS = ["--set", "env_id=gym_envs:Breaks-v0", "--set", "reward_bounds=0,1"]


@pytest.mark.parametrize(
    ("keywords", "sets", "needle"),
    [
        ({"obs_values": 3}, [], "holds 3 values, its observation space declares 1"),
        ({"reward_values": 2}, [], "reward has 2 values, reward_bounds gives 1 objectives"),
        ({}, ["reward_bounds=0,1,0,1"], "reward has 1 values, reward_bounds gives 2 objectives"),
        ({"raise_at": 1}, [], "raises on its first reset and step: RuntimeError: physics explod"),
    ],
    ids=["observation", "vector-reward", "scalar-reward", "raises"],
)
def test_an_environment_breaking_what_it_declares_exits_2_before_the_run(
    tmp_path, keywords, sets, needle
):
    args = [*BREAKS, "--set", f"env_kwargs=[{json.dumps(keywords)}]"]
    args += [x for s in sets for x in ("--set", s)]
    res = evo("run", "gym", "--preset", "tiny", "--workers", "0", *args,
              "--out", str(tmp_path / "out"), cwd=HERE)  # fmt: skip
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "gym_envs:Breaks-v0 (instance 0)" in lines[0]
    assert not (tmp_path / "out").exists()


def test_spaces_and_rewards_refuse_what_the_environment_does_not_declare():
    task = gym_task(env_id="gym_envs:Breaks-v0", reward_bounds=[0.0, 1.0], steps_per_env=5)
    with pytest.raises(BrokenEpisode, match=r"shape \(2,\) holds 2 values, .* declares 1"):
        task.spaces.encode(np.zeros(2))
    with pytest.raises(BrokenEpisode, match="NaN"):
        task.spaces.encode(np.array([np.nan]))
    with pytest.raises(BrokenEpisode, match="reward has 3 values"):
        task.normalise(np.ones(3))
    with pytest.raises(BrokenEpisode, match="a step's reward is NaN"):
        task.normalise(np.array([np.nan]))  # not scored as lo, as if it were a result
    task.close()


def test_a_box_action_of_several_dimensions_reaches_the_environment_in_its_shape():
    task = gym_task(env_id="gym_envs:Breaks-v0", reward_bounds=[0.0, 1.0], steps_per_env=5,
                    env_kwargs='[{"action_shape": [2, 2]}]', policy="linear")  # fmt: skip
    assert task.spaces.act_size == 4
    genome = task.random_genome(np.random.default_rng(0))
    # the environment asserts the shape of every action it is given
    assert len(list(task.episode(genome, 0, np.random.default_rng(0)))) == 5
    task.close()


@pytest.mark.parametrize(
    ("keywords", "error"),
    [
        ({"raise_at": 30}, "RuntimeError: physics exploded"),
        # past the probe: the breach shows in the run, and is not broadcast into one
        ({"wide_from": 10}, "BrokenEpisode: gym_envs:Breaks-v0: an observation of shape (2,)"),
    ],
    ids=["raises", "breaks-its-space"],
)
def test_a_serial_run_whose_environment_fails_mid_run_ends_in_one_line_and_resumes(
    tmp_path, keywords, error
):
    out = tmp_path / "run"
    args = ["run", "gym", "--preset", "tiny", "--workers", "0", "--quiet", *BREAKS,
            "--set", f"env_kwargs=[{json.dumps(keywords)}]"]  # fmt: skip
    res = evo(*args, "--out", str(out), cwd=HERE)
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert f"the evaluation of genome 0 failed, as job 0: {error}" in lines[0]
    assert f"(checkpoint in {out})" in lines[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "failed" and summary["evaluations"] == 0
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert [e["job_id"] for e in events if e["type"] == "failure"] == [0]
    # the checkpoint holds the job: a resume evaluates it again, as the same job (and,
    # unmended, fails alike)
    again = evo("run", "--resume", str(out), "--workers", "0", "--quiet", cwd=HERE)
    assert again.returncode == 1 and f"as job 0: {error}" in again.stderr, again.stderr


def test_check_names_an_environment_that_raises_mid_episode_and_does_not_crash():
    from evo_iupg.common.core.task_check import check_task

    task = gym_task(env_id="gym_envs:Breaks-v0", reward_bounds=[0.0, 1.0],
                    env_kwargs='[{"raise_at": 30}]')  # fmt: skip
    problems = check_task(task)
    assert "env 0: an episode raised RuntimeError: physics exploded" in problems
    assert "instance 0: an episode raised RuntimeError: physics exploded" in problems


def test_check_reports_an_environment_that_ignores_its_seed():
    res = evo("check", "gym", "--set", "env_id=gym_envs:NoSeed-v0", "--set", "reward_bounds=0,1",
              cwd=HERE)  # fmt: skip
    assert res.returncode == 1
    assert "check_env" in res.stdout + res.stderr  # gymnasium's own checker spoke
    assert "other values" in res.stdout + res.stderr  # and the core's determinism check


def test_own_environment_through_module_colon_id(tmp_path):
    res = evo(
        "run", "gym", "--preset", "tiny", "--workers", "0", "--quiet",
        "--set", "env_id=gym_envs:Corridor-v0", "--set", "reward_bounds=0,1",
        "--out", str(tmp_path / "run"), cwd=HERE,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["task"] == "gym"


def test_a_run_whose_rewards_pass_a_bound_says_so_once(tmp_path):
    """The corridor pays 1 per step: with hi = 0.5 every step counts as the best there is, and
    the run succeeds at once. Before, only evo check said so; the run said nothing."""
    res = evo(
        "run", "gym", "--preset", "tiny", "--workers", "0", "--quiet",
        "--set", "env_id=gym_envs:Corridor-v0", "--set", "reward_bounds=0,0.5",
        "--set", "budget.evaluations=30", "--out", str(tmp_path / "run"), cwd=HERE,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    said = [line for line in res.stderr.splitlines() if "reward_bounds' hi = 0.5" in line]
    assert len(said) == 1, res.stderr
    assert "a reward of 1 is above reward_bounds' hi = 0.5 and counts as hi" in said[0]
    assert "widen reward_bounds" in said[0]


def test_own_task_subclass_with_its_environment_preset(tmp_path):
    res = evo("run", "gym_envs:CorridorTask", "--preset", "tiny", "--workers", "0", "--quiet",
              "--out", str(tmp_path / "run"), cwd=HERE)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["task"] == "gym_envs:CorridorTask" and summary["evaluations"] > 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["config"]["env_id"] == "gym_envs:Corridor-v0"  # from its own preset


def test_make_keyword_tables_are_the_environments():
    task = gym_task(
        env_id="mo-mountaincarcontinuous-v0",
        env_kwargs='[{"goal_velocity": 0.0}, {"goal_velocity": 0.02}]',
        env_seeds="5,6",
    )
    assert task.environments == (0, 1)
    assert task._env(1).unwrapped.goal_velocity == 0.02
    assert task._instances == [({"goal_velocity": 0.0}, 5), ({"goal_velocity": 0.02}, 6)]
    task.close()


@pytest.mark.parametrize(
    ("sets", "needle"),
    [
        (["env_id=NoSuchEnv-v0"], "NoSuchEnv"),
        ([], "env_id"),
        (["env_id=CartPole-v1"], "reward_bounds"),
        (["env_id=CartPole-v1", "reward_bounds=0,1,2"], "reward_bounds"),
        (["env_id=CartPole-v1", "reward_bounds=1,0"], "reward_bounds"),
        (["env_id=mo-mountaincarcontinuous-v0", "thresholds=0.5,0.5,0.5"], "thresholds"),
        (["env_id=CartPole-v1", "reward_bounds=0,1", "env_seeds=1,2", "env_kwargs=[{}]"], "same"),
        (["env_id=CartPole-v1", "reward_bounds=0,1", "env_kwargs={}"], "env_kwargs"),
        (["env_id=CartPole-v1", "reward_bounds=0,1", "env_seeds=3,3"], "0 and 1 are the same"),
        (["env_id=CarRacing-v3", "reward_bounds=0,1"], "CarRacing"),
        (["env_id=CartPole-v1", "reward_bounds=0,1", "thresholds=0.5,0.5"], "give 1 value ("),
        (
            ["env_id=mo-mountaincarcontinuous-v0", 'env_kwargs=[{"goal_velocity": 0}, {"no": 1}]'],
            "config key 'env_kwargs': cannot make 'mo-mountaincarcontinuous-v0' (instance 1, ",
        ),
    ],
)
def test_bad_gym_config_exits_2_with_one_line(tmp_path, sets, needle):
    args = [x for s in sets for x in ("--set", s)]
    res = evo("run", "gym", "--preset", "tiny", *args, "--out", str(tmp_path / "out"), timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert not (tmp_path / "out").exists()


def test_missing_extra_exits_2_naming_it(tmp_path):
    # a real interpreter in which gymnasium cannot be imported, as without the extra
    code = (
        "import sys; sys.modules['gymnasium'] = None; "
        "from evo_iupg.master.cli import main; sys.argv[0] = 'evo'; sys.exit(main())"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, "run", "gym", *CARTPOLE, "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=60, check=False,
        env={**os.environ, "PYTHONPATH": ""},
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "[gym]" in lines[0], res.stderr


def test_core_modules_do_not_import_gymnasium():
    code = "import sys, evo_iupg.master.run, evo_iupg.worker.service; "
    code += "print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_bad_config_rejected_in_process():
    with pytest.raises(BadInput, match="env_id"):
        gym_task()


def test_replay_draws_a_gif_of_environment_0_the_one_the_task_probed_first(tmp_path):
    out = tmp_path / "run"
    args = ["run", "gym", "--preset", "tiny", "--workers", "0", "--quiet", *CARTPOLE]
    res = evo(*args, "--set", "budget.evaluations=20", "--out", str(out), cwd=HERE)
    assert res.returncode == 0, res.stderr
    gif = tmp_path / "best.gif"
    res = evo("replay", str(out), "--gif", str(gif), "--env", "0", cwd=HERE)
    assert res.returncode == 0, res.stderr
    assert gif.read_bytes()[:3] == b"GIF"


def test_a_missing_package_is_named_with_its_install_command_not_as_a_config_error(tmp_path):
    res = evo("check", "gym", "--set", "env_id=gym_envs:NeedsAPackage-v0", "--set",
              "reward_bounds=0,1", cwd=HERE)  # fmt: skip
    assert res.returncode == 2
    line = res.stderr.strip().splitlines()[-1]
    assert "evo_iupg_no_such_package" in line and "pip install evo_iupg_no_such_package" in line
    assert "config key" not in line


def test_a_degenerate_declared_reward_range_names_the_objective_and_the_override():
    with pytest.raises(BadInput, match=r"degenerate reward range for objective 1.*reward_bounds"):
        gym_task(env_id="gym_envs:FlatReward-v0")
    task = gym_task(env_id="gym_envs:FlatReward-v0", reward_bounds="0,1,-2,0")  # overridden
    assert len(task.objectives) == 2
    task.close()


def test_an_environments_warnings_are_said_once_per_run_through_the_log(tmp_path):
    res = evo("run", "gym", "--preset", "tiny", "--workers", "0", "--set",
              "env_id=gym_envs:Grumbles-v0", "--set", "reward_bounds=0,1", "--set",
              "environments=3", "--out", str(tmp_path / "g"), cwd=HERE)  # fmt: skip
    assert res.returncode == 0, res.stderr
    said = [line for line in res.stderr.splitlines() if "precision lowered" in line]
    assert len(said) == 1, res.stderr  # one line, though three instances were made
    assert "UserWarning" not in res.stderr and "warnings.warn" not in res.stderr


@pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None, reason="needs MuJoCo: pip install -e '.[mujoco]'"
)
def test_a_mujoco_environment_runs_and_replays_to_a_gif_without_a_display(tmp_path):
    """Hopper-v5 on a machine with no display: the run, then frames through EGL, which the
    task picks when neither DISPLAY nor MUJOCO_GL is set (GLFW would need a display)."""
    run = tmp_path / "hopper"
    res = evo("run", "gym", "--preset", "tiny", "--workers", "0", "--quiet", "--set",
              "env_id=Hopper-v5", "--set", "reward_bounds=-2,4", "--set", "budget.evaluations=12",
              "--out", str(run), timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["simulator_steps"] <= summary["steps_simulated"]  # a hopper that falls ends
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    gif = tmp_path / "h.gif"
    replay = subprocess.run(
        [*command("evo"), "replay", str(run), "--gif", str(gif)],
        capture_output=True, text=True, timeout=240, env=env, check=False,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert gif.stat().st_size > 0 and "= logged" in replay.stdout + replay.stderr
