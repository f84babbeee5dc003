"""The wire format: exact round trips, and every bad message rejected with a reason."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from evo_iupg.common.core.jobs import Job, Result, Stopping, StopRecord
from evo_iupg.common.core.spec import RunSpec
from evo_iupg.common.transport.wire import (
    KINDS,
    SCHEMA_VERSION,
    Ack,
    CampaignState,
    Config,
    Done,
    Failure,
    Front,
    Heartbeat,
    Hello,
    Idle,
    Jobs,
    Leaving,
    Results,
    WireError,
    campaign_state_to_wire,
    decode,
    encode,
    job_from_wire,
    job_to_wire,
    pack,
    result_from_wire,
    results_from_wire,
    results_to_wire,
    unpack,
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


# ------------------------------------------------------------- typed messages, kind by kind
SPEC = RunSpec("synthetic:SyntheticTask", "tiny", Stopping.parse("both"), {"seed": 3})
STATE = CampaignState("c-1", False, "abc", 1, 2)
#: one message of every kind, and the map that was its body before the kinds were typed: the
#: bytes must not change, or the schema version would have to
LEGACY = [
    (Hello("w", 3), {"worker": "w", "want": 3}),
    (Hello("w"), {"worker": "w"}),
    (Idle(), {}),
    (Done("budget"), {"stop_reason": "budget"}),
    (Ack(), {}),
    (Heartbeat("w", 4, 1), {"worker": "w", "job_id": 4, "attempt": 1}),
    (
        Front(1, 2, 3, np.eye(2), "me"),
        {"epoch": 1, "base": 2, "version": 3, "matrix": np.eye(2), "issuer": "me"},
    ),
    (
        Failure("w", 4, 1, 9, "boom"),
        {"worker": "w", "job_id": 4, "attempt": 1, "genome_id": 9, "error": "boom"},
    ),
    (
        Failure.of("w", None, "no extra"),
        {"worker": "w", "job_id": None, "attempt": None, "genome_id": None, "error": "no extra"},
    ),
    (Leaving("w"), {"worker": "w"}),
    (Jobs(({"job_id": 1},)), {"jobs": [{"job_id": 1}]}),
    (Results(({"job_id": 1},)), {"results": [{"job_id": 1}]}),
    (Config(SPEC), SPEC.to_json()),
    (STATE, campaign_state_to_wire(STATE)),
]
#: per kind, bodies its decoder refuses: a missing field, a field of the wrong type (a float,
#: an infinity or a bool where an integer belongs), a body that is not a map
MALFORMED_BODIES = {
    Hello: [{}, {"worker": 5}, {"worker": "w", "want": "many"}, {"worker": "w", "want": 2.0}],
    Idle: [[1], "idle"],
    Done: [{}, {"stop_reason": 5}],
    Ack: [None],
    Heartbeat: [
        {"worker": "w", "job_id": float("inf"), "attempt": 0},
        {"worker": "w", "job_id": 1},
        {"worker": "w", "job_id": True, "attempt": 0},
    ],
    Front: [
        {"epoch": 1, "base": 2, "version": 3},
        {"epoch": 1, "base": 2, "version": 3, "matrix": [[1.0]]},  # a list, not an array
        {"epoch": 1, "base": 2, "version": 3, "matrix": np.ones(3)},  # not a matrix
        {"epoch": 1, "base": 2, "version": 3.5, "matrix": np.ones((1, 2))},
    ],
    Failure: [
        {"worker": "w", "error": "e"},
        {"worker": "w", "job_id": "4", "attempt": 1, "genome_id": 9, "error": "e"},
        {"worker": "w", "job_id": 4, "attempt": 1, "genome_id": 9, "error": None},
    ],
    Leaving: [{}, {"worker": ["w"]}],
    Jobs: [{}, {"jobs": {"job_id": 1}}],
    Results: [{}, {"results": "none"}],
    Config: [
        {},
        {**SPEC.to_json(), "stopping": "sometimes"},
        {**SPEC.to_json(), "config": {"seed": "3"}},
        {**SPEC.to_json(), "task": 7},
    ],
    CampaignState: [{}, {**campaign_state_to_wire(STATE), "finished": "no"}],
}


@pytest.mark.parametrize(("message", "legacy"), LEGACY, ids=lambda m: type(m).__name__)
def test_every_kind_round_trips_in_the_bytes_it_had(message, legacy):
    data = pack(message, "r")
    assert data == encode(message.KIND, "r", legacy)
    back = unpack(data, "r", type(message))
    assert type(back) is type(message) and back.to_body().keys() == message.to_body().keys()
    if not isinstance(message, Front):  # an array has no plain ==
        assert back == message
    else:
        assert np.array_equal(back.matrix, message.matrix) and back.matrix.dtype == np.float64


def test_every_kind_has_a_malformed_case_and_one_typed_definition():
    assert set(MALFORMED_BODIES) == {type(m) for m, _ in LEGACY}
    assert {cls.KIND for cls in MALFORMED_BODIES} == KINDS


@pytest.mark.parametrize(
    ("cls", "body"),
    [(cls, body) for cls, bodies in MALFORMED_BODIES.items() for body in bodies],
    ids=lambda x: x.__name__ if isinstance(x, type) else "",
)
def test_a_malformed_body_of_any_kind_is_one_wire_error(cls, body):
    with pytest.raises(WireError, match=r"^malformed "):
        unpack(encode(cls.KIND, "r", body), "r", cls)


def test_unpack_takes_only_the_kinds_it_is_given():
    data = pack(Leaving("w"), "r")
    assert unpack(data, "r", Failure, Leaving) == Leaving("w")
    with pytest.raises(WireError, match="unexpected message kind 'leaving'"):
        unpack(data, "r", Failure)
