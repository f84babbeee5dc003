"""Savings a user can trust: simulator steps beside horizon steps (episodes that end early
fill their horizon without stepping), void stops explained, a run that stops nothing says why."""

from __future__ import annotations

import json
from pathlib import Path

from cli_runner import evo
from evo_iupg.common.core.accounting import variant_sim_steps, variant_steps
from evo_iupg.master.progress import Snapshot, panel_rows, saving_notes

HERE = Path(__file__).parent
CARTPOLE = ["--set", "env_id=CartPole-v1", "--set", "reward_bounds=0,1"]


def test_each_variant_pays_the_simulator_steps_up_to_its_stop():
    envs, t = (5, 3, 8), 10
    sims = {5: 10, 3: 4, 8: 7}  # environment 3 ended after 4 steps, 8 after 7
    assert variant_sim_steps(envs, sims, None) == dict.fromkeys(variant_steps(3, t, None), 21)
    cut = variant_sim_steps(envs, sims, (1, 6))  # dominated at step 6 of the second
    assert cut == {"ws0bs0": 21, "ws1bs1": 14, "ws0bs1": 14, "ws1bs0": 15}
    inside = variant_sim_steps(envs, sims, (1, 2))
    assert inside == {"ws0bs0": 21, "ws1bs1": 12, "ws0bs1": 14, "ws1bs0": 13}


def test_the_simulator_steps_of_a_run_without_stopping_are_exactly_what_stopping_takes(tmp_path):
    args = ["run", "gym", "--preset", "tiny", "--seed", "4", "--workers", "0", "--deterministic"]
    out = {}
    for mode in ("none", "both"):
        res = evo(*args, *CARTPOLE, "--stopping", mode, "--out", str(tmp_path / mode), cwd=HERE)
        assert res.returncode == 0, res.stderr
        out[mode] = json.loads((tmp_path / mode / "summary.json").read_text())
    full, cut = out["none"], out["both"]
    # a pole that falls ends the episode: most horizon steps are filled, not simulated
    assert full["simulator_steps"] < full["steps_simulated"]
    assert full["simulator_steps_by_variant"]["ws0bs0"] == full["simulator_steps"]
    assert cut["simulator_steps"] == full["simulator_steps_by_variant"]["ws1bs1"]
    assert cut["simulator_steps_by_variant"] is None  # cut evaluations: no counterfactual
    assert "simulator_steps=" in res.stdout + res.stderr  # the final line says it too
    report = evo("report", str(tmp_path / "none"), "--out", str(tmp_path / "rep"), cwd=HERE)
    assert report.returncode == 0, report.stderr
    text = (tmp_path / "rep" / "summary.txt").read_text()
    assert f"simulator steps {full['simulator_steps']} of {full['steps_simulated']}" in text


def test_void_stops_and_a_crowded_front_are_explained_in_one_line_each():
    snap = Snapshot(title="t", wall_s=1.0, evaluations=50, stopped=0, steps_simulated=900,
                    steps_by_variant={"ws0bs0": 870, "ws1bs1": 870}, void_stops=3,
                    void_steps=30, front_size=25, population=30)  # fmt: skip
    notes = saving_notes(snap)
    assert any("3 void stops" in n and "30 steps" in n for n in notes)
    assert any("front holds 25 of 30" in n for n in notes)
    assert ("note", notes[0]) in panel_rows(snap)
    quiet = Snapshot(title="t", wall_s=1.0, evaluations=50, stopped=4, steps_simulated=900,
                     front_size=3, population=30)  # fmt: skip
    assert saving_notes(quiet) == []
