"""The unsafe pruners' accounting on hand-made child logs whose answers are known."""

from __future__ import annotations

import json

import pytest
from evo_iupg.master.pruners import (
    Child,
    children_from_events,
    halving_pruner,
    median_pruner,
    outcomes_from_json,
    outcomes_to_json,
    pruner_table,
    run_pruner_table,
    safe_rule,
)


def child(values, joined=False, safe=None, epoch=0, t=10) -> Child:
    full = len(values) * t
    return Child(epoch, tuple(tuple(v) for v in values), t, joined, full if safe is None else safe)


def test_the_median_pruner_stops_a_late_bloomer_and_counts_it_as_an_innocent():
    history = [child([(0.5, 0.5), (0.5, 0.5), (0.5, 0.5)]) for _ in range(5)]
    # bad on the first environment, excellent afterwards: it joins the front
    bloomer = child([(0.1, 0.1), (1.0, 1.0), (1.0, 1.0)], joined=True)
    steady = child([(0.6, 0.4), (0.6, 0.4), (0.6, 0.4)])  # below the median in one only
    out = median_pruner([*history, bloomer, steady])
    assert out.children == 7 and out.stopped == 1 and out.innocents_convicted == 1
    # the bloomer ran one of its three environments: 20 of 210 steps saved
    assert out.steps_full == 210 and out.steps_pruned == 190


def test_the_median_pruner_waits_for_enough_history():
    logs = [child([(0.9, 0.9), (0.9, 0.9)])] + [child([(0.1, 0.1), (0.1, 0.1)])] * 3
    assert median_pruner(logs).stopped == 0


def test_halving_decides_only_at_rungs_1_2_4_and_within_an_epoch():
    history = [child([(0.5,)] * 5) for _ in range(5)]
    # fine at rungs 1, 2 and 4, below half the others only after environment 3: no rung there
    late = child([(0.6,), (0.6,), (0.0,), (1.0,), (0.6,)])
    # poor after 4 environments (rung 4): stopped there, one of five environments saved
    poor = child([(0.6,), (0.6,), (0.3,), (0.3,), (0.9,)], joined=True)
    other_epoch = child([(0.0,)] * 5, epoch=1)  # no history in its epoch yet
    out = halving_pruner([*history, late, poor, other_epoch])
    assert out.stopped == 1 and out.innocents_convicted == 1
    assert out.steps_full == 400 and out.steps_pruned == 390


def test_the_safe_rule_line_counts_its_own_stops():
    logs = [child([(0.1,)] * 3, safe=12), child([(0.9,)] * 3, joined=True)]
    out = safe_rule(logs)
    assert out.stopped == 1 and out.innocents_convicted == 0
    assert out.steps_pruned == 12 + 30 and out.steps_full == 60


def test_children_are_read_from_a_run_without_stopping():
    events = [
        {"type": "evaluation", "kind": "init", "epoch": 0, "envs": [0], "values": {"0": [0.2]}},
        {
            "type": "evaluation",
            "kind": "child",
            "epoch": 0,
            "envs": [3, 1],
            "values": {"1": [0.5], "3": [0.25]},
            "first_dominated": [1, 4],
            "joined_front": False,
            "stopped_env": None,
        },
    ]
    (c,) = children_from_events(events, steps_per_env=10)
    assert c.values == ((0.25,), (0.5,)) and c.safe_steps == 14 and c.full_steps == 20


def test_a_pruner_table_goes_through_json_unchanged_and_a_bad_row_is_named():
    history = [child([(0.6, 0.6), (0.6, 0.6)]) for _ in range(6)]
    rows = pruner_table([*history, child([(0.1, 0.1), (0.9, 0.9)], joined=True)])
    assert rows[1].stopped == 1  # the median pruner convicted the late bloomer
    assert outcomes_from_json(json.loads(json.dumps(outcomes_to_json(rows)))) == rows
    bad = outcomes_to_json(rows)
    bad[2]["stopped"] = 1.5
    with pytest.raises(ValueError, match="row 'halving': a count is not a whole number"):
        outcomes_from_json(bad)
    with pytest.raises(ValueError, match="not an object of name, children"):
        outcomes_from_json([{"name": "median"}])


def test_only_a_run_without_stopping_has_a_pruner_table():
    events = [
        {"type": "evaluation", "kind": "child", "epoch": 0, "envs": [0, 1],
         "values": {"0": [0.5, 0.5], "1": [0.5, 0.5]}, "first_dominated": None,
         "joined_front": True, "stopped_env": None},
    ]  # fmt: skip
    assert run_pruner_table(events, "none", 10) == pruner_table(children_from_events(events, 10))
    assert run_pruner_table(events, "both", 10) is None
    assert run_pruner_table([], "none", 10) is None
