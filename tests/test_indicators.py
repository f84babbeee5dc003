"""Multiobjective indicators (moocore): hypervolume and attainment surfaces with answers worked
out by hand, the hypervolume history of real runs, its compact file, and the figures of
``evo report`` drawn from them."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.indicators import (
    FRONT_EVENTS,
    attainment_surfaces,
    checked_hypervolume_table,
    hypervolume,
    hypervolume_table,
    normalised,
    staircase,
)
from evo_iupg.master.api import open_run
from evo_iupg.master.report import write_attainment, write_report
from evo_iupg.master.run import resolve_spec, run_serial

SYNTHETIC = "synthetic:SyntheticTask"
REPO = Path(__file__).resolve().parents[1]
CAMPAIGN_MEDIUM = REPO / "docs" / "data" / "campaign_medium"


# ------------------------------------------------------------------ known answers
def test_hypervolume_of_hand_made_fronts():
    one = np.ones(2)
    assert hypervolume(np.array([[0.5, 0.5]]), one) == pytest.approx(0.25)
    # two boxes of 0.5 each overlapping in a 0.25 square
    assert hypervolume(np.array([[1.0, 0.5], [0.5, 1.0]]), one) == pytest.approx(0.75)
    # 3-D: 0.25 + 0.25 - 0.125 of their common box
    front = np.array([[1.0, 0.5, 0.5], [0.5, 1.0, 0.5]])
    assert hypervolume(front, np.ones(3)) == pytest.approx(0.375)
    # normalised by hmax: the same front on objectives twice as large
    assert hypervolume(2 * front, 2 * np.ones(3)) == pytest.approx(0.375)
    # a dominated member adds nothing; an empty front has none
    assert hypervolume(np.array([[0.5, 0.5], [0.4, 0.4]]), one) == pytest.approx(0.25)
    assert hypervolume(np.zeros((0, 2)), one) == 0.0


def test_normalised_clips_to_the_unit_cube():
    got = normalised(np.array([[2.0 + 1e-12, 1.0]]), np.array([2.0, 4.0]))
    assert got.tolist() == [[1.0, 0.25]]


def test_attainment_surfaces_of_three_single_point_runs():
    fronts = [np.array([[0.2, 0.8]]), np.array([[0.8, 0.2]]), np.array([[0.5, 0.5], [0.4, 0.4]])]
    got = attainment_surfaces(fronts, np.ones(2))
    # attained by one run of three (25%: ceil(0.75)), by two (the median), by all three
    assert sorted(map(tuple, got[25].round(12).tolist())) == [(0.2, 0.8), (0.5, 0.5), (0.8, 0.2)]
    assert sorted(map(tuple, got[50].round(12).tolist())) == [(0.2, 0.5), (0.5, 0.2)]
    assert got[75].round(12).tolist() == [[0.2, 0.2]]


def test_staircase_bounds_the_dominated_region():
    xs, ys = staircase(np.array([[0.2, 0.8], [0.8, 0.2], [0.5, 0.5], [0.4, 0.4]]))
    assert xs.tolist() == [0.0, 0.2, 0.2, 0.5, 0.5, 0.8, 0.8]
    assert ys.tolist() == [0.8, 0.8, 0.5, 0.5, 0.2, 0.2, 0.0]


# ------------------------------------------------------------------ real runs
def make_run(out: Path, sets: dict[str, str]) -> dict:
    spec = resolve_spec(SYNTHETIC, "tiny", "both", None, sets, seed=3)
    return run_serial(spec, out, show_progress=False)


@pytest.fixture(scope="module")
def improving_run(tmp_path_factory) -> Path:
    """A run whose front only improves: no shaping (nothing reaches the threshold), and a
    population large enough that no front member is ever overwritten."""
    out = tmp_path_factory.mktemp("improving") / "run"
    make_run(out, {"budget.evaluations": "200", "threshold": "1.0", "population": "40"})
    return out


@pytest.fixture(scope="module")
def shaping_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("shaping") / "run"
    make_run(out, {"budget.evaluations": "200"})
    return out


def test_hypervolume_never_falls_while_the_front_only_improves(improving_run):
    run = open_run(improving_run)
    kinds = {e["type"] for e in run.raw_events}
    assert not kinds & FRONT_EVENTS  # the precondition: only joins change this front
    hv = run.hypervolume["hypervolume"].to_numpy()
    assert len(hv) > 10 and np.all(np.diff(hv) >= 0) and hv[-1] > hv[0] > 0
    # one entry per evaluation that joined the front
    assert len(hv) == int(run.events["joined_front"].sum())


def test_hypervolume_falls_only_where_the_front_loses_members(shaping_run):
    run = open_run(shaping_run)
    changes = run.front_history
    assert {e["type"] for e in run.raw_events} & {"front_rebuilt", "front_shrink"}
    # the events after which the front may have lost a member, by evaluation count
    losing = {
        n
        for n, e in _numbered(run.raw_events)
        if e["type"] in FRONT_EVENTS or e["type"] == "new_environment"
    }
    for before, after in itertools.pairwise(changes):
        if after.hypervolume < before.hypervolume - 1e-15:
            assert any(before.evaluations <= n <= after.evaluations for n in losing)
    # every recorded value is the hypervolume of the front recorded with it
    for c in changes:
        assert c.hypervolume == pytest.approx(hypervolume(c.front, run.hmax))


def _numbered(events: list[dict]) -> list[tuple[int, dict]]:
    n, out = 0, []
    for e in events:
        n += e["type"] == "evaluation"
        out.append((n, e))
    return out


def test_the_compact_table_round_trips_and_bad_tables_are_refused(shaping_run):
    run = open_run(shaping_run)
    sha = run.summary["front_history_sha256"]
    table = hypervolume_table(run.front_history, run.objective_names, run.hmax, sha)
    table = json.loads(json.dumps(table))
    assert checked_hypervolume_table(table, "t") is table
    assert table["hypervolume"] == [c.hypervolume for c in run.front_history]
    broken = {**table, "hypervolume": table["hypervolume"][:-1]}
    with pytest.raises(BadInput, match=r"not .* numbers each"):
        checked_hypervolume_table(broken, "t")
    with pytest.raises(BadInput, match="not a hypervolume table"):
        checked_hypervolume_table({"format": 99}, "t")


def test_report_writes_the_hypervolume_and_front_figures(shaping_run, tmp_path):
    paths = write_report(shaping_run, tmp_path / "report")
    names = [p.name for p in paths]
    for stem in ("hypervolume", "front"):
        assert f"{stem}.png" in names and f"{stem}.svg" in names
        assert (tmp_path / "report" / f"{stem}.png").stat().st_size > 5000
    assert "f0" in (tmp_path / "report" / "front.svg").read_text(encoding="utf-8")
    # stored with the run, tied to its summary; the API reads it when the events are gone
    stored = json.loads((shaping_run / "hypervolume.json").read_text())
    run = open_run(shaping_run)
    assert stored["front_history_sha256"] == run.summary["front_history_sha256"]
    assert stored["hypervolume"] == run.hypervolume["hypervolume"].tolist()


def test_attainment_figures_of_the_committed_campaign(tmp_path):
    before = sorted((p.relative_to(CAMPAIGN_MEDIUM), p.stat().st_mtime_ns)
                    for p in CAMPAIGN_MEDIUM.rglob("*"))  # fmt: skip
    paths = write_attainment(CAMPAIGN_MEDIUM, tmp_path)
    stems = {p.stem for p in paths}
    # the quadruped's three objectives, and the arm's subsets of two or three (one alone has
    # no surface)
    assert stems == {
        "attainment-quadruped-left_shoulder-right_shoulder-midpoint",
        "attainment-arm-G-A",
        "attainment-arm-G-L",
        "attainment-arm-A-L",
        "attainment-arm-G-A-L",
    }
    svg = (tmp_path / "attainment-arm-G-A-L.svg").read_text(encoding="utf-8")
    assert "both (n=3)" in svg
    after = sorted((p.relative_to(CAMPAIGN_MEDIUM), p.stat().st_mtime_ns)
                   for p in CAMPAIGN_MEDIUM.rglob("*"))  # fmt: skip
    assert after == before
