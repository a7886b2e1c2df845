"""How a jog line is spelled so that a byte lost on the way cannot send the stage the wrong way.

Pure text and arithmetic, no I/O.  GRBL has no checksum, and the commonest fault of a serial
line is a byte lost (a framing error drops it).  A runaway past the target is bounded by the
two-jog lowering (``guard.plan_move``), but a lost minus sign (``Z-0.030`` read as ``Z0.030``)
sends a relative jog the wrong way at full feed, and the firmware's prepared step segments and
deceleration carry it 7-9 um before a jog cancel stops it: more than the 5 um the plate may move.

So a fast leg is checked against every line one lost byte can make of it, parsed as GRBL would
parse it (``target_after_loss``): refused (a malformed word, a missing feed, a target outside
the soft limits ``-$132 .. 0`` mm), or a target on the right side of the start.  The fast leg is
sent in the first spelling no lost byte reverses (``safe_leg``): the form asked for, or the other
one: the relative jog (``$J=G91 G21 Z-0.022 F6``; raising, it has no sign to lose), or the
absolute jog to the same end (``$J=G53 G21 Z-0.082 F6``: with
soft limits, a lost minus sign makes a target above machine zero, which GRBL refuses with
``error:15`` without moving, and the driver sends the line again), ending a few micrometres
sooner where the digits need it (``Z-0.082`` losing its ``8`` is ``Z-0.02``, behind a start at
-60 um; ``Z-0.079`` losing any digit is not).  Where no fast leg is safe (no soft limits, a
position reported in the work frame, or more than 1 mm below machine zero, where a lost
leading digit always shortens the target by most of a millimetre), the whole move is made at
the final approach's feed, slow enough that its wrong-way travel, like its over-travel, stays
within the bar.
"""

from __future__ import annotations

import functools
import re

from daq.instruments.stepper import protocol as grbl

_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)")
_JOG_G = {"21", "53", "90", "91"}  # the G words our jog lines carry; another (G1, G2, G5, G9) is refused


def target_after_loss(line: str, start_mm: float, *, travel_mm: float | None) -> float | None:
    """The Z target (mm, in the frame of ``start_mm``) GRBL would jog to on receiving ``line``, or None if refused.

    ``travel_mm`` is ``$132`` when soft limits are on and positions are in the machine frame
    (a target outside ``-travel_mm .. 0`` is refused); None when GRBL's check cannot be judged here.
    Only the words of the driver's own jog lines are known: anything else counts as refused.
    """
    text = line.replace(" ", "")
    if not text.startswith("$J="):
        return None
    words = _words(text[3:])
    if words is None or set(words) - {"G", "Z", "F"} or "Z" not in words or "F" not in words:
        return None
    g_words = words.get("G", [])
    if any(g not in _JOG_G for g in g_words) or len(g_words) != len(set(g_words)) or {"90", "91"} <= set(g_words):
        return None
    if len(words["Z"]) != 1 or len(words["F"]) != 1 or not float(words["F"][0]) > 0:
        return None
    z_mm = float(words["Z"][0])
    target_mm = start_mm + z_mm if "91" in g_words and "53" not in g_words else z_mm
    if travel_mm is not None and not -travel_mm <= target_mm <= 0.0:
        return None  # error:15, jog target exceeds machine travel: not executed
    return target_mm


def worst_reversal_um(line: str, start_um: float, target_um: float, *, travel_mm: float | None) -> float:
    """How far (um, >= 0) behind ``start_um`` the worst single lost byte of ``line`` would send the stage."""
    direction = 1.0 if target_um >= start_um else -1.0
    worst = 0.0
    for k in range(len(line)):
        target_mm = target_after_loss(line[:k] + line[k + 1:], start_um / 1000.0, travel_mm=travel_mm)
        if target_mm is not None:
            worst = max(worst, (start_um - target_mm * 1000.0) * direction)
    return worst


def spellings(start_um: float, target_um: float, feed_mm_min: float, *, relative: bool, machine: bool) -> list[str]:
    """The two lines that jog from ``start_um`` to ``target_um`` (whole um), the asked-for form (``relative``) first."""
    lines = [grbl.jog_z_command(round(target_um - start_um) / 1000.0, feed_mm_min),
             grbl.jog_z_absolute_command(round(target_um) / 1000.0, feed_mm_min, machine=machine)]
    return lines if relative else lines[::-1]


@functools.lru_cache(maxsize=4096)  # pure, and a fill asks the same legs at every step of every run
def safe_leg(start_um: float, end_um: float, feed_mm_min: float, *, relative: bool, machine: bool,
             travel_mm: float | None) -> tuple[str, float] | None:
    """A fast leg from ``start_um`` towards ``end_um`` that no single lost byte reverses: (line, its end in um).

    Tries the ends from ``end_um`` back towards the start, one micrometre at a time (a leg ending
    sooner leaves more to the slow final approach, which is the only cost), each in its
    ``spellings``.  None if there is none: then the whole move is made at the approach's feed.
    """
    direction = 1.0 if end_um >= start_um else -1.0
    for k in range(int(abs(round(end_um) - round(start_um)))):
        end = round(end_um) - direction * k
        for line in spellings(start_um, end, feed_mm_min, relative=relative, machine=machine):
            if worst_reversal_um(line, start_um, end, travel_mm=travel_mm) == 0.0:
                return line, float(end)
    return None


def _words(text: str) -> dict[str, list[str]] | None:
    """``G53G21Z-0.090F6`` -> ``{"G": ["53", "21"], "Z": ["-0.090"], "F": ["6"]}``; None if malformed."""
    words: dict[str, list[str]] = {}
    at = 0
    while at < len(text):
        letter = text[at]
        match = _NUMBER.match(text, at + 1)
        if not letter.isalpha() or match is None:
            return None  # error:1 (no letter) or error:2 (no number)
        words.setdefault(letter, []).append(match.group(0).lstrip("+"))
        at = match.end()
    return words
