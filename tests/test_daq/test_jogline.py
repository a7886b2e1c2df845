"""The spelling of a fast leg that no single lost byte can reverse, checked on cases worked by hand.

What GRBL does with a damaged jog line is read off its documented behaviour: a word without a
number (``error:2``) or a number without a letter (``error:1``) is refused, a jog without a feed is
refused (``error:22``), a G word a jog may not carry (``G1``, ``G2``, ``G5``, ``G9``) is refused, and
with soft limits a target outside ``-$132 .. 0`` mm is refused (``error:15``); the rest is executed.
"""

from __future__ import annotations

import pytest

from daq.instruments.stepper.jogline import safe_leg, target_after_loss, worst_reversal_um


@pytest.mark.parametrize("line, start_mm, travel_mm, target_mm", [
    ("$J=G91 G21 Z0.030 F6", -0.060, 20.0, -0.030),  # the minus lost: 30 um up, inside the travel
    ("$J=G91 G21 Z0.030 F6", 0.0, 20.0, None),  # ... from machine zero: above it, error:15
    ("$J=G53 G21 Z0.079 F6", -0.060, 20.0, None),  # an absolute target above machine zero
    ("$J=G53 G21 Z0.079 F6", -0.060, None, 0.079),  # ... without soft limits: executed
    ("$J=G53 G21 Z-0.09 F6", -0.060, 20.0, -0.090),  # a trailing 0 lost: the same target
    ("$J=G53 G21 Z-0079 F6", -0.060, 20.0, None),  # the point lost: -79 mm, beyond the 20 mm travel
    ("$J=G91 G21 Z-0.030 6", -0.060, 20.0, None),  # the F lost: '-0.0306' and no feed
    ("$J=G91 G21 Z-0.030 F", -0.060, 20.0, None),  # the feed's number lost
    ("$J=G1 G21 Z-0.030 F6", -0.060, 20.0, None),  # G91 read as G1: not a jog word
    ("$J=G91 G21 -0.030 F6", -0.060, 20.0, None),  # the Z lost: a number without a letter
    ("$=G91 G21 Z-0.030 F6", -0.060, 20.0, None),  # not a jog
    ("$J=G91 G21 Z-0.030F6", -0.060, 20.0, -0.090),  # a space lost: GRBL ignores spaces
])
def test_what_grbl_does_with_a_line_that_lost_a_byte(line, start_mm, travel_mm, target_mm):
    result = target_after_loss(line, start_mm, travel_mm=travel_mm)
    assert result == (None if target_mm is None else pytest.approx(target_mm, abs=1e-9))


def test_a_relative_lowering_is_reversed_by_its_minus_sign_and_by_nothing_else():
    assert worst_reversal_um("$J=G91 G21 Z-0.022 F6", -60.0, -82.0, travel_mm=20.0) == pytest.approx(22.0)
    assert worst_reversal_um("$J=G91 G21 Z-0.022 F6", 0.0, -22.0, travel_mm=20.0) == 0.0  # refused above zero


def test_near_machine_zero_a_fast_leg_is_absolute_and_ends_where_no_lost_digit_reverses_it():
    # -82: 'Z-0.082' losing its 8 is 'Z-0.02', 62 um above a start at -60; -81, -80 likewise
    # ('Z-0.01', 'Z-0.00'); 'Z-0.079' losing any digit goes down, losing its sign is refused
    assert safe_leg(-60.0, -82.0, 6.0, relative=True, machine=True, travel_mm=20.0) == ("$J=G53 G21 Z-0.079 F6", -79.0)
    # from machine zero the relative leg is safe as it is: its lost sign is refused
    assert safe_leg(0.0, -22.0, 6.0, relative=True, machine=True, travel_mm=20.0) == ("$J=G91 G21 Z-0.022 F6", -22.0)


def test_without_soft_limits_or_deeper_than_1_mm_no_lowering_fast_leg_is_safe():
    assert safe_leg(0.0, -22.0, 6.0, relative=True, machine=True, travel_mm=None) is None  # a lost sign jogs up
    # 'Z-1.122' (or any end down to the start) losing its leading 1 is near machine zero
    assert safe_leg(-1100.0, -1122.0, 6.0, relative=True, machine=True, travel_mm=20.0) is None


def test_a_raise_asked_absolute_is_sent_relative_when_a_lost_digit_would_reverse_the_absolute():
    # 'Z-0.100' from -300: a lost 1 is 'Z-0.00', further up; a lost sign is above zero: safe as asked
    assert safe_leg(-300.0, -100.0, 6.0, relative=False, machine=True, travel_mm=20.0) == ("$J=G53 G21 Z-0.100 F6",
                                                                                           -100.0)
    # 'Z-0.250' from -450: a lost 2 is 'Z-0.50', below the start; 'Z0.200' has no sign to lose ('Z0.00'
    # does not move, 'Z0.20' is the same, 'Z0200' is 200 mm up), with or without soft limits
    for travel_mm in (20.0, None):
        assert safe_leg(-450.0, -250.0, 6.0, relative=False, machine=True,
                        travel_mm=travel_mm) == ("$J=G91 G21 Z0.200 F6", -250.0)
