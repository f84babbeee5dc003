"""Extending a run: `evo run --resume DIR --set budget.*=N` continues a run that ended on its
budget under a larger one, through the real command; nothing else may be --set on a resume."""

from __future__ import annotations

import json
import shutil

from cli_runner import evo, evo_all


def summary(run_dir):
    return json.loads((run_dir / "summary.json").read_text())


def test_an_extended_serial_run_is_the_run_that_had_the_larger_budget_from_the_start(tmp_path):
    args = ["run", "symreg", "--preset", "tiny", "--seed", "3", "--workers", "0", "--quiet"]
    short, long_ = tmp_path / "short", tmp_path / "long"
    done = evo_all(
        [*args, "--deterministic", "--set", "budget.evaluations=200", "--out", str(short)],
        [*args, "--deterministic", "--set", "budget.evaluations=400", "--out", str(long_)],
    )
    assert all(r.returncode == 0 for r in done), [r.stderr for r in done]
    before = summary(short)
    res = evo("run", "--resume", str(short), "--workers", "0", "--quiet",
              "--set", "budget.evaluations=400")  # fmt: skip
    assert res.returncode == 0, res.stderr
    after, fresh = summary(short), summary(long_)
    assert after["evaluations"] == fresh["evaluations"] == 400
    assert after["front_history_sha256"] == fresh["front_history_sha256"]
    for count, digest in before["front_history_sha256_at"].items():  # its history kept
        assert after["front_history_sha256_at"][count] == digest
    (change,) = after["budget_changes"]
    assert change["evaluations"] == 200
    assert change["from"]["budget.evaluations"] == 200 and change["to"]["budget.evaluations"] == 400
    config = json.loads((short / "config.json").read_text())["config"]
    assert config["budget.evaluations"] == 400


def test_a_run_with_local_workers_extends_and_keeps_its_history(tmp_path):
    run = tmp_path / "q"
    res = evo("run", "quadruped", "--preset", "tiny", "--seed", "3", "--workers", "1", "--quiet",
              "--set", "budget.evaluations=40", "--out", str(run), timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr
    before = summary(run)
    assert before["stop_reason"] == "budget.evaluations"
    shutil.copytree(run, tmp_path / "copy")
    res = evo("run", "--resume", str(run), "--workers", "1", "--quiet",
              "--set", "budget.evaluations=70", timeout=240)  # fmt: skip
    assert res.returncode == 0, res.stderr
    after = summary(run)
    # it went on to the new budget, or to success before it (a distributed run's path varies)
    assert (after["stop_reason"], after["evaluations"]) == ("budget.evaluations", 70) or (
        after["stop_reason"] == "success" and 40 < after["evaluations"] <= 70
    ), after["stop_reason"]
    for count, digest in before["front_history_sha256_at"].items():
        assert after["front_history_sha256_at"][count] == digest


def test_only_budgets_may_be_set_on_a_resume_and_a_run_that_met_its_goal_has_nothing_to_extend(
    tmp_path,
):
    run = tmp_path / "done"
    res = evo("run", "quadruped", "--preset", "tiny", "--seed", "11", "--workers", "0",
              "--quiet", "--out", str(run))  # fmt: skip
    assert res.returncode == 0, res.stderr
    ended = summary(run)
    assert ended["stop_reason"] == "success"
    listing = sorted(p.name for p in run.iterdir())
    refused = evo("run", "--resume", str(run), "--quiet", "--set", "seed=4")
    assert refused.returncode == 2
    (line,) = refused.stderr.strip().splitlines()
    assert "drop --set" in line and "budget.evaluations" in line
    nothing = evo("run", "--resume", str(run), "--workers", "0", "--quiet",
                  "--set", "budget.evaluations=500")  # fmt: skip
    assert nothing.returncode == 2
    assert "ended by success" in nothing.stderr.strip().splitlines()[-1]
    assert sorted(p.name for p in run.iterdir()) == listing  # nothing written
    assert summary(run) == ended
