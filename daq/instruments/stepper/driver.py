"""Driver for the GRBL 1.1 controller of the stepper that lowers the bottom plate (Z axis).

Moves are jogs (``$J=G91 G21 Z... F...``): they leave the modal G-code state alone, are
cancellable with 0x85, and an out-of-travel jog is refused with ``error:15`` instead of an
alarm (docs/protocols/grbl.md, 'Lowering the plate').  ``ok`` to a jog means *queued*: the move is known to be over when
a status poll shows ``Idle``, a ``G4 P0.01`` dwell is accepted and acknowledged (GRBL answers
``error:9`` to G-code while still jogging, and acknowledges a dwell only once the planner is
empty), and a final ``?`` reports the position.  A jog whose ``ok`` is lost or garbled is not
resent blindly: the driver waits for the stage to stop and compares the position with the
start and the target.

GRBL has no checksum in either direction, and a status report can arrive with a digit changed
(``-0.279`` read as ``-0.179``): a position the driver records or moves from is read from two
reports that agree, and a jog cancelled on a report that puts the stage past its target or
behind its start is failed only if the stage, at rest, is really there.

The layers: ``protocol.py`` encodes lines and parses replies; ``session.py`` keeps the
conversation (``GrblSession``: lines awaiting a reply, the alarm, the last report) and one
jog's bookkeeping (``JogWatch``: resends, replies, progress, deadlines), deciding without I/O;
``guard.py`` plans a move and judges positions (``RunawayGuard``); ``config.py`` reads ``$$``.
This driver owns only the I/O: it sends, polls, sleeps and raises, as those parts decide.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

from daq.errors import DeviceAlarm, DeviceError, DeviceTimeout, PortError, ProtocolError, RunawayError, SafetyLimitError
from daq.instruments.device import LineDevice
from daq.instruments.stepper import guard, jogline
from daq.instruments.stepper import protocol as grbl
from daq.instruments.stepper.config import StageConfig, read_config
from daq.instruments.stepper.session import Answered, GrblSession, IdleAction, JogWatch, Pushed, Reported, Unreadable
from daq.instruments.transport import LineChannel, TrafficHook
from daq.interfaces import Clock

log = logging.getLogger(__name__)

BAUDRATE = 115200
MOVING_STATES = ("Jog", "Run")


class GrblStepper(LineDevice):
    """The Z stage on a GRBL controller.

    Parameters
    ----------
    channel : LineChannel
        The controller's channel (LF terminator).
    clock : Clock
        Used to wait for moves and between status polls.
    feed_mm_min : float
        Jog feed rate in mm/min (6 mm/min: a 30 um lowering takes 0.3 s).
    max_move_um : float
        The driver's own per-move limit (defence in depth behind the plan's check).
    """

    DEVICE, EOL = grbl.DEVICE, grbl.EOL

    def __init__(self, channel: LineChannel, *, clock: Clock, feed_mm_min: float = 6.0, max_move_um: float = 200.0,
                 reply_timeout_s: float = 2.0, poll_interval_s: float = 0.2, retries: int = 3,
                 runaway_tolerance_um: float | None = None, resends: int = 8,
                 runaway_bar_um: float | None = guard.RUNAWAY_BAR_UM) -> None:
        super().__init__(channel, reply_timeout_s=reply_timeout_s, retries=retries)
        self.clock = clock
        self.feed_mm_min, self.max_move_um, self.poll_interval_s = feed_mm_min, max_move_um, poll_interval_s
        # A line refused as corrupted was not executed, so sending it again is safe and costs one
        # round trip: on a line that corrupts 30 % of the commands, 3 resends left 1 start in 30
        # refused (garbled-stepper seeds 5 and 55); 8 leave about 1 in 10^6.
        self.resends = resends
        self._runaway_tolerance_um = runaway_tolerance_um
        # how far past a target a corrupted jog may leave the plate; None: one jog per move, however fast
        self.runaway_bar_um = runaway_bar_um
        self._poll_times_s: deque[float] = deque(maxlen=50)  # how long the recent status polls took
        self.settings: dict[int, str] = {}
        self.config: StageConfig = read_config({}, feed_mm_min=feed_mm_min)  # GRBL's defaults until connect
        self.session = GrblSession()  # the conversation's state: lines awaiting a reply, the alarm, the last report
        self.last_z_um: float | None = None  # the last position a status report gave
        self._booting = False

    @property
    def alarm(self) -> str | None:
        """The last ``ALARM:N`` seen and not yet cleared by a reset."""
        return self.session.alarm

    @alarm.setter
    def alarm(self, code: str | None) -> None:
        self.session.alarm = code

    @classmethod
    def open(cls, url: str, *, clock: Clock, baudrate: int = BAUDRATE, traffic: TrafficHook | None = None,
             feed_mm_min: float = 6.0, max_move_um: float = 200.0) -> GrblStepper:
        """Open the controller at ``url`` (115200 8N1) and return the driver (call ``connect`` next)."""
        channel = cls.open_channel(url, baudrate=baudrate, timeout_s=2.0, traffic=traffic)
        return cls(channel, clock=clock, feed_mm_min=feed_mm_min, max_move_um=max_move_um)

    def connect(self, *, welcome_timeout_s: float = 2.5, home: bool = False, unlock: bool = False) -> dict[str, object]:
        """Wait for the start-up line, read version and settings, check the controller is usable.

        Opening the port usually resets an Arduino (DTR), which prints the welcome line after
        its boot; a board that does not reset prints nothing, which is fine.  With homing
        enabled GRBL boots in ``Alarm``: it is homed (``$H``, a motion towards the home
        switch) only if ``home`` is true, or unlocked (``$X``) only if ``unlock`` is true;
        otherwise connecting is refused, since its position is unknown.
        """
        version = self._await_welcome(welcome_timeout_s)
        self._booting = True  # a start-up line arriving late (a slow boot) is not a reset: nothing has moved
        try:
            info = self._query("$I")
        finally:
            self._booting = False
        settings = self._query("$$")
        self.settings = {m.number: m.value for m in settings if isinstance(m, grbl.Setting)}
        self.config = read_config(self.settings, feed_mm_min=self.feed_mm_min)  # one line for what it cannot honour
        status = self.status()
        if status.fields.get("inches"):
            raise DeviceError(grbl.DEVICE, "?", "$13", "refused: the controller reports positions in inches (4 "
                              "decimals) though its settings list no $13=1; set $13=0 (report mm)",
                              f"<{status.state}|...>")
        if status.state == "Alarm":
            if not (home or unlock):
                raise DeviceError(grbl.DEVICE, "?", "Alarm", "controller is in Alarm (position unknown): pass "
                                  "--home to run its homing cycle ($H), or --unlock ($X) if the position is known",
                                  "<Alarm|...>")
            if home:
                self.home()
            else:
                self._query("$X")
            status = self.status()
        feedback = {m.kind: m.text for m in info if isinstance(m, grbl.Feedback)}
        return {"version": version or feedback.get("VER", ""), "build": feedback.get("VER", ""),
                "options": feedback.get("OPT", ""), "settings": {f"${k}": v for k, v in self.settings.items()},
                "state": status.state, "z_um": round(status.z_mm * 1000.0, 3)}

    def home(self, *, timeout_s: float = 120.0) -> float:
        """Run the homing cycle (``$H``; its ``ok`` comes when the cycle is over); return Z in um.

        The controller must be Idle afterwards: an ``ok`` to a corrupted ``$H`` (GRBL may
        read it as another ``$`` command) is caught here, and homing is tried again.
        """
        for _ in range(self.resends + 1):
            self._query("$H", timeout_s=timeout_s)  # homing again is harmless: same switch, same zero
            status = self.status()
            if status.state == "Idle":
                return round(status.z_mm * 1000.0, 3)
            log.warning("stepper: %s after $H; homing again", status.state)
            self.link_stats.count()
        raise DeviceError(grbl.DEVICE, "$H", status.state, f"still {status.state} after homing "
                          f"{self.resends + 1} times (a '$H' corrupted on the way in is answered 'ok' without "
                          "homing: check the serial line, or the homing switch)", f"<{status.state}|...>")

    def needs_homing(self) -> bool:
        """Measure whether the controller is in Alarm (position unknown until homed or unlocked).

        After a critical alarm GRBL answers no ``?`` until a soft reset: an alarm seen earlier,
        or a controller that does not answer, counts as Alarm (``recover`` resets it).
        """
        if self.alarm is not None:
            return True
        try:
            return self._status_once(self.reply_timeout_s).state == "Alarm"
        except DeviceTimeout:
            return True

    def reset_and_home(self, *, welcome_timeout_s: float = 2.5) -> float:
        """Recover from an alarm: soft reset (0x18), wait for the start-up line, home; return Z in um."""
        self.recover(home=True)
        return self.position_um()

    def recover(self, *, home: bool = False, unlock: bool = False, welcome_timeout_s: float = 2.5) -> str:
        """Bring a controller in (or after) an alarm back to Idle, in bounded time; say what was done.

        Soft reset (0x18: GRBL answers nothing after a critical alarm until it gets one), wait
        for the start-up line; then, if it is still in Alarm, home (``$H``) when ``home``, else
        unlock (``$X``) when ``unlock``.  Raises ``DeviceError`` if it is left in Alarm (neither
        allowed) and ``DeviceTimeout`` if it does not answer after the reset.
        """
        was = self.alarm
        for _ in range(3):
            # GRBL enters its "Reset to continue" wait only after reporting the alarm, and clears
            # any reset already received as it does: a reset sent too early is lost, so resend.
            self.channel.send_bytes(self.session.realtime(grbl.SOFT_RESET))
            if self._await_welcome(welcome_timeout_s) is not None:
                break
        self.channel.discard_input(0.1)  # the [MSG:...] lines and a pending line's late ok
        self.alarm = None
        status = self._status_once(self.reply_timeout_s)
        done = f"reset{f' after ALARM:{was}' if was else ''}"
        if status.state == "Alarm":
            if home:
                self.home()
                done += ", homed"
            elif unlock:
                self._query("$X")
                done += ", unlocked ($X)"
            else:
                raise DeviceError(grbl.DEVICE, "0x18", "Alarm", f"{done}; still in Alarm: home it (--home) or "
                                  "unlock it (--unlock) before the next fill", "<Alarm|...>")
            status = self._status_once(self.reply_timeout_s)
        return f"stage {done}, now {status.state} at {status.z_mm * 1000.0:.3f} um"

    def make_safe(self, *, home: bool = False, unlock: bool = False) -> str | None:
        """Stop any motion (0x85) and leave the controller Idle; return what had to be done, if anything.

        A controller in alarm, or one that does not answer ``?``, is reset and then homed or
        unlocked as allowed (``recover``), within a bounded time.
        """
        self.channel.send_bytes(self.session.realtime(grbl.JOG_CANCEL))
        if self.alarm is None:
            deadline = self.clock.monotonic() + 5.0
            try:
                while True:
                    status = self._status_once(self.reply_timeout_s)
                    if status.state not in MOVING_STATES or self.clock.monotonic() > deadline:
                        break
                    self.clock.sleep(self.poll_interval_s)
                if status.state in MOVING_STATES:
                    raise DeviceError(grbl.DEVICE, "0x85", status.state, "still moving 5 s after a jog cancel")
                if status.state != "Alarm":
                    return None
            except (DeviceAlarm, DeviceTimeout, ProtocolError) as exc:
                log.warning("stepper: %s; resetting the controller", exc)
        return self.recover(home=home, unlock=unlock)

    def status(self) -> grbl.Status:
        """Measure the controller state and Z position (``?``), retrying link faults."""
        return self.retried(self._status_once, "?")

    def position_um(self) -> float:
        """Measure the Z position in micrometres (negative = plate lowered), from two reports that agree."""
        return round(self._agreed_status().z_mm * 1000.0, 3)

    def move_by_um(self, dz_um: float) -> float:
        """Move Z by ``dz_um`` (negative lowers the plate), wait for the end; return the new position.

        Raises ``SafetyLimitError`` before sending anything if ``|dz_um|`` exceeds
        ``max_move_um``; ``RunawayError`` (the jog cancelled) if the stage runs past the target;
        ``DeviceError`` if the stage stops away from its target (stall).
        """
        if not abs(dz_um) <= self.max_move_um:
            raise SafetyLimitError(f"move of {dz_um:g} um exceeds the per-move limit of {self.max_move_um:g} um")
        start = self._require_idle()
        start_um = start.z_mm * 1000.0
        target_um = start_um + dz_um
        self._check_travel(target_um, start)
        end_um = self._move(start, target_um, relative=True)
        if abs(end_um - target_um) > self._tolerance_um():
            raise DeviceError(grbl.DEVICE, "$J", "stall", f"stage stopped at {end_um:.3f} um, commanded "
                              f"{target_um:.3f} um (stall or lost steps)", f"Z {end_um:.3f} um")
        return round(end_um, 3)

    def move_to_um(self, target_um: float) -> float:
        """Move Z to ``target_um`` in absolute jogs of at most ``max_move_um``; return the final position.

        Absolute jogs (``$J=G53 ...`` in the machine frame) end where the firmware parsed the
        target, whatever rounding the earlier relative moves left: a return to a soft limit at
        Z = 0 is not refused as beyond travel.  Raises ``DeviceError`` if the stage ends away.
        """
        target_um = float(round(target_um))
        start = self._require_idle()
        self._check_travel(target_um, start)
        position = start.z_mm * 1000.0
        for _ in range(int(abs(target_um - position) // self.max_move_um) + 2):
            if abs(target_um - position) <= self._tolerance_um():
                return round(position, 3)
            leg = max(-self.max_move_um, min(self.max_move_um, target_um - position))
            leg_target = target_um if abs(leg) >= abs(target_um - position) else float(round(position + leg))
            position = self._move(start, leg_target, relative=False, from_um=position)
            if abs(position - leg_target) > self._tolerance_um():
                break
        if abs(target_um - position) > self._tolerance_um():
            raise DeviceError(grbl.DEVICE, "$J", "stall", f"stage stopped at {position:.3f} um, commanded "
                              f"{target_um:.3f} um", f"Z {position:.3f} um")
        return round(position, 3)

    def plan_move(self, distance_um: float) -> guard.Approach:
        """How a move of ``distance_um`` is made: a fast leg and a final approach (``guard.plan_move``).

        Planned from the controller's settings (feed limited by ``$112``, acceleration ``$122``,
        step size ``$102``) and the longest of the recent status polls.
        """
        speed = self.config.speed_mm_min
        if self.runaway_bar_um is None:
            return guard.Approach(distance_um, speed, 0.0, speed, math.nan)
        latency_s = max(self._poll_times_s, default=0.0)
        return guard.plan_move(distance_um, feed_mm_min=speed, accel_mm_s2=self.config.accel_mm_s2,
                               tolerance_um=self.runaway_tolerance_um, latency_s=latency_s,
                               longest_poll_s=self.poll_interval_s, bar_um=self.runaway_bar_um)

    def _move(self, start: grbl.Status, target_um: float, *, relative: bool, from_um: float | None = None) -> float:
        """Move from ``from_um`` (default: ``start``) to ``target_um`` as ``plan_move`` says; return Z at rest in um.

        The fast leg (a relative jog if ``relative``, else absolute) ends ``approach_um`` short; a
        runaway of it that comes to rest short of the target is not an error, the final approach
        (an absolute jog at the slow feed) finishes the move from wherever it stopped.
        """
        position = start.z_mm * 1000.0 if from_um is None else from_um
        span = (position, target_um)  # a leg that comes to rest inside it is finished, not failed
        machine = start.frame == "MPos"
        direction = 1.0 if target_um >= position else -1.0
        plan = self.plan_move(abs(target_um - position))
        if plan.approach_um == 0.0:  # one jog, as fast as configured
            line = (grbl.jog_z_command(round(target_um - position) / 1000.0, plan.feed_mm_min) if relative else
                    grbl.jog_z_absolute_command(round(target_um) / 1000.0, plan.feed_mm_min, machine=machine))
            return self._guarded_jog(line, abs(target_um - position), position, target_um,
                                     feed_mm_min=plan.feed_mm_min).z_mm * 1000.0
        leg = self._fast_leg(position, position + direction * plan.fast_um, plan.feed_mm_min, relative=relative,
                             machine=machine) if plan.fast_um >= 1.0 else None
        if leg is not None:
            line, leg_target = leg
            position = self._guarded_jog(line, abs(leg_target - position), position, leg_target,
                                         feed_mm_min=plan.feed_mm_min, span_um=span,
                                         finish_feed_mm_min=plan.approach_feed_mm_min).z_mm * 1000.0
            if abs(position - target_um) < 0.5 * grbl.RESOLUTION_MM * 1000.0:
                return position  # (a runaway of the fast leg stopped right at the target)
        line = grbl.jog_z_absolute_command(round(target_um) / 1000.0, plan.approach_feed_mm_min, machine=machine)
        return self._guarded_jog(line, abs(target_um - position), position, target_um,
                                 feed_mm_min=plan.approach_feed_mm_min, span_um=span).z_mm * 1000.0

    def _fast_leg(self, start_um: float, end_um: float, feed_mm_min: float, *, relative: bool,
                  machine: bool) -> tuple[str, float] | None:
        """The fast leg's line and end, spelled so that no lost byte reverses it (``jogline.safe_leg``).

        None if it cannot be: the move is then made whole at the approach's feed, whose wrong-way
        travel is within the bar, as its over-travel is.
        """
        travel_mm = self.config.max_travel_mm if self.config.soft_limits and machine else None
        leg = jogline.safe_leg(start_um, float(round(end_um)), feed_mm_min, relative=relative, machine=machine,
                               travel_mm=travel_mm)
        if leg is None:
            log.info("stepper: no spelling of a fast leg from %.3f um that a lost byte cannot reverse; the move is "
                     "made at the approach's feed", start_um)
        return leg

    def _check_travel(self, target_um: float, start: grbl.Status) -> None:
        """Refuse, before sending it, a move that the controller's soft limits would refuse (``$20``, ``$132``).

        GRBL checks a jog's target in the machine frame against ``-$132 .. 0`` mm; a report in the
        work frame (``$10`` bit 0 clear) does not say where that is, and the check is left to GRBL.
        """
        if not self.config.soft_limits or start.frame != "MPos":
            return
        travel_um = self.config.max_travel_mm * 1000.0
        if not -travel_um <= round(target_um) <= 0.0:
            raise SafetyLimitError(f"move to {target_um:.3f} um is outside the controller's travel, -{travel_um:g} "
                                   f"to 0 um (soft limits $20=1, $132={self.config.max_travel_mm:g} mm)")

    def stop(self) -> None:
        """Cancel a jog in progress (0x85) and leave the controller idle (``make_safe``, nothing allowed)."""
        self.make_safe()

    def _await_welcome(self, timeout_s: float) -> str | None:
        try:
            while True:
                line = self.channel.read_line(timeout_s, waiting_for="GRBL start-up line")
                try:
                    message = grbl.parse(line)
                except ProtocolError:
                    log.warning("stepper: skipped unreadable start-up line %r", line)
                    continue
                if isinstance(message, grbl.Welcome):
                    return message.version
        except DeviceTimeout:
            return None  # no reset on open (DTR disabled), or a garbled banner: $I tells the version

    def _query(self, text: str, timeout_s: float | None = None) -> list[grbl.Message]:
        """``_command`` for lines that are safe to repeat: a garbled or lost reply is retried."""
        return self.retried(lambda: self._command(text, timeout_s), text)

    def _command(self, text: str, timeout_s: float | None = None) -> list[grbl.Message]:
        """Send one line and collect messages up to its ``ok`` (``error:N``/``ALARM:N`` raise).

        A line rejected as malformed (a byte corrupted on the way in) was not executed, so
        it is sent again, at most ``resends`` times; refused every time, the error says so.
        """
        for attempt in range(self.resends + 1):
            try:
                return self._command_once(text, timeout_s)
            except DeviceError as exc:
                # GRBL refuses no '$' system command with error:9 (only G-code is locked in Alarm), so an
                # error:9 to '$H' or '$I' means the line arrived corrupted (e.g. 'H'): not executed either.
                garbled_system = text.startswith("$") and not text.startswith("$J") and exc.code == "9"
                malformed = exc.code.isdigit() and int(exc.code) in grbl.REJECTED_AS_MALFORMED
                if not (malformed or garbled_system):
                    raise
                if attempt == self.resends:
                    raise type(exc)(exc.device, exc.command, exc.code,
                                    f"{exc.detail}; refused {attempt + 1} times in a row, as a line corrupted on "
                                    "the way in is (check the serial line to the stepper)", exc.reply) from exc
                log.warning("stepper: %s; sending the line again", exc)
                self.link_stats.count()
        raise AssertionError("unreachable")

    def _command_once(self, text: str, timeout_s: float | None) -> list[grbl.Message]:
        self._send_line(text)
        collected: list[grbl.Message] = []
        while True:
            event = self._receive(timeout_s or self.reply_timeout_s, f"stepper {text!r}")
            if isinstance(event, Answered):
                grbl.raise_for(event.reply, text)
                return collected
            if isinstance(event, Pushed):  # (a stray status report answers an earlier '?')
                self._check_push(event.message, text)
                collected.append(event.message)

    def _status_once(self, timeout_s: float | None = None) -> grbl.Status:
        self.channel.send_bytes(self.session.realtime(grbl.STATUS_QUERY))
        while True:
            event = self._receive(timeout_s or self.reply_timeout_s, "stepper status '?'")
            if isinstance(event, Reported):
                self.last_z_um = event.status.z_mm * 1000.0
                return event.status
            self._check_push(event.reply if isinstance(event, Answered) else event.message, "?")

    def _check_push(self, message: grbl.Message, command: str) -> None:
        # (an ALARM:N is noted by the session: GRBL now answers nothing but a soft reset, see recover)
        grbl.raise_for(message, command)
        if isinstance(message, grbl.Welcome) and self._booting:
            log.info("stepper: the start-up line came late (a slow boot); asking again")
            raise ProtocolError(grbl.DEVICE, "start-up line during the first query", b"")
        if isinstance(message, grbl.Welcome):
            raise PortError(f"stepper: controller reset unexpectedly while waiting for {command!r} "
                            "(power glitch or DTR); its position is lost")
        if isinstance(message, grbl.Feedback) and message.kind == "MSG":
            log.info("stepper says: %s", message.text)

    def _agreed_status(self) -> grbl.Status:
        """Measure state and Z from consecutive reports until two agree (at rest: the same Z to the um).

        One report is not trusted for a position that is recorded or moved from: a digit corrupted
        on the way is a well-formed wrong position.  Two reports of a stage in motion never agree on
        Z; they agree on the state, which is all a caller needs of a moving stage.  Raises
        ``ProtocolError`` if ``retries + 1`` more reports give no agreeing pair.
        """
        previous = self.status()
        for _ in range(self.retries + 1):
            current = self.status()
            if current.state == previous.state and (current.state in MOVING_STATES
                                                    or abs(current.z_mm - previous.z_mm) < 0.5 * grbl.RESOLUTION_MM):
                return current
            log.warning("stepper: status reports disagree (%s at %.3f mm, then %s at %.3f mm); asking again",
                        previous.state, previous.z_mm, current.state, current.z_mm)
            self.link_stats.count()
            previous = current
        raise ProtocolError(grbl.DEVICE, f"no two consecutive status reports agreed in {self.retries + 3} "
                            "(a serial line corrupting the replies?)", f"<{previous.state}|Z:{previous.z_mm}>".encode())

    def _require_idle(self) -> grbl.Status:
        status = self._agreed_status()
        if status.state != "Idle":
            raise DeviceError(grbl.DEVICE, "?", status.state, f"stage is {status.state}, not Idle; refusing to move",
                              f"<{status.state}|...>")
        return status

    def _guarded_jog(self, line: str, distance_um: float, start_um: float, target_um: float, *,
                     feed_mm_min: float | None = None, span_um: tuple[float, float] | None = None,
                     finish_feed_mm_min: float | None = None) -> grbl.Status:
        """Send one jog line and watch the stage until the move is over; return the final status.

        ``?`` is polled often enough that the stage travels at most half of ``runaway_tolerance_um``
        between two polls; a report outside the move (``guard.RunawayGuard``) cancels the jog and the
        position at rest is judged (``_cancel_and_judge``).  Replies are read among the reports
        (``_take_replies``); the move is over when the stage is Idle and a dwell is acknowledged
        (``_on_report``; ``session.JogWatch`` keeps the bookkeeping and decides).  ``span_um`` is
        the whole move this jog is a leg of: past a fast leg's end inside the span, the status at
        rest is returned; ``finish_feed_mm_min`` is the feed of the jog that finishes an interrupted move.
        """
        feed = min(feed_mm_min or self.config.speed_mm_min, self.config.max_rate_mm_min)
        poll_s = guard.poll_interval_s(feed * 1000.0 / 60.0, self.runaway_tolerance_um, self.poll_interval_s)
        watch = JogWatch(line, start_um, target_um, self._tolerance_um(), self.retries,
                         self._move_time_s(distance_um, feed), poll_s, self.clock.monotonic())
        rule = guard.RunawayGuard(start_um, target_um, self.runaway_tolerance_um, span_um, self.runaway_bar_um or 0.0)
        anchor: _Anchor | None = None
        self._send_line(line)
        while True:
            sent_s = self.clock.monotonic()
            status, replies = self._poll(poll_s)
            self._take_replies(watch, replies, status)
            if status is not None and not rule.inside(status.z_mm * 1000.0):
                verdict, rest = self._cancel_and_judge(rule, status)
                if verdict is guard.Verdict.LEG_ENDED_EARLY:
                    log.warning("stepper: the stage ran past the end of a fast leg (%.3f um) and was stopped at "
                                "%.3f um, short of the move's target %.3f um (a corrupted jog line?); the final "
                                "approach finishes the move", target_um, rest.z_mm * 1000.0, rule.span_um[1] if
                                rule.span_um else target_um)
                    self.link_stats.count()
                    return rest
                if verdict is guard.Verdict.STOPPED_IN_TIME:  # the move now starts where the stage stopped
                    rule = rule.restarted_at(rest.z_mm * 1000.0)
                status = self._restart(watch, rule, rest, finish_feed_mm_min or feed)
            if status is not None:
                final = self._on_report(watch, rule, status)
                if final is not None:
                    return final
            self._check_overdue(watch)
            pause_s, anchor = self._poll_pause(rule, status, anchor, sent_s, feed * 1000.0 / 60.0, poll_s)
            self.clock.sleep(pause_s)

    def _poll_pause(self, rule: guard.RunawayGuard, status: grbl.Status | None, anchor: _Anchor | None,
                    sent_s: float, speed_um_s: float, dense_s: float) -> tuple[float, _Anchor | None]:
        """The pause before the next poll of a jog (``guard.poll_pause_s``), and the report it rests on.

        The room left in the move is taken from two consecutive reports of the stage moving, each
        checked against the other: the room the latest gives, and the room the one before gave less
        what the stage can have travelled since that poll was sent.  A single corrupted report (a
        digit changed) cannot lengthen the pause beyond what the other allows.  A lost report, a stage
        not moving (the jog not started, or over) and the first report of a jog wait ``dense_s``.
        """
        if status is None or status.state not in MOVING_STATES:
            return dense_s, None
        room_um = rule.room_um(status.z_mm * 1000.0)
        here = _Anchor(rule, room_um, sent_s)
        if anchor is None or anchor.rule is not rule:  # (a jog restarted: a new move, new reports)
            return dense_s, here
        bound_um = min(room_um, anchor.room_um - speed_um_s * (self.clock.monotonic() - anchor.sent_s))
        return guard.poll_pause_s(bound_um, speed_um_s, dense_s, self.poll_interval_s), here

    def _send_line(self, text: str) -> None:
        self.channel.send_bytes(self.session.send(text))

    def _take_replies(self, watch: JogWatch, replies: list[grbl.Message], status: grbl.Status | None) -> None:
        """The jog's replies read among the reports: an ``ok`` is noted; an ``error:N`` resends or raises."""
        for reply in replies:
            if isinstance(reply, grbl.ErrorReply):
                if not watch.on_error(None if status is None else status.z_mm * 1000.0):
                    grbl.raise_for(reply, watch.line)
                log.warning("stepper: error:%d to %r; sending the line again", reply.code, watch.line)
                watch.resent(after_error=True)
                self.link_stats.count()
                self._send_line(watch.line)
                return
            watch.replied = True

    def _restart(self, watch: JogWatch, rule: guard.RunawayGuard, rest: grbl.Status,
                 finish_feed_mm_min: float) -> grbl.Status | None:
        """Go on from ``rest`` after a jog cancelled on a wrong report; return it if nothing was sent."""
        if watch.resends >= self.retries:
            raise DeviceError(grbl.DEVICE, "?", "report", f"status reports put the stage outside its move from "
                              f"{rule.start_um:.3f} to {rule.target_um:.3f} um {watch.resends + 1} times while it "
                              f"was inside it (a serial line corrupting the replies?); stopped at "
                              f"{rest.z_mm * 1000.0:.3f} um", f"<{rest.state}|...>")
        rest_um = rest.z_mm * 1000.0
        if abs(rest_um - rule.target_um) <= self._tolerance_um():
            watch.restart(None, rest_um, self.clock.monotonic())  # at the target already: the end-of-move sync
            return rest
        line = grbl.jog_z_absolute_command(round(rule.target_um) / 1000.0, finish_feed_mm_min,
                                           machine=rest.frame == "MPos")
        watch.restart(line, rest_um, self.clock.monotonic())
        self._send_line(line)
        return None

    def _on_report(self, watch: JogWatch, rule: guard.RunawayGuard, status: grbl.Status) -> grbl.Status | None:
        """A report during the jog; return the final status when the move is over."""
        watch.on_report(status, self.clock.monotonic())
        if status.state in MOVING_STATES:
            return None
        if status.state != "Idle":
            raise DeviceError(grbl.DEVICE, "?", status.state, f"stage went to {status.state} during a move",
                              f"<{status.state}|...>")
        action = watch.on_idle(status.z_mm * 1000.0)
        if action is IdleAction.RESEND_IF_DWELL and self._dwell_accepted():
            log.warning("stepper: %r accepted but the stage did not move; sending it again", watch.line)
        elif action is IdleAction.RESEND:
            log.warning("stepper: no reply to %r and the stage did not move; sending it again", watch.line)
        elif action is IdleAction.FINISH and self._dwell_accepted():  # (a lost ok is harmless: the position says)
            final = self._agreed_status()
            if rule.inside(final.z_mm * 1000.0):
                return final
            self._cancel_and_judge(rule, final)  # (two agreeing reports, contradicted at rest: polled again)
            return None
        else:
            return None
        watch.resent()
        self.link_stats.count()
        self._send_line(watch.line)
        return None

    def _check_overdue(self, watch: JogWatch) -> None:
        """Cancel the jog and raise if the move has run out of time (``JogWatch.overdue``)."""
        now = self.clock.monotonic()
        if not watch.overdue(now):
            return
        self.channel.send_bytes(grbl.JOG_CANCEL)
        last = watch.last_status
        if last is not None and last.state in MOVING_STATES:
            raise DeviceError(grbl.DEVICE, "$J", "stall", f"controller still reports {last.state} at "
                              f"{last.z_mm * 1000.0:.3f} um (commanded {watch.target_um:.3f} um) but the stage has "
                              f"not moved for {now - watch.last_progress_s:.1f} s: it stopped stepping; jog "
                              "cancelled (0x85)", f"<{last.state}|...>")
        raise DeviceTimeout(grbl.DEVICE, "the end of a move", round(watch.soft_timeout_s, 3))

    def _poll(self, timeout_s: float) -> tuple[grbl.Status | None, list[grbl.Message]]:
        """Send ``?`` once; return its report (None if garbled or lost) and the replies read meanwhile.

        An ``ALARM:N`` raises ``DeviceAlarm``.  Never retried here: the caller polls again soon.
        """
        self.channel.send_bytes(self.session.realtime(grbl.STATUS_QUERY))
        sent_s = self.clock.monotonic()
        others: list[grbl.Message] = []
        try:
            while True:
                event = self._receive(max(timeout_s, 0.05), "stepper status '?'")
                if isinstance(event, Reported):
                    self.last_z_um = event.status.z_mm * 1000.0
                    self._poll_times_s.append(self.clock.monotonic() - sent_s)  # the guard's report latency
                    return event.status, others
                if isinstance(event, Answered):
                    others.append(event.reply)
                else:
                    self._check_push(event.message, "$J")
        except (ProtocolError, DeviceTimeout) as exc:
            log.debug("stepper: status poll lost (%s)", exc)
            return None, others

    def _receive(self, timeout_s: float, waiting_for: str) -> Answered | Reported | Pushed:
        """Read one line into the session; an unreadable one raises its ``ProtocolError``."""
        event = self.session.receive_line(self.channel.read_line(timeout_s, waiting_for=waiting_for))
        if isinstance(event, Unreadable):
            raise event.error
        return event

    def _cancel_and_judge(self, rule: guard.RunawayGuard, status: grbl.Status) -> tuple[guard.Verdict, grbl.Status]:
        """Cancel the jog (0x85) on ``status``, outside the move; wait (bounded) for rest and judge it.

        At rest outside the move (the whole span, for a leg), it ran away: ``RunawayError``.  Past
        a fast leg's end but inside its span, or inside the move (the report was not where the
        stage was, or it was stopped in time), the verdict and the status at rest are returned.
        """
        self.channel.send_bytes(self.session.realtime(grbl.JOG_CANCEL))
        rest, last = self._rest_status()
        judgement = rule.judge(_um(rest), _um(last), status.z_mm * 1000.0)
        if judgement.verdict is guard.Verdict.RUNAWAY or rest is None:
            raise RunawayError(f"stepper: stage {judgement.what}; jog cancelled (0x85), stopped at "
                               f"{judgement.where_um:.3f} um (a corrupted jog line?)")
        if judgement.verdict is guard.Verdict.REPORT_WAS_WRONG:
            start_um, target_um = rule.span_um or (rule.start_um, rule.target_um)
            log.warning("stepper: a report put the stage at %.3f um, outside its move from %.3f to %.3f um; jog "
                        "cancelled, but the stage is at rest at %.3f um, inside it (the report was corrupted); "
                        "finishing the move", status.z_mm * 1000.0, start_um, target_um, rest.z_mm * 1000.0)
            self.link_stats.count()
        elif judgement.verdict is guard.Verdict.STOPPED_IN_TIME:
            log.warning("stepper: the stage went the wrong way (a corrupted jog line?) and was stopped at %.3f um, "
                        "within %.1f um of its start; finishing the move", rest.z_mm * 1000.0, rule.slack_um)
            self.link_stats.count()
        return judgement.verdict, rest

    def _rest_status(self) -> tuple[grbl.Status | None, grbl.Status | None]:
        """After a jog cancel, wait for two consecutive reports of the stage at rest that agree.

        The wait follows the controller's own pace: 2 s after the last report that showed the
        stage still moving (a board stops within 0.1 s; a firmware build on a loaded PC, slower),
        and 60 s at most.  Returns that status (None if there was none in time) and the last report read.
        """
        deadline, hard_deadline = self.clock.monotonic() + 2.0, self.clock.monotonic() + 60.0
        previous: grbl.Status | None = None
        last: grbl.Status | None = None
        while self.clock.monotonic() < min(deadline, hard_deadline):
            status, _ = self._poll(0.05)
            if status is not None:
                if status.state in MOVING_STATES and (last is None or abs(status.z_mm - last.z_mm) > 0):
                    deadline = self.clock.monotonic() + 2.0  # still stopping: wait on
                last = status
                if status.state not in MOVING_STATES:
                    if (previous is not None and previous.state == status.state
                            and abs(previous.z_mm - status.z_mm) < 0.5 * grbl.RESOLUTION_MM):
                        return status, last
                    previous = status
            self.clock.sleep(0.01)
        return None, last

    def _dwell_accepted(self) -> bool:
        try:
            self._query(grbl.DWELL_SYNC)
            return True
        except DeviceError as exc:
            if exc.code == "9":  # still in Jog state: GRBL locks G-code out until the jog ends
                return False
            raise

    def _move_time_s(self, distance_um: float, feed_mm_min: float | None = None) -> float:
        feed_mm_s = (feed_mm_min or self.config.speed_mm_min) / 60.0
        return distance_um / 1000.0 / feed_mm_s + feed_mm_s / self.config.accel_mm_s2

    @property
    def runaway_tolerance_um(self) -> float:
        """How far past its target (or back past its start) the stage may be seen before a jog is cancelled.

        Half a micrometre beyond the larger of one motor step and GRBL's 1 um print resolution:
        a move that goes where it was told is never seen further off than that.
        """
        if self._runaway_tolerance_um is not None:
            return self._runaway_tolerance_um
        return max(1.0, self.config.step_um) + 0.5

    def _tolerance_um(self) -> float:
        # One motor step plus GRBL's 1 um print resolution.
        return self.config.step_um + 1.0


@dataclass(frozen=True)
class _Anchor:
    """A report of a jog in motion: the room it left in the move (``RunawayGuard.room_um``), when its poll went."""

    rule: guard.RunawayGuard
    room_um: float
    sent_s: float


def _um(status: grbl.Status | None) -> float | None:
    return None if status is None else status.z_mm * 1000.0
