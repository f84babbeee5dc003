"""The wire format: exact round trips, and every bad message rejected with a reason."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from evo_iupg.common.core.jobs import Job, Result, StopRecord
from evo_iupg.common.transport.wire import (
    SCHEMA_VERSION,
    WireError,
    decode,
    encode,
    job_from_wire,
    job_to_wire,
    result_from_wire,
    results_from_wire,
    results_to_wire,
)
from hypothesis import given, settings
from hypothesis import strategies as st

floats = st.floats(allow_nan=False, allow_infinity=False)


@given(st.lists(floats, min_size=1, max_size=30), st.lists(floats, min_size=0, max_size=12))
@settings(max_examples=50, deadline=None)
def test_job_round_trip_is_exact(genome, bar):
    bar_rows = np.array(bar[: len(bar) // 3 * 3]).reshape(-1, 3)
    job = Job(7, 11, np.array(genome), 2, 1, (3, 1), (1, 3, 5), {5: [0.25, 0.5, 1.0]}, bar=bar_rows)
    kind, body = decode(encode("jobs", "r1", job_to_wire(job, list(job.genome))), "r1")
    back = job_from_wire(body, np.asarray)
    assert kind == "jobs"
    assert back.genome.tobytes() == np.asarray(genome, dtype=float).tobytes()
    assert (
        back.bar.tobytes() == bar_rows.astype(float).tobytes() and back.bar.shape == bar_rows.shape
    )
    assert (back.envs, back.training_set, back.known) == (job.envs, job.training_set, job.known)


def test_result_round_trip_keeps_arrays_and_stop_records():
    extras = {4: np.arange(6, dtype=np.float32).reshape(2, 3)}
    res = Result(
        1,
        2,
        3,
        0,
        0,
        (4, 2),
        {4: [0.1, 0.2]},
        {4: 10, 2: 3},
        StopRecord(2, 3, "within", [0.5, 0.6]),
        (1, 3),
        10,
        extras,
        0.5,
        0.4,
        "w",
    )
    _, body = decode(encode("results", "r", results_to_wire([res])), "r", {"results"})
    (back,), errors = results_from_wire(body)
    assert errors == []
    assert back.extras[4].dtype == np.float32 and np.array_equal(back.extras[4], extras[4])
    assert back.stopped == res.stopped and back.first_dominated == (1, 3)
    assert back.values == res.values and back.steps == res.steps


def test_a_malformed_result_in_a_batch_costs_only_itself():
    good = [
        Result(j, 0, 10 + j, 0, 0, (0,), {0: [0.5]}, {0: 4}, None, None, 4, {}, 0.1, 0.1, "w")
        for j in (1, 2)
    ]
    wire = results_to_wire(good)
    wire["results"].insert(1, {"job_id": "not a result"})
    _, body = decode(encode("results", "r", wire), "r", {"results"})
    back, errors = results_from_wire(body)
    assert [r.job_id for r in back] == [1, 2] and back == good
    assert len(errors) == 1 and "malformed result" in str(errors[0])
    none, errors = results_from_wire({"no": "list"})
    assert none == [] and len(errors) == 1 and "malformed results" in str(errors[0])


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"\xc1\xc1garbage", "malformed"),
        (msgpack.packb([1, 2, 3]), "envelope"),
        (
            msgpack.packb({"v": SCHEMA_VERSION + 1, "run": "r", "kind": "jobs", "body": {}}),
            "version",
        ),
        (msgpack.packb({"v": SCHEMA_VERSION, "run": "other", "kind": "jobs", "body": {}}), "run"),
        (msgpack.packb({"v": SCHEMA_VERSION, "run": "r", "kind": "front", "body": {}}), "kind"),
    ],
)
def test_bad_messages_are_rejected_with_a_reason(data, needle):
    with pytest.raises(WireError, match=needle):
        decode(data, "r", {"jobs"})


def test_a_well_formed_envelope_with_a_bad_body_is_rejected():
    _, body = decode(encode("jobs", "r", {"job_id": "x"}), "r")
    with pytest.raises(WireError, match="malformed job"):
        job_from_wire(body, np.asarray)
    with pytest.raises(WireError, match="malformed result"):
        result_from_wire({"job_id": 1})
