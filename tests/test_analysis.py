"""Across-run analysis (Fig. 5, Table II) on summaries with known cost curves."""

from __future__ import annotations

import json

import numpy as np
import pytest
from evo_iupg.common.core.accounting import VARIANTS
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis import shaping_costs, write_aggregate


def summary(costs_by_variant, task="quadruped"):
    n = len(next(iter(costs_by_variant.values())))
    conquered = [
        {"k": k + 1, "steps_by_variant": {v: costs_by_variant[v][k] for v in VARIANTS}}
        for k in range(n)
    ]
    return {"task": task, "conquered": conquered}


def test_quadratic_and_linear_costs_are_recognised():
    k = np.arange(1, 7, dtype=float)
    quad, lin = 50 * k**2 + 10 * k, 30 * k + 5
    runs = [
        summary({"ws0bs0": quad * s, "ws1bs0": quad * s, "ws0bs1": lin * s, "ws1bs1": lin * s})
        for s in (0.9, 1.1)
    ]
    costs = {c.variant: c for c in shaping_costs(runs)}
    none, both = costs["ws0bs0"], costs["ws1bs1"]
    assert np.allclose(none.mean_steps, quad) and np.allclose(both.mean_steps, lin)
    assert none.quadratic.r2 == pytest.approx(1.0) and none.linear.r2 < 0.99
    assert none.nonlinear_contribution == pytest.approx(50 / 60)
    assert abs(both.nonlinear_contribution) < 1e-9 and both.linear.r2 == pytest.approx(1.0)


def test_only_the_environments_every_run_reached_are_pooled():
    a = summary({v: [1.0, 2.0, 3.0, 4.0, 5.0] for v in VARIANTS})
    b = summary({v: [2.0, 4.0, 6.0] for v in VARIANTS})
    costs = shaping_costs([a, b])
    assert list(costs[0].k) == [1.0, 2.0, 3.0]
    assert np.allclose(costs[0].mean_steps, [1.5, 3.0, 4.5])


def test_bad_sets_of_runs_are_rejected(tmp_path):
    with pytest.raises(BadInput, match="at least 3"):
        shaping_costs([summary({v: [1.0, 2.0] for v in VARIANTS})])
    for name, task in (("a", "quadruped"), ("b", "arm")):
        (tmp_path / name).mkdir()
        s = summary({v: [1.0, 2.0, 3.0] for v in VARIANTS}, task)
        (tmp_path / name / "summary.json").write_text(json.dumps(s))
    with pytest.raises(BadInput, match="different tasks"):
        write_aggregate([tmp_path / "a", tmp_path / "b"], tmp_path / "out")
    with pytest.raises(BadInput, match="no such file"):
        write_aggregate([tmp_path / "missing"], tmp_path / "out")


def test_the_aggregate_writes_its_table_and_figure(tmp_path):
    k = np.arange(1, 6, dtype=float)
    for i in range(2):
        (tmp_path / f"r{i}").mkdir()
        s = summary({v: list((i + 1) * k**2) for v in VARIANTS})
        (tmp_path / f"r{i}" / "summary.json").write_text(json.dumps(s))
    paths = write_aggregate([tmp_path / "r0", tmp_path / "r1"], tmp_path / "out")
    assert (tmp_path / "out" / "table2.md").read_text().count("| ws") == 4
    assert (tmp_path / "out" / "fig5.png").read_bytes()[:4] == b"\x89PNG"
    assert len(paths) == 3
