"""The roster alone: who is there, leaving, unable, gone; driven by a fake clock."""

from __future__ import annotations

from evo_iupg.master.roster import UNABLE_GRACE_S, UNABLE_LATELY_S, Roster


def test_joining_leaving_and_going():
    roster = Roster(before={"old"})
    roster.join("a")
    roster.join("b")
    assert roster.alive == {"a", "b"} and roster.everyone() == {"a", "b", "old"}
    assert roster.say_leaving("a") and roster.refuses("a") and not roster.refuses("b")
    assert roster.lose("a") is True  # it had said it was stopped
    assert roster.lose("b") is False  # lost without a word
    assert roster.alive == set() and roster.refuses("b") and not roster.leaving
    assert not roster.say_leaving("b")  # gone before its word came
    roster.join("b")  # back under its id
    assert roster.alive == {"b"} and not roster.refuses("b")


def test_a_run_fails_only_after_the_grace_with_no_able_worker():
    roster = Roster()
    roster.join("x")
    roster.say_unable("x", "no gym", now=0.0)
    assert roster.none_can_run(0.0) is None  # the grace starts
    assert roster.none_can_run(UNABLE_GRACE_S - 0.1) is None
    assert roster.none_can_run(UNABLE_GRACE_S) == ("x", "no gym")


def test_an_able_worker_resets_the_grace():
    roster = Roster()
    roster.join("x")
    roster.say_unable("x", "no gym", now=0.0)
    assert roster.none_can_run(0.0) is None
    roster.join("able")
    assert roster.none_can_run(UNABLE_GRACE_S + 1) is None
    roster.lose("able")
    assert roster.none_can_run(UNABLE_GRACE_S + 2) is None  # a new grace from here
    assert roster.none_can_run(2 * UNABLE_GRACE_S + 2) == ("x", "no gym")


def test_a_report_of_long_ago_from_a_worker_away_fails_nothing():
    roster = Roster()
    roster.join("x")
    roster.say_unable("x", "no gym", now=0.0)
    roster.lose("x")
    later = UNABLE_LATELY_S + 1
    assert roster.none_can_run(later) is None
    assert roster.none_can_run(later + UNABLE_GRACE_S + 1) is None
    # ... while one of the last minute does, once the grace is over
    roster.say_unable("x", "still no gym", now=later)
    assert roster.none_can_run(later + 1, grace_s=0.0) == ("x", "still no gym")


def test_a_worker_that_joins_again_is_asked_again():
    roster = Roster()
    roster.join("x")
    roster.say_unable("x", "no gym", now=0.0)
    roster.join("x")
    assert roster.unable == {} and roster.none_can_run(100.0, grace_s=0.0) is None
