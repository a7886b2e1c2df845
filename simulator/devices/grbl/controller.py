"""GRBL 1.1h stepper controller lowering the bottom plate, simulated.

Behaviour follows the GRBL 1.1h firmware (gnea/grbl: protocol.c, system.c, gcode.c, jog.c,
limits.c, report.c) and was checked case by case against the firmware itself, compiled for
a PC (docs/protocols/simulator-vs-firmware.md has the table; docs/protocols/grbl.md the subset the
drivers use):

* Opening the port resets the Arduino (DTR): ``\\r\\nGrbl 1.1h ['$' for help]``; with homing
  enabled ($22=1, the default here) it boots locked: ``[MSG:'$H'|'$X' to unlock]``. Machine
  position restarts at 0 wherever the stage is. Otherwise the stored startup lines run
  (``$N0=...``, answered ``>line:ok``).
* Every line gets ``ok`` or ``error:N``; CR and LF each end a line, so CR LF yields an extra
  ``ok`` for the empty line (send ``\\n`` only).
* Positions are GRBL's: the parser adds single-precision floats (:mod:`simulator.devices.grbl.floats`),
  the stage moves in whole steps. Relative jogs that sum to zero can end a few 1e-8 mm above
  0, and with soft limits on, the jog that would get there is refused (``error:15``).
* ``$J=G91 G21 Z-0.030 F6`` -> ``ok`` when queued (not finished); state Jog, then Idle, one
  step period after the last step (a poll in between sees ``Jog`` at the target). Jog targets
  beyond the travel -> ``error:15``. G-code while jogging or in alarm -> ``error:9``.
* ``G4 P<s>`` waits until all queued motion has finished, then dwells in 50 ms steps
  (``ceil(20 P)`` of them) and answers ``ok``.
* ``G0``/``G1`` beyond the travel (soft limits on, also in check mode) -> ``ALARM:2``: a
  critical alarm. So is a hard limit (``ALARM:1``, effect ``limit_alarm``). The firmware then
  prints ``[MSG:Reset to continue]`` 0.5 s later and answers *nothing* -- not even ``?`` --
  until a soft reset (0x18); the pending line's ``ok`` comes after the reset, before the banner.
* Real-time bytes, never queued: ``?`` status, ``!`` feed hold (cancels a jog), ``~`` resume,
  ``0x85`` jog cancel, ``0x18`` soft reset (``ALARM:3`` if it interrupts motion, then the
  banner 0.5 s later: bytes sent in between are lost). Other bytes >= 0x80 are dropped.
* ``$$ $G $# $I $N $Nx=line $x=val $X $H $C $SLP $RST=$|#|*``, ``$`` help; the state rules of
  system.c (``error:8`` where not Idle/Alarm). ``$RST`` restores the scene's settings (the
  rig's "compiled-in" defaults). Homing cycles Z only and leaves MPos Z at -pull-off.
* A zero acceleration ($120..$122=0) hangs the real firmware at the next move (it answers
  nothing, not even a reset, until power-cycled); so does the simulated one, until the port is
  reopened.

Status reports: ``<Idle|MPos:0.000,0.000,-0.030|FS:0,0>``, with ``|WCO:...`` and ``|Ov:...``
every tenth report (every 30th/20th while busy), as GRBL's report counters do. The firmware
also prints ``Pn:`` for triggered pins; the simulated rig has none triggered.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ...world import StageMove
from ...world.clock import Timer
from ..base import Device, RigContext, corrupt
from . import parser as gc
from .floats import f32, lround_i32, read_float, steps_to_mm, trunc_u8
from .motion import Profile
from .planner import block_delta_mm, block_profile, target_steps
from .settings import ORDER, default_settings, format_setting, store_setting
from .units import coordinate_text, position_text, rate_text

WELCOME = "Grbl 1.1h ['$' for help]"
BUILD_INFO = ("[VER:1.1h.20190830:]", "[OPT:V,15,128]")
PLANNER_BLOCKS = 15
STARTUP_LINES = 2
DWELL_STEP_S = 0.05  # nuts_bolts.c delay_sec: dwells in 50 ms steps
ALARM_MESSAGE_DELAY_S = 0.5  # report.c: delay_ms(500) after every ALARM line
STATUS_SETTING_DISABLED = 5
STATUS_IDLE_ERROR = 8
STATUS_GC_LOCK = 9
STATUS_OVERFLOW = 11
STATUS_TRAVEL_EXCEEDED = 15
MOVING = ("Run", "Jog", "Home")
# stepper.c: a ring of SEGMENT_BUFFER_SIZE (6) step segments, 5 of them filled, each of
# DT_SEGMENT = 1 / ACCELERATION_TICKS_PER_SECOND (100) s: what is prepared runs 50 ms ahead of
# a hold or a jog cancel (at the lowering feed of 6 mm/min, 5 um before the deceleration)
SEGMENT_LEAD_S = 5 * 0.01
# config.h CMD_*_OVR_*: (override, change); coarse steps of 10 %, fine of 1 %, rapid 100/50/25 %
OVERRIDES = {0x90: ("feed", "reset"), 0x91: ("feed", "10"), 0x92: ("feed", "-10"), 0x93: ("feed", "1"),
             0x94: ("feed", "-1"), 0x95: ("rapid", "reset"), 0x96: ("rapid", "50"), 0x97: ("rapid", "25"),
             0x99: ("spindle", "reset"), 0x9A: ("spindle", "10"), 0x9B: ("spindle", "-10"), 0x9C: ("spindle", "1"),
             0x9D: ("spindle", "-1")}


@dataclass
class _Plan:
    """A queued motion block: target in steps and in mm (float32), how fast, jog or G-code."""

    target_steps: tuple[int, ...]  # X, Y, Z
    feed_mm_min: float
    jog: bool
    rapid: bool = False


@dataclass
class _Active:
    """The block being executed."""

    plan: _Plan
    start_steps: tuple[int, ...]  # X, Y, Z
    profile: Profile
    t0_s: float
    timer: Timer
    move: StageMove | None
    stop_s: float | None = None  # set when decelerating to a stop (hold / jog cancel)
    stop_mm: float = 0.0
    trip: Timer | None = None  # a pending spurious limit-switch trip (effect limit_alarm)


class StepperDevice(Device):
    """GRBL 1.1h controller (see the module docstring)."""

    name = "stepper"

    def __init__(self, ctx: RigContext) -> None:
        super().__init__(ctx)
        self.spec = ctx.scene.stepper
        self.baudrate = self.spec.baudrate
        self._defaults = default_settings(self.spec, hard_limits=ctx.scene.effect("limit_alarm") is not None)
        self.settings = dict(self._defaults)
        self.startup_lines = [""] * STARTUP_LINES  # kept across resets, like the EEPROM
        self._boot = ctx.scene.effect("boot_delay")
        self._limit = ctx.scene.effect("limit_alarm")
        self._deaf_until_s = -1.0
        self._raw = bytearray()
        self._lines: deque[tuple[bytes, str | None]] = deque()  # (line, startup-line text or None)
        self._planner: deque[_Plan] = deque()
        self._active: _Active | None = None
        self._waiting: str | None = None  # 'dwell', 'full', 'home', 'stop': the current line waits
        self._current: str | None = None  # startup-line text of the waiting line, if it is one
        self._timers: list[Timer] = []
        self._stop_started = 0.0
        self._dwell_s = 0.0
        self._tail: Timer | None = None
        self.wedged = False
        self._power_up()

    # -- power, reset -------------------------------------------------------------------------
    def _power_up(self) -> None:
        self.steps = [0, 0, 0]
        self.state = "Alarm" if self.settings[22] else "Idle"
        self.wedged = False
        self._reset_runtime()

    def _reset_runtime(self) -> None:
        self.critical = False
        self._line_pending = False
        self.hold_done = False
        self._jog_cancelled = False
        self._soft_limit_stop = False
        self._planner.clear()
        self._lines.clear()
        self._raw.clear()
        self._waiting = None
        self._current = None
        for timer in self._timers:
            timer.cancel()
        self._timers = []
        if self._tail is not None:
            self._tail.cancel()
            self._tail = None
        self._wco_count = self._ovr_count = 0
        self._ovr = {"feed": 100, "rapid": 100, "spindle": 100}  # a reset restores the defaults
        self._modal = {"distance": 90, "units": 21, "motion": 0, "coord": 54, "plane": 17}
        self._feed_mm_min = 0.0
        self._sync_gc_position()

    def _sync_gc_position(self) -> None:
        """gc_sync_position: the parser position becomes the machine position (float32)."""
        self.gc_pos = [steps_to_mm(s, self._spm(i)) for i, s in enumerate(self.steps)]
        self._plan_steps = tuple(self.steps)

    def _spm(self, axis: int) -> float:
        return self.settings[100 + axis]

    def _steps_per_mm(self) -> list[float]:
        return [self.settings[100 + i] for i in range(3)]

    @property
    def pos_mm(self) -> list[float]:
        """Machine position in mm (steps / steps-per-mm; NaN where $10x is 0)."""
        return [steps_to_mm(s, self._spm(i)) for i, s in enumerate(self.steps)]

    def dtr_reset(self) -> None:
        """Opening the port power-cycles the Arduino: position lost, banner after the boot."""
        self._halt_motion()
        self.link.flush_pending()
        self._power_up()
        boot_s = self._boot.stepper_s if self._boot is not None else 0.0
        self._deaf_until_s = self.clock.now_s + boot_s
        self._banner(boot_s)

    def _banner(self, delay_s: float) -> None:
        self.emit("", delay_s)
        self.emit(WELCOME, delay_s)
        if self.state in ("Alarm", "Sleep"):
            self.state = "Alarm"
            self.emit("[MSG:'$H'|'$X' to unlock]", delay_s)
        else:
            self.state = "Idle"
            for text in self.startup_lines:
                if text:
                    self._lines.append((text.encode("ascii"), text))

    def _soft_reset(self) -> None:
        """0x18: stop, ALARM:3 if moving; the waiting line's ok, then the banner."""
        moving = self.state in MOVING or self._active is not None or self._tail is not None
        alarm = 6 if self.state == "Home" else 3
        pending = self._waiting is not None or (self.critical and self._line_pending)
        self._halt_motion()
        self._reset_runtime()
        delay = self.spec.latency_s
        if moving:
            self.emit(f"ALARM:{alarm}", delay)
            self.state = "Alarm"
            delay += ALARM_MESSAGE_DELAY_S
            self._deaf_until_s = self.clock.now_s + delay
        elif self.state == "Check":
            self.state = "Idle"
        if pending:
            self.emit("ok", delay)
        self._banner(delay)
        self._later(delay, self._run_lines)

    # -- input -------------------------------------------------------------------------------
    def receive(self, data: bytes, errors: tuple[int, ...] = ()) -> None:
        """Real-time bytes act at once; other bytes build lines, run one at a time."""
        if self.clock.now_s < self._deaf_until_s or self.wedged:
            return  # booting, or in the firmware's 0.5 s pause after an ALARM line: bytes are lost
        for b in corrupt(data, errors):
            if b == 0x18:
                self._soft_reset()
                if self.clock.now_s < self._deaf_until_s:
                    return
            elif self.critical:
                continue  # locked after a limit alarm: nothing but a reset is heard, not even ?
            elif b == 0x3F:
                self._report_status()
            elif b == 0x21:
                self._feed_hold()
            elif b == 0x7E:
                self._cycle_start()
            elif b == 0x85:
                self._jog_cancel()
            elif b in OVERRIDES:
                self._override(b)
            elif b >= 0x80:
                continue  # other extended real-time commands (spindle stop, coolant): not simulated
            elif self.state == "Sleep":
                continue  # asleep: lines are not read (a reset clears them)
            elif b in (0x0A, 0x0D):
                self._lines.append((bytes(self._raw), None))
                self._raw.clear()
            else:
                self._raw.append(b)
        self._run_lines()

    def _run_lines(self) -> None:
        # protocol.c: once a feed hold is complete (Hold:0), and while a jog cancel decelerates, the main
        # loop sits in protocol_exec_rt_suspend and reads no line until '~' (or the stop); while a hold
        # still decelerates (Hold:1) lines are answered ('$$' and '$J=' with error:8)
        while self._lines and self._waiting is None and not self.critical and not self.wedged \
                and self.state != "Sleep" and not (self.state == "Hold" and self.hold_done) \
                and not self._jog_cancelled:
            raw, startup = self._lines.popleft()
            self._current = startup
            status = self._execute(raw)
            if self._waiting == "full":
                self._lines.appendleft((raw, startup))  # planner full: retried when a block finishes
                return
            if status is not None:
                self._status(status)

    def _status(self, status: int) -> None:
        text = "ok" if status == 0 else f"error:{status}"
        if self._current is not None:
            text = f">{self._current}:{text}"
        self._current = None
        self.emit(text, self.spec.latency_s)

    def _execute(self, raw: bytes) -> int | None:
        """Run one line; return its status, or None when the reply comes later (or never)."""
        line, overflow = gc.preparse(raw)
        if overflow:
            return STATUS_OVERFLOW
        if not line:
            return 0
        if line[0] == "$":
            return self._system(line)
        if self.state in ("Alarm", "Jog"):
            return STATUS_GC_LOCK
        return self._gcode(line)

    # -- $ commands (system.c) -----------------------------------------------------------------------
    def _system(self, line: str) -> int | None:
        key = line[1:2]
        if key == "":
            self._reply("[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]")
            return 0
        if key == "J":
            if self.state not in ("Idle", "Jog"):
                return STATUS_IDLE_ERROR
            return self._jog(line[3:]) if line[2:3] == "=" else gc.INVALID_STATEMENT
        if key in "$GCX":
            if len(line) != 2:
                return gc.INVALID_STATEMENT
            return {"$": self._list_settings, "G": self._parser_state, "C": self._check_mode,
                    "X": self._unlock}[key]()
        if self.state not in ("Idle", "Alarm"):
            return STATUS_IDLE_ERROR
        if key == "#":
            return self._offsets() if len(line) == 2 else gc.INVALID_STATEMENT
        if key == "H":
            return self._home() if len(line) == 2 else gc.INVALID_STATEMENT
        if key == "S":
            return self._sleep() if line == "$SLP" else gc.INVALID_STATEMENT
        if key == "I":
            return self._build_info() if len(line) == 2 else gc.INVALID_STATEMENT
        if key == "R":
            return self._restore(line)
        if key == "N" and len(line) == 2:
            for i, text in enumerate(self.startup_lines):
                self._reply(f"$N{i}={text}")
            return 0
        return self._store(line, startup=key == "N")

    def _list_settings(self) -> int:
        if self.state in ("Run", "Hold"):
            return STATUS_IDLE_ERROR
        for number in ORDER:
            self._reply(format_setting(number, self.settings[number]))
        return 0

    def _parser_state(self) -> int:
        m = self._modal
        motion = "G80" if m["motion"] == gc.MOTION_NONE else f"G{m['motion']}"
        self._reply(f"[GC:{motion} G{m['coord']} G{m['plane']} G{m['units']} G{m['distance']} G94 M5 M9 T0 "
                    f"F{rate_text(self._feed_mm_min, self._inches)} S0]")
        return 0

    def _check_mode(self) -> int | None:
        if self.state == "Check":
            self._reply("[MSG:Disabled]")
            self._status(0)
            self._soft_reset()
            return None
        if self.state != "Idle":
            return STATUS_IDLE_ERROR
        self.state = "Check"
        self._reply("[MSG:Enabled]")
        return 0

    def _unlock(self) -> int:
        if self.state == "Alarm":
            self._reply("[MSG:Caution: Unlocked]")
            self.state = "Idle"
        return 0

    @property
    def _inches(self) -> bool:
        """$13=1: positions and rates are reported in inches (print.c printFloat_CoordValue/RateValue)."""
        return bool(self.settings[13])

    def _coordinates(self, values: list[float]) -> str:
        return ",".join(coordinate_text(v, self._inches) for v in values)

    def _offsets(self) -> int:
        zero = self._coordinates([0.0, 0.0, 0.0])
        for name in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"):
            self._reply(f"[{name}:{zero}]")
        self._reply(f"[TLO:{coordinate_text(0.0, self._inches)}]")
        self._reply(f"[PRB:{zero}:0]")
        return 0

    def _build_info(self) -> int:
        for text in BUILD_INFO:
            self._reply(text)
        return 0

    def _sleep(self) -> int | None:
        self._status(0)
        self._reply("[MSG:Sleeping]")
        self.state = "Sleep"
        self._lines.clear()
        return None

    def _restore(self, line: str) -> int | None:
        if len(line) != 6 or line[2:5] != "ST=" or line[5] not in "$#*":
            return gc.INVALID_STATEMENT
        if line[5] in "$*":
            self.settings = dict(self._defaults)
        if line[5] == "*":
            self.startup_lines = [""] * STARTUP_LINES
        self._reply("[MSG:Restoring defaults]")
        self._status(0)
        self._soft_reset()
        return None

    def _store(self, line: str, *, startup: bool) -> int | None:
        i = 2 if startup else 1
        if startup and self.state != "Idle":
            return STATUS_IDLE_ERROR
        number, i = read_float(line, i)
        if number is None:
            return gc.BAD_NUMBER_FORMAT
        if line[i:i + 1] != "=":
            return gc.INVALID_STATEMENT
        rest = line[i + 1:]
        if startup:
            index = trunc_u8(number)
            status = self._gcode(rest) if rest else 0  # the firmware runs the block to check it
            if status:
                return status
            if index < STARTUP_LINES:
                self.startup_lines[index] = rest
            return status
        value, j = read_float(rest, 0)
        if value is None:
            return gc.BAD_NUMBER_FORMAT
        if j != len(rest) or number > 255:
            return gc.INVALID_STATEMENT
        return store_setting(self.settings, trunc_u8(number), value)

    # -- homing ----------------------------------------------------------------------------------
    def _home(self) -> int | None:
        if not self.settings[22]:
            return STATUS_SETTING_DISABLED
        seek, feed = self.settings[25] / 60.0, self.settings[24] / 60.0
        pulloff = self.settings[27]
        z = self.world.stage_z_mm
        if seek <= 0.0 or feed <= 0.0:
            return STATUS_SETTING_DISABLED
        duration = (abs(z) + 2.0 * pulloff) / seek + pulloff / feed + 3 * self.settings[26] / 1000.0
        self.state = "Home"
        self._waiting = "home"
        self.world.start_move(-pulloff - z, duration, may_stall=False)
        self._later(duration, self._homed)
        return None

    def _homed(self) -> None:
        self.steps[2] = lround_i32(f32(-self.settings[27] * self._spm(2)))
        self._sync_gc_position()
        self.state = "Idle"
        self._waiting = None
        self._status(0)
        self._run_lines()

    # -- jogging and G-code --------------------------------------------------------------------------
    def _jog(self, text: str) -> int | None:
        status, block = gc.parse_block(text)
        if block is None:
            return status
        status = gc.check_jog(block, self._modal["motion"])
        if status:
            return status
        inches = block.g.get("units", self._modal["units"]) == 20
        target = self._target(block, block.g.get("distance", self._modal["distance"]), inches,
                              block.g.get("non_modal") == 53, jog=True)
        if self.settings[20] and self._exceeds_travel(target):
            return STATUS_TRAVEL_EXCEEDED
        queued = self._queue(target, gc.to_mm(block.words["F"], inches), jog=True)
        if queued == 0:
            self.gc_pos = list(target)
        return queued

    def _gcode(self, text: str) -> int | None:
        status, block = gc.parse_block(text)
        if block is None:
            return status
        inches = block.g.get("units", self._modal["units"]) == 20
        feed = gc.to_mm(block.words["F"], inches) if "F" in block.words else self._feed_mm_min
        status = gc.check_gcode(block, self._modal["motion"], feed)
        if status:
            return status
        for group in ("distance", "units", "motion", "coord", "plane"):
            if group in block.g:
                self._modal[group] = block.g[group]
        self._feed_mm_min = feed
        if block.g.get("non_modal") == 4:
            if self.state == "Check":
                return 0
            self._waiting = "dwell"
            p = block.words["P"]
            self._dwell_s = math.ceil(f32(20.0 * p)) * DWELL_STEP_S if math.isfinite(p) else 0.0
            self._maybe_finish_dwell()
            return None
        if not block.axes() or self._modal["motion"] == gc.MOTION_NONE:
            return 0
        target = self._target(block, self._modal["distance"], inches, block.g.get("non_modal") == 53, jog=False)
        if self.settings[20] and self._exceeds_travel(target):
            self._soft_limit_alarm()
            return None
        self.gc_pos = list(target)
        if self.state == "Check":
            return 0
        rate = self.settings[110 + 2] if self._modal["motion"] == 0 else feed
        return self._queue(target, rate, jog=False, rapid=self._modal["motion"] == 0)

    def _target(self, block: gc.Block, distance: int, inches: bool, machine: bool, *, jog: bool) -> list[float]:
        """Target in machine mm, float32, as gc_execute_line computes it (no work offsets)."""
        if jog and not block.axes():
            return [0.0, 0.0, 0.0]  # the firmware's zeroed block: a jog without axis words goes to 0
        target = list(self.gc_pos)
        for i, axis in enumerate(gc.AXES):
            if axis in block.words:
                value = gc.to_mm(block.words[axis], inches)
                target[i] = value if (distance == 90 or machine) else f32(value + self.gc_pos[i])
        return target

    def _exceeds_travel(self, target: list[float]) -> bool:
        """system_check_travel_limits: outside 0 .. -max travel (float32 compare)."""
        travels = (self.settings[130], self.settings[131], self.settings[132])
        return any(t > 0.0 or t < -travel for t, travel in zip(target, travels, strict=True))

    def _soft_limit_alarm(self) -> None:
        """G0/G1 beyond the travel: stop queued motion in a controlled way, then ALARM:2."""
        if self._active is None:
            self._critical_alarm(2, line_pending=True)
            return None
        self._planner.clear()
        self._soft_limit_stop = True
        self._waiting = "stop"
        self._decelerate()
        return None

    def _queue(self, target: list[float], feed_mm_min: float, *, jog: bool, rapid: bool = False) -> int | None:
        steps = target_steps(target, self._steps_per_mm())
        if steps == self._plan_steps:
            return 0  # an empty block: nothing moves, the state does not change
        if len(self._planner) + (self._active is not None) >= PLANNER_BLOCKS:
            self._waiting = "full"
            return None
        self._planner.append(_Plan(steps, feed_mm_min, jog, rapid))
        self._plan_steps = steps
        if self.state == "Idle":
            self.state = "Jog" if jog else "Run"
        if self.state in ("Run", "Jog"):
            self._start_next()
        return 0

    # -- motion ------------------------------------------------------------------------------------
    def _start_next(self) -> None:
        if self._active is not None or not self._planner:
            return
        if self._tail is not None:
            self._tail.cancel()
            self._tail = None
        plan = self._planner.popleft()
        start = tuple(self.steps)
        delta_mm = block_delta_mm(start, plan.target_steps, self._steps_per_mm())
        # planner.c: overrides scale the nominal speed of G0 (rapid) and G1 (feed) blocks, not of jogs
        scale = 1.0 if plan.jog else 0.01 * self._ovr["rapid" if plan.rapid else "feed"]
        prof = block_profile(delta_mm, plan.feed_mm_min * scale, [self.settings[110 + i] for i in range(3)],
                             [self.settings[120 + i] for i in range(3)])
        if prof is None:
            self._wedge()
            return
        now = self.clock.now_s
        move = self.world.start_move(delta_mm[2], prof.duration_s) if delta_mm[2] else None
        timer = self.clock.call_at(now + prof.duration_s, self._block_done)
        self._active = _Active(plan, start, prof, now, timer, move)
        if self._limit is not None:
            u, where = self.ctx.streams.generator("limit_alarm").random(2)
            if u < self._limit.probability:
                self._active.trip = self.clock.call_at(now + where * prof.duration_s, self._hard_limit)

    def _wedge(self) -> None:
        """The firmware hangs (zero acceleration): silent until power-cycled (port reopened)."""
        self._halt_motion()
        self._planner.clear()
        self.wedged = True

    def _block_done(self) -> None:
        active, self._active = self._active, None
        if active is None:  # the block was dropped (reset) in the instant its timer fired
            return
        if active.stop_s is None:
            self.steps = list(active.plan.target_steps)
        else:
            self.steps = self._steps_at(active, active.stop_s)
        if active.trip is not None:
            active.trip.cancel()
        if self._soft_limit_stop:
            self._critical_alarm(2, line_pending=True)
            return
        if self.state == "Hold":
            self.hold_done = True
            return
        if self._planner:
            self._start_next()
        else:
            # the stepper goes idle one step period after the last step: a poll in between sees
            # the old state at the target; the last step takes sqrt(2 / (steps/mm * a)) to decelerate
            spm = max(self._spm(2), 1.0)
            tail_s = math.sqrt(2.0 / (spm * active.profile.a_mm_s2)) if active.profile.a_mm_s2 > 0 else 0.0
            self._tail = self.clock.call_later(tail_s, self._cycle_stop)
        if self._waiting == "full":
            self._waiting = None
        self._run_lines()

    def _cycle_stop(self) -> None:
        """EXEC_CYCLE_STOP: the motion is over; after a jog cancel the parser takes the position."""
        self._tail = None
        if self._jog_cancelled:
            self._jog_cancelled = False
            self._planner.clear()
            self._sync_gc_position()
        if self.state in ("Run", "Jog"):
            self.state = "Idle"
        self._maybe_finish_dwell()
        self._run_lines()

    def _steps_at(self, active: _Active, t_s: float) -> list[int]:
        """Step position along the active block at time t_s (whole steps)."""
        if active.stop_s is not None and t_s >= active.stop_s:
            covered = active.stop_mm
        elif active.stop_s is not None:
            covered = self._decel_covered(active, t_s)
        else:
            covered = active.profile.at(t_s - active.t0_s)[0]
        length = active.profile.distance_mm
        share = min(max(covered / length, 0.0), 1.0) if length else 1.0
        return [s + round(share * (t - s)) for s, t in zip(active.start_steps, active.plan.target_steps, strict=True)]

    def _decel_covered(self, active: _Active, t_s: float) -> float:
        t_stop0 = self._stop_started
        if t_s <= t_stop0:  # the segments already prepared still run as planned
            return active.profile.at(t_s - active.t0_s)[0]
        s0, v0 = active.profile.at(t_stop0 - active.t0_s)
        dt = min(t_s - t_stop0, v0 / active.profile.a_mm_s2)
        return min(s0 + v0 * dt - 0.5 * active.profile.a_mm_s2 * dt * dt, active.stop_mm)

    def _decelerate(self) -> None:
        """Stop the active block at the acceleration limit (feed hold, jog cancel).

        As the firmware does: the segments already in its step buffer run as planned
        (``SEGMENT_LEAD_S``), then the stage decelerates at the block's acceleration.
        """
        active = self._active
        if active is None or active.stop_s is not None:
            return
        now = self.clock.now_s
        stop_mm, stop_rel = active.profile.stop_from(now + SEGMENT_LEAD_S - active.t0_s)
        self._stop_started = now + SEGMENT_LEAD_S
        active.stop_s, active.stop_mm = active.t0_s + stop_rel, stop_mm
        active.timer.cancel()
        if active.trip is not None:
            active.trip.cancel()
        active.timer = self.clock.call_at(active.stop_s, self._block_done)
        if active.move is not None:
            length = active.profile.distance_mm
            self.world.stop_move(active.move, stop_mm / length if length else 1.0)

    def _halt_motion(self) -> None:
        """Stop dead (reset, alarm): the stage stays where it is now."""
        if self._tail is not None:
            self._tail.cancel()
            self._tail = None
        active, self._active = self._active, None
        if active is None:
            return
        now = self.clock.now_s
        active.timer.cancel()
        if active.trip is not None:
            active.trip.cancel()
        self.steps = self._steps_at(active, now)
        if active.move is not None:
            if active.stop_s is None:
                covered = active.profile.at(now - active.t0_s)[0]
            else:
                covered = self._decel_covered(active, now)
            length = active.profile.distance_mm
            self.world.stop_move(active.move, covered / length if length else 1.0)

    def _maybe_finish_dwell(self) -> None:
        if self._waiting == "dwell" and self._active is None and not self._planner and self._tail is None:
            self._waiting = "dwelling"
            self._later(self._dwell_s, self._dwell_done)

    def _dwell_done(self) -> None:
        self._waiting = None
        self._status(0)
        self._run_lines()

    def _later(self, delay_s: float, callback) -> None:
        self._timers = [t for t in self._timers if not t.cancelled]
        self._timers.append(self.clock.call_later(delay_s, callback))

    # -- real-time commands ----------------------------------------------------------------------
    def _feed_hold(self) -> None:
        if self.state == "Jog":
            self._jog_cancel()
        elif self.state == "Run":
            self.state = "Hold"
            self.hold_done = self._active is None
            if self._active is not None:
                self._split_active_for_resume(self._active)
                self._decelerate()

    def _split_active_for_resume(self, active: _Active) -> None:
        """Keep the unfinished part of the block so that ~ can resume it."""
        plan = active.plan
        self._planner.appendleft(_Plan(plan.target_steps, plan.feed_mm_min, jog=False, rapid=plan.rapid))

    def _cycle_start(self) -> None:
        if self.state == "Hold" and self.hold_done:
            self.state = "Run"
            self.hold_done = False
            if self._planner:
                self._start_next()
            else:
                self.state = "Idle"
                self._maybe_finish_dwell()

    def _jog_cancel(self) -> None:
        if self.state != "Jog":
            return
        self._planner.clear()
        self._jog_cancelled = True
        if self._active is not None:
            self._decelerate()

    def _override(self, byte: int) -> None:
        """Feed, rapid and spindle overrides (protocol.c): a changed value is reported at the next ``?``.

        Simplification: a block already moving keeps its speed; the feed override applies to
        G1 blocks started afterwards and the rapid override to G0 (jogs ignore both, as in GRBL).
        """
        kind, change = OVERRIDES[byte]
        now = self._ovr[kind]
        if change == "reset":
            new = 100
        elif kind == "rapid":
            new = int(change)
        else:
            new = min(max(now + int(change), 10), 200)  # MIN/MAX_*_OVERRIDE
        if new != now:
            self._ovr[kind] = new
            self._ovr_count = 0  # sys.report_ovr_counter = 0: report the change immediately

    def _hard_limit(self) -> None:
        self._critical_alarm(1, line_pending=self._waiting is not None)

    def _critical_alarm(self, code: int, *, line_pending: bool = True) -> None:
        """Hard limit (1) or soft limit (2): stop dead, lock until reset, answer nothing."""
        self._halt_motion()
        self._reset_runtime()
        self.state = "Alarm"
        self.critical = True
        self._line_pending = line_pending
        self.emit(f"ALARM:{code}", self.spec.latency_s)
        self.emit("[MSG:Reset to continue]", self.spec.latency_s + ALARM_MESSAGE_DELAY_S)

    # -- status report ------------------------------------------------------------------------------
    def _report_status(self) -> None:
        self._reply(self.status_report())

    def status_report(self) -> str:
        """Return the status line GRBL would print now (advances the WCO/Ov counters)."""
        active = self._active
        now = self.clock.now_s
        steps = self._steps_at(active, now) if active is not None else self.steps
        busy = self.state in ("Run", "Jog", "Hold", "Home")
        state = self.state
        if state == "Hold":
            state = "Hold:0" if self.hold_done else "Hold:1"
        spm = (self.settings[100], self.settings[101], self.settings[102])
        mask = int(self.settings[10])  # $10 is a bit mask, stored with the other settings as a float
        fields = [state, f"{'MPos' if mask & 1 else 'WPos'}:" + position_text(tuple(steps), spm, self._inches)]
        if mask & 2:
            queued = len(self._planner) + (active is not None)
            fields.append(f"Bf:{PLANNER_BLOCKS - queued},128")
        fields.append(f"FS:{rate_text(self._feed_now(active, now), self._inches)},0")
        fields += self._intermittent(busy)
        return "<" + "|".join(fields) + ">"

    def _feed_now(self, active: _Active | None, now: float) -> float:
        """The ``FS`` feed: st_get_realtime_rate is the speed of the step segment being *prepared*.

        The preparation runs ``SEGMENT_LEAD_S`` ahead of the steps: the report shows the speed
        the stage will have then (after a jog cancel, 0 while the stage still moves).
        """
        if active is None:
            return 0.0
        ahead = now + SEGMENT_LEAD_S
        if active.stop_s is not None:
            if ahead >= active.stop_s:
                return 0.0
            if ahead <= self._stop_started:
                return active.profile.at(ahead - active.t0_s)[1] * 60.0
            v0 = active.profile.at(self._stop_started - active.t0_s)[1]
            return max(v0 - active.profile.a_mm_s2 * (ahead - self._stop_started), 0.0) * 60.0
        return active.profile.at(ahead - active.t0_s)[1] * 60.0

    def _intermittent(self, busy: bool) -> list[str]:
        """WCO and Ov fields, refreshed as GRBL 1.1h's report counters do."""
        extra = []
        if self._wco_count > 0:
            self._wco_count -= 1
        else:
            self._wco_count = (30 if busy else 10) - 1
            if self._ovr_count == 0:
                self._ovr_count = 1
            extra.append("WCO:" + self._coordinates([0.0, 0.0, 0.0]))
        if self._ovr_count > 0:
            self._ovr_count -= 1
        else:
            self._ovr_count = (20 if busy else 10) - 1
            extra.append(f"Ov:{self._ovr['feed']},{self._ovr['rapid']},{self._ovr['spindle']}")
        return extra

    def _reply(self, text: str) -> None:
        self.emit(text, self.spec.latency_s)
