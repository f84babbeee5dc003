"""The Python API over run directories and campaigns, on real runs and on the committed
compact campaign: what it reads agrees with what the run wrote, a run still being written
reads as the whole lines so far, and it writes nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.api import (
    EVENT_COLUMNS,
    EventLog,
    open_campaign,
    open_run,
)
from evo_iupg.master.run import resolve_spec, run_serial

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN_MEDIUM = REPO / "docs" / "data" / "campaign_medium"


def tree(path: Path) -> list[tuple[str, int, int]]:
    """Every file under ``path`` with its size and modification time: what a reader must not
    change."""
    return sorted(
        (str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*")
    )


@pytest.fixture(scope="module")
def quadruped_run(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("quadruped") / "run"
    spec = resolve_spec("quadruped", "tiny", "both", None, {"budget.evaluations": "60"}, seed=2)
    return out, run_serial(spec, out, show_progress=False)


@pytest.fixture(scope="module")
def symreg_run(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("symreg") / "run"
    spec = resolve_spec("symreg", "tiny", "both", None, {"generations": "3"}, seed=3)
    return out, run_serial(spec, out, show_progress=False)


# ------------------------------------------------------------------ a finished run
def test_a_real_run_reads_as_it_was_written(quadruped_run):
    path, summary = quadruped_run
    before = tree(path)
    run = open_run(path)
    assert run.status == "done" and run.summary == summary
    assert run.spec["task"] == "quadruped" and run.config["budget.evaluations"] == 60
    assert run.objective_names == ["left_shoulder", "right_shoulder", "midpoint"]
    events = run.events
    assert len(events) == summary["evaluations"] == 60
    assert list(events.columns[: len(EVENT_COLUMNS)]) == list(EVENT_COLUMNS)
    assert events["evaluation"].tolist() == list(range(1, 61))
    assert int(events["stopped"].sum()) == summary["stopped_evaluations"]
    assert events["steps_simulated"].iloc[-1] == summary["steps_simulated"]
    assert int(events["steps"].sum()) == summary["steps_simulated"]
    # a stopped evaluation's fitness is its bound, per objective as well as in the list
    assert np.allclose(events["fitness.midpoint"], [f[2] for f in events["fitness"]])
    # where the run stands: the counts its own counters had at the end
    snap = run.snapshot()
    assert snap.evaluations == 60 and snap.stopped == summary["stopped_evaluations"]
    assert dict(snap.steps_by_variant) == summary["steps_by_variant"]
    assert snap.conquered == (len(summary["conquered"]), 12)
    assert run.conquered[-1]["evaluations"] == summary["conquered"][-1]["evaluations"]
    assert tree(path) == before  # it only reads


def test_the_front_history_ends_at_the_best_genomes(quadruped_run):
    path, _ = quadruped_run
    run = open_run(path)
    history = run.front_history
    assert len(history) > 5
    assert [c.evaluations for c in history] == sorted(c.evaluations for c in history)
    best = run.best
    last = history[-1]
    assert sorted(map(tuple, last.front.tolist())) == sorted(tuple(m["fitness"]) for m in best)
    assert sorted(last.genome_ids) == sorted(m["genome_id"] for m in best)
    front = run.front
    assert sorted(front["genome"]) == sorted(m["genome_id"] for m in best)
    # each member joined at an evaluation of its own genome that joined the front
    events = run.events.set_index("evaluation")
    for genome, joined in zip(front["genome"], front["joined"], strict=True):
        assert events.loc[joined, "genome"] == genome and events.loc[joined, "joined_front"]
    assert front.attrs["hypervolume"] == pytest.approx(history[-1].hypervolume)
    hv = run.hypervolume
    assert len(hv) == len(history) and hv["steps_ws0bs0"].is_monotonic_increasing


def test_a_crowding_run_has_events_but_no_front(symreg_run):
    path, summary = symreg_run
    run = open_run(path)
    assert not run.is_pareto
    assert len(run.events) == summary["evaluations"]
    assert run.front_history == [] and run.hypervolume.empty
    snap = run.snapshot()
    assert dict(snap.steps_by_variant) == summary["steps_by_variant"]
    assert snap.steps_simulated == summary["steps_simulated"]
    assert snap.generations == (3, 3)


# ------------------------------------------------------------------ a run still going
def test_a_log_being_written_reads_as_its_whole_lines(quadruped_run, tmp_path):
    source, summary = quadruped_run
    lines = (source / "events.jsonl").read_bytes().splitlines(keepends=True)
    target = tmp_path / "live"
    target.mkdir()
    shutil.copy(source / "config.json", target / "config.json")
    log = target / "events.jsonl"
    half = len(lines) // 2
    log.write_bytes(b"".join(lines[:half]) + lines[half][:17])  # a line cut in the middle
    run = open_run(target)
    assert run.status == "unfinished" and run.summary is None
    assert len(run.raw_events) == half and run.log.malformed == 0
    seen = len(run.events)
    with open(log, "ab") as fh:  # the writer finishes the line and goes on
        fh.write(lines[half][17:] + b"".join(lines[half + 1 :]))
    assert run.refresh() == len(lines) - half
    assert len(run.events) == summary["evaluations"] > seen
    assert dict(run.snapshot().steps_by_variant) == summary["steps_by_variant"]
    # a resume cuts the log back: it is read again from its start
    log.write_bytes(b"".join(lines[:half]))
    run.refresh()
    assert len(run.raw_events) == half
    assert len(run.events) == sum(b'"type":"evaluation"' in line for line in lines[:half])


def test_the_event_log_skips_what_is_not_an_event(tmp_path):
    path = tmp_path / "events.jsonl"
    path.write_bytes(b'{"type": "start"}\n{not json\n[1, 2]\n\n{"type": "budget"}\n')
    log = EventLog(path)
    new, reset = log.refresh()
    assert [e["type"] for e in new] == ["start", "budget"] and not reset
    assert log.malformed == 2
    assert log.refresh() == ([], False)


# ------------------------------------------------------------------ a campaign
def test_the_committed_campaign_opens_with_its_31_runs():
    before = tree(CAMPAIGN_MEDIUM)
    campaign = open_campaign(CAMPAIGN_MEDIUM)
    table = campaign.runs
    assert len(campaign) == len(table) == 31
    assert (table["status"] == "done").all()
    assert table["task"].value_counts().to_dict() == {"arm": 21, "quadruped": 10}
    arm = table[table["task"] == "arm"]
    assert sorted(set(arm["set.objectives"])) == ["001", "010", "011", "100", "101", "110", "111"]
    assert set(arm["set.budget.cpu_s"]) == {1200.0}
    assert table[table["task"] == "quadruped"]["set.objectives"].isna().all()
    assert (table["saved_ws0bs0"] == 0).all()
    saved = 100 * (1 - table["steps_ws1bs1"] / table["steps_ws0bs0"])
    assert np.allclose(table["saved_ws1bs1"], saved)
    # a compact run: no events, yet everything else reads
    name = "quadruped-medium-s1-both"
    run = campaign.run(name)
    assert run.status == "done" and run.events.empty and run.front_history == []
    assert run.cost["kind"] == "shaping" and run.summary["evaluations"] == 4384
    front = run.front
    assert len(front) == len(run.best) and front["joined"].isna().all()
    assert 0 < front.attrs["hypervolume"] <= 1
    assert [r.name for r in campaign] == list(table["name"])
    assert tree(CAMPAIGN_MEDIUM) == before


def test_the_package_namespace_exports_the_api():
    import evo_iupg.api as api
    from evo_iupg.master import api as master_api

    assert api.open_run is master_api.open_run and api.open_campaign is master_api.open_campaign


def test_what_is_not_a_run_or_a_campaign_is_one_line(tmp_path):
    with pytest.raises(BadInput, match="no such run directory"):
        open_run(tmp_path / "nope")
    with pytest.raises(BadInput, match=r"not a run directory \(no config.json\)"):
        open_run(tmp_path)
    with pytest.raises(BadInput, match="not a campaign directory"):
        open_campaign(tmp_path)
    (tmp_path / "config.json").write_text("[1]")
    with pytest.raises(BadInput, match="not a run's config"):
        open_run(tmp_path)
    campaign = open_campaign(CAMPAIGN_MEDIUM)
    with pytest.raises(BadInput, match="no run 'nope'"):
        campaign.run("nope")
