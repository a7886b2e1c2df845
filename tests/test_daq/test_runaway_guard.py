"""The pure runaway guard on position sequences: where it cancels, and what a position at rest means.

Positions are in um; a lowering from 0 to -30 with a tolerance of 1.5 um (one step of 0.3125 um is
below GRBL's 1 um print resolution: 1 + 0.5).  Expected outcomes are worked out by hand from the
rule "outside = more than the tolerance past the target or behind the start".
"""

from __future__ import annotations

import pytest

from daq.instruments.stepper.guard import RunawayGuard, Verdict

LOWER = RunawayGuard(start_um=0.0, target_um=-30.0, tolerance_um=1.5)


def first_outside(guard: RunawayGuard, reports: list[float]) -> int | None:
    return next((k for k, z in enumerate(reports) if not guard.inside(z)), None)


@pytest.mark.parametrize("reports, cancel_at", [
    ([0.0, -7.0, -15.0, -23.0, -30.0, -30.0], None),  # a jog that goes where it was told
    ([0.0, -1.0, -1.5], None),  # within the tolerance behind the start: never
    ([0.0, -10.0, -20.0, -31.0, -31.6], 4),  # Z-0.30 instead of Z-0.030: past by 1.6 > 1.5
    ([0.0, 1.0, 2.0], 2),  # Z0.030 (the minus lost): 2 um the wrong way
    ([0.0, -10.0, -179.0, -20.0], 2),  # one report with a digit changed: cancelled, judged at rest
])
def test_a_lowering_is_cancelled_at_the_first_report_outside_its_move(reports, cancel_at):
    assert first_outside(LOWER, reports) == cancel_at


def test_a_raise_has_its_past_and_wrong_way_mirrored():
    up = RunawayGuard(start_um=-60.0, target_um=-30.0, tolerance_um=1.5)
    assert up.inside(-45.0) and up.inside(-28.6) and not up.inside(-28.4) and not up.inside(-61.6)
    assert up.past(-28.4) and not up.past(-61.6)


def test_at_rest_inside_the_move_the_report_was_wrong():
    judgement = LOWER.judge(rest_um=-20.0, last_um=-20.0, reported_um=-179.0)
    assert judgement.verdict is Verdict.REPORT_WAS_WRONG and judgement.where_um == -20.0


def test_at_rest_past_the_target_it_ran_away_and_the_sentence_says_how_far():
    judgement = LOWER.judge(rest_um=-38.0, last_um=-38.0, reported_um=-31.6)
    assert judgement.verdict is Verdict.RUNAWAY
    assert "ran 8.0 um past the commanded -30.000 um" in judgement.what


def test_at_rest_behind_the_start_it_moved_the_wrong_way():
    judgement = LOWER.judge(rest_um=8.3, last_um=8.3, reported_um=2.0)
    assert judgement.verdict is Verdict.RUNAWAY and "moved 8.3 um the wrong way" in judgement.what


def test_not_at_rest_in_time_the_last_report_is_where_it_is_described():
    judgement = LOWER.judge(rest_um=None, last_um=-52.0, reported_um=-31.6)
    assert judgement.verdict is Verdict.RUNAWAY and judgement.where_um == -52.0
    assert LOWER.judge(rest_um=None, last_um=None, reported_um=-31.6).where_um == -31.6


def test_a_fast_leg_that_stops_past_its_end_inside_the_whole_move_ended_early():
    # the fast leg of a 30 um lowering ends 8 um short (-22); the approach finishes from where it stopped
    leg = RunawayGuard(start_um=0.0, target_um=-22.0, tolerance_um=1.5, span_um=(0.0, -30.0))
    assert leg.judge(rest_um=-29.0, last_um=-29.0, reported_um=-23.6).verdict is Verdict.LEG_ENDED_EARLY
    assert leg.judge(rest_um=-22.5, last_um=-22.5, reported_um=-23.6).verdict is Verdict.REPORT_WAS_WRONG
    beyond = leg.judge(rest_um=-33.0, last_um=-33.0, reported_um=-23.6)
    assert beyond.verdict is Verdict.RUNAWAY and "past the commanded -30.000 um" in beyond.what


def test_stopped_the_wrong_way_within_the_slack_the_move_is_finished_beyond_it_it_ran_away():
    slow = RunawayGuard(start_um=0.0, target_um=-30.0, tolerance_um=1.5, slack_um=5.0)
    assert slow.judge(rest_um=3.3, last_um=3.3, reported_um=1.6).verdict is Verdict.STOPPED_IN_TIME
    assert slow.judge(rest_um=5.0, last_um=5.0, reported_um=1.6).verdict is Verdict.STOPPED_IN_TIME
    assert slow.judge(rest_um=5.4, last_um=5.4, reported_um=1.6).verdict is Verdict.RUNAWAY
    assert slow.judge(rest_um=-33.0, last_um=-33.0, reported_um=-31.6).verdict is Verdict.RUNAWAY  # past: no slack


@pytest.mark.parametrize("z_um, room", [
    (0.0, 1.5),  # at the start: the tolerance behind it
    (-10.0, 1.5 + 10.0),  # 10 um along: further from the start than from the target
    (-20.0, 30.0 + 1.5 - 20.0),  # nearer the target: what is left of the move, and the tolerance
    (-30.0, 1.5), (-31.5, 0.0), (-32.0, -0.5), (1.0, 0.5),  # at, on and beyond the edges
])
def test_the_room_left_in_a_move_is_the_distance_to_the_nearer_edge(z_um, room):
    assert LOWER.room_um(z_um) == pytest.approx(room)
    up = RunawayGuard(start_um=-30.0, target_um=0.0, tolerance_um=1.5)  # the mirror image
    assert up.room_um(-30.0 - z_um) == pytest.approx(room)


def test_a_poll_pause_is_the_time_to_cross_the_room_between_the_dense_interval_and_the_longest():
    from daq.instruments.stepper.guard import poll_pause_s

    # 100 um/s: 12 um of room takes 0.12 s to cross; 0.3 um less than the dense 7.5 ms; 100 um more than 0.2 s
    assert poll_pause_s(12.0, 100.0, 0.0075, 0.2) == pytest.approx(0.12)
    assert poll_pause_s(0.3, 100.0, 0.0075, 0.2) == 0.0075
    assert poll_pause_s(-2.0, 100.0, 0.0075, 0.2) == 0.0075  # outside already: never later than dense
    assert poll_pause_s(100.0, 100.0, 0.0075, 0.2) == 0.2
