"""Mettler Toledo MT-SICS balance (level 0 and the level-1 tare commands), simulated.

Formats follow the MT-SICS reference manual as summarised in docs/protocols/mt-sics.md:
commands in upper case, CR LF (CR or LF alone accepted) on input, CR LF on output, weight
values right-aligned in a 10-character field followed by one space and the unit::

    S            -> S S     50.123 g      (stable; waits for stability, else S I)
    SI           -> S S ... / S D ...     (now, stable or dynamic; ID is S, not SI)
    SIR          -> a stream of S S/S D lines at the update rate, until the next command
    Z / ZI       -> Z A | Z I | Z + | Z -   /   ZI S | ZI D | ZI +|-
    T / TI       -> T S <tare> g | T I | T + | T -   /   TI S|D <tare> g
    TA [v g]     -> TA A <tare> g | TA L        TAC -> TAC A
    @            -> I4 A "<serial>"  (cancels everything, clears tare, keeps the zero)
    I0..I4       -> identification;  unknown -> ES;  bad parameter -> EL;  framing error -> ET
    I5           -> I5 A "<software identification number>"
    I10 ["id"]   -> I10 A "<balance ID>" (query) | I10 A (set, at most 20 characters, else I10 L)
    I11          -> I11 A "<balance type>"          (the model without its line name: "XS603S")
    I14 <n>      -> I14 A <n> 1 "<text>": 0 configuration, 1 description, 2 software identification,
                    3 software version, 4 serial number, 5 type definition number; else I14 L
    I15          -> I15 A <minutes since power-on>

The balance reads its load cell ``update_rate_hz`` times a second; reading number k (at
t = k / rate) is the plate load from the world plus the balance's own effects (drift, noise).
It is *stable* when the last ``stability_window_s`` of readings span at most
``stability_band_g``. Commands are executed one at a time, in order; S, Z and T wait for
stability (up to ``stability_timeout_s``) and hold back later commands, except ``@``.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Callable

from ..world.clock import Timer
from .base import Device, LineBuffer, RigContext

LEVEL0 = ("@", "I0", "I1", "I2", "I3", "I4", "S", "SI", "SIR", "Z", "ZI")
LEVEL1 = ("T", "TA", "TAC", "TI")
LEVEL2 = ("I5", "I10", "I11", "I14", "I15")  # the identification part of level 2
SOFTWARE_VERSION = "5.02"
TYPE_DEFINITION = "10.28.0.493.142"
SOFTWARE_ID = "12121306C"
BALANCE_ID_MAX = 20
ZERO_RANGE_FRACTION = 0.02  # zero and underload limits: +-2 % of capacity around power-on zero
_READINGS_KEPT = 4096


def format_weight(value_g: float, readability_g: float) -> str:
    """Return ``value_g`` rounded to the readability, right-aligned in 10 characters.

    Sign immediately before the first digit, one leading zero before the point, no ``-0``.
    """
    decimals = _decimals(readability_g)
    text = f"{value_g:.{decimals}f}"
    if text.lstrip("-").strip("0.") == "":
        text = text.lstrip("-")
    return text.rjust(10)


@functools.lru_cache(maxsize=64)
def _decimals(readability_g: float) -> int:
    """Decimals a readability shows (0.001 g -> 3); cached, since every reading is formatted with it."""
    return max(0, round(-math.log10(readability_g)))


class BalanceDevice(Device):
    """MT-SICS balance under the bottom plate (see the module docstring)."""

    name = "balance"

    def __init__(self, ctx: RigContext) -> None:
        super().__init__(ctx)
        spec = ctx.scene.balance
        self.spec = spec
        self.baudrate = spec.baudrate
        self._dt = 1.0 / spec.update_rate_hz
        self._window = max(1, round(spec.stability_window_s * spec.update_rate_hz))
        self._zero_range_g = ZERO_RANGE_FRACTION * spec.capacity_g
        self._noise = ctx.scene.effect("reading_noise")
        self._drift = ctx.scene.effect("drift")
        self._walk: list[float] = [0.0]
        self._readings: dict[int, float] = {}
        self._stable: dict[int, bool] = {}
        self._lines = LineBuffer(cr_ends_line=True, swallow_lf_after_cr=True)
        self._queue: deque[tuple[bytes, bool]] = deque()
        self._pending: _Wait | None = None
        self._stream: Timer | None = None
        self._zero_g = 0.0
        self._tare_g = 0.0
        self.world.add_listener(self._world_changed)
        self._handlers: dict[str, Callable[[list[str]], None]] = {
            "S": self._cmd_s, "SI": self._cmd_si, "SIR": self._cmd_sir, "Z": self._cmd_z, "ZI": self._cmd_zi,
            "T": self._cmd_t, "TI": self._cmd_ti, "TA": self._cmd_ta, "TAC": self._cmd_tac,
            "I0": self._cmd_i0, "I1": self._cmd_i1, "I2": self._cmd_i2, "I3": self._cmd_i3, "I4": self._cmd_i4,
            "I5": self._cmd_i5, "I10": self._cmd_i10, "I11": self._cmd_i11, "I14": self._cmd_i14,
            "I15": self._cmd_i15,
        }
        self._balance_id = "Silo balance"

    # -- input ----------------------------------------------------------------------------
    def receive(self, data: bytes, errors: tuple[int, ...] = ()) -> None:
        """Assemble command lines; ``@`` acts at once, the rest run one at a time."""
        for line, bad, _overflow in self._lines.feed(data, errors):
            if line == b"@" and not bad:
                self._cancel_all()
                self.emit(f'I4 A "{self.spec.serial}"', self.spec.latency_s)
            else:
                self._queue.append((line, bad))
        self._pump()

    def _pump(self) -> None:
        while self._pending is None and self._queue:
            line, bad = self._queue.popleft()
            self._stop_stream()
            self._execute(line, bad)

    def _execute(self, line: bytes, bad: bool) -> None:
        if bad:
            self._reply("ET")
            return
        try:
            words = line.decode("ascii").split(" ")
        except UnicodeDecodeError:
            self._reply("ES")
            return
        handler = self._handlers.get(words[0])
        if handler is None:
            self._reply("ES")
        else:
            handler([w for w in words[1:] if w])

    def _reply(self, text: str) -> None:
        self.emit(text, self.spec.latency_s)

    def _cancel_all(self) -> None:
        self._queue.clear()
        if self._pending is not None:
            self._pending.cancel()
            self._pending = None
        self._stop_stream()
        self._tare_g = 0.0

    # -- readings ----------------------------------------------------------------------------
    def tick_now(self) -> int:
        """Number of the latest internal reading (taken at t = k / update rate)."""
        return math.floor(self.clock.now_s / self._dt + 1e-9)

    def gross_g(self, k: int) -> float:
        """Load-cell reading number ``k`` in g (before zero and tare), cached."""
        value = self._readings.get(k)
        if value is None:
            t = k * self._dt
            value = self.world.plate_load_g(t)
            if self._noise is not None:
                value += self._noise.sd_g * self.ctx.streams.normal_at("reading_noise", k if k > 0 else 0)
            if self._drift is not None:
                value += self._drift_g(t)
            if len(self._readings) >= _READINGS_KEPT:
                for old in sorted(self._readings)[: _READINGS_KEPT // 2]:
                    del self._readings[old]
            self._readings[k] = value
        return value

    def is_stable(self, k: int) -> bool:
        """True if readings k-window+1 .. k span at most the stability band (cached per reading)."""
        stable = self._stable.get(k)
        if stable is None:
            ticks = range(k - self._window + 1, k + 1)
            known = self._readings.get
            cached = [known(i) for i in ticks]  # most of the window was read for earlier readings
            values: list[float] = ([self.gross_g(i) if v is None else v for i, v in zip(ticks, cached, strict=True)]
                                   if None in cached else cached)  # type: ignore[assignment]
            stable = self._stable[k] = max(values) - min(values) <= self.spec.stability_band_g
            if len(self._stable) > _READINGS_KEPT:
                self._stable.clear()
        return stable

    def _drift_g(self, t_s: float) -> float:
        fx = self._drift
        value = fx.rate_g_per_h * t_s / 3600.0
        if fx.walk_g_per_sqrt_h > 0.0:
            # random walk sampled every 60 s, linear in between
            pos = max(t_s, 0.0) / 60.0
            j = int(pos)
            while len(self._walk) <= j + 1:
                step = self.ctx.streams.normal_at("drift", len(self._walk))
                self._walk.append(self._walk[-1] + fx.walk_g_per_sqrt_h * math.sqrt(60.0 / 3600.0) * step)
            value += self._walk[j] + (pos - j) * (self._walk[j + 1] - self._walk[j])
        return value

    def _world_changed(self, t_s: float) -> None:
        """The plate load changed course at t_s: readings from then on must be recomputed."""
        first = math.ceil(t_s / self._dt - 1e-9)
        keep_from = self.tick_now() - self._window - 2  # older readings are never asked again
        self._readings = {k: v for k, v in self._readings.items() if keep_from <= k < first}
        self._stable = {k: v for k, v in self._stable.items() if keep_from <= k < first}
        if self._pending is not None:
            self._pending.cancel()
            self._schedule_wait(self._pending, max(first, self._pending.next_tick))

    def _net(self, k: int) -> float:
        return self.gross_g(k) - self._zero_g - self._tare_g

    def _range_status(self, k: int) -> str | None:
        """'+' above capacity, '-' below the underload limit, else None."""
        gross = self.gross_g(k)
        if gross - self._zero_g > self.spec.capacity_g:
            return "+"
        if gross < -self._zero_range_g:
            return "-"
        return None

    def _weight(self, value_g: float) -> str:
        return f"{format_weight(value_g, self.spec.readability_g)} g"

    def _sample_line(self, k: int) -> str:
        status = self._range_status(k)
        if status is not None:
            return f"S {status}"
        return f"S {'S' if self.is_stable(k) else 'D'} {self._weight(self._net(k))}"

    # -- waiting for stability ------------------------------------------------------------
    def _wait_stable(self, on_stable: Callable[[int], str], on_timeout: str) -> None:
        """Reply ``on_stable(k)`` at the first stable reading, or ``on_timeout`` after the timeout."""
        now = self.clock.now_s
        # judged on readings taken from now on: the value is never older than the command
        first = math.ceil(now / self._dt - 1e-9)
        wait = _Wait(on_stable, on_timeout, first, now + self.spec.stability_timeout_s)
        self._pending = wait
        self._schedule_wait(wait, wait.next_tick)

    def _schedule_wait(self, wait: _Wait, from_tick: int) -> None:
        last = math.floor(wait.deadline_s / self._dt + 1e-9)
        for k in range(from_tick, last + 1):
            if self.is_stable(k):
                wait.next_tick = k
                at_s = max(k * self._dt, self.clock.now_s)
                wait.timer = self.clock.call_at(at_s, functools.partial(self._finish_wait, k))
                return
        wait.next_tick = last + 1
        wait.timer = self.clock.call_at(wait.deadline_s, lambda: self._finish_wait(None))

    def _finish_wait(self, k: int | None) -> None:
        wait, self._pending = self._pending, None
        if wait is None:  # cancelled in the same instant the timer fired
            return
        self._reply(wait.on_timeout if k is None else wait.on_stable(k))
        self._pump()

    # -- commands ---------------------------------------------------------------------------
    def _cmd_s(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        status = self._range_status(self.tick_now())
        if status is not None:
            return self._reply(f"S {status}")
        self._wait_stable(self._stable_weight_line, "S I")

    def _stable_weight_line(self, k: int) -> str:
        status = self._range_status(k)
        return f"S {status}" if status is not None else f"S S {self._weight(self._net(k))}"

    def _cmd_si(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        self._reply(self._sample_line(self.tick_now()))

    def _cmd_sir(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        self._stream_line(self.tick_now())

    def _stream_line(self, k: int) -> None:
        self._reply(self._sample_line(k))
        self._stream = self.clock.call_at((k + 1) * self._dt, lambda: self._stream_line(k + 1))

    def _stop_stream(self) -> None:
        if self._stream is not None:
            self._stream.cancel()
            self._stream = None

    def _cmd_z(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        self._wait_stable(lambda k: self._zero_at(k, "Z", "A"), "Z I")

    def _cmd_zi(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        k = self.tick_now()
        self._reply(self._zero_at(k, "ZI", "S" if self.is_stable(k) else "D"))

    def _zero_at(self, k: int, ident: str, ok_status: str) -> str:
        offset = self.gross_g(k)
        if offset > self._zero_range_g:
            return f"{ident} +"
        if offset < -self._zero_range_g:
            return f"{ident} -"
        self._zero_g = offset
        return f"{ident} {ok_status}"

    def _cmd_t(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        self._wait_stable(lambda k: self._tare_at(k, "T", "S"), "T I")

    def _cmd_ti(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        k = self.tick_now()
        self._reply(self._tare_at(k, "TI", "S" if self.is_stable(k) else "D"))

    def _tare_at(self, k: int, ident: str, ok_status: str) -> str:
        tare = self.gross_g(k) - self._zero_g
        if tare > self.spec.capacity_g:
            return f"{ident} +"
        if tare < 0.0:
            return f"{ident} -"
        self._tare_g = self._rounded(tare)
        return f"{ident} {ok_status} {self._weight(self._tare_g)}"

    def _cmd_ta(self, args: list[str]) -> None:
        if not args:
            return self._reply(f"TA A {self._weight(self._tare_g)}")
        try:
            value = float(args[0])
        except ValueError:
            value = math.nan
        if len(args) != 2 or args[1] != "g" or not (0.0 <= value <= self.spec.capacity_g):
            return self._reply("TA L")
        self._tare_g = self._rounded(value)
        self._reply(f"TA A {self._weight(self._tare_g)}")

    def _cmd_tac(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        self._tare_g = 0.0
        self._reply("TAC A")

    def _rounded(self, value_g: float) -> float:
        step = self.spec.readability_g
        return round(value_g / step) * step

    def _cmd_i0(self, args: list[str]) -> None:
        if args:
            return self._reply("EL")
        listing = [(0, c) for c in LEVEL0] + [(1, c) for c in LEVEL1] + [(2, c) for c in LEVEL2]
        for i, (level, command) in enumerate(listing):
            self._reply(f'I0 {"A" if i == len(listing) - 1 else "B"} {level} "{command}"')

    def _cmd_i1(self, args: list[str]) -> None:
        self._reply("EL" if args else 'I1 A "01" "2.20" "2.20" "" ""')

    def _cmd_i2(self, args: list[str]) -> None:
        capacity = format_weight(self.spec.capacity_g, self.spec.readability_g).strip()
        self._reply("EL" if args else f'I2 A "{self.spec.model_name} {capacity} g"')

    def _cmd_i3(self, args: list[str]) -> None:
        self._reply("EL" if args else f'I3 A "{SOFTWARE_VERSION} {TYPE_DEFINITION}"')

    def _cmd_i4(self, args: list[str]) -> None:
        self._reply("EL" if args else f'I4 A "{self.spec.serial}"')

    def _cmd_i5(self, args: list[str]) -> None:
        self._reply("EL" if args else f'I5 A "{SOFTWARE_ID}"')

    def _cmd_i10(self, args: list[str]) -> None:
        if not args:
            return self._reply(f'I10 A "{self._balance_id}"')
        text = " ".join(args)
        if len(text) < 2 or text[0] != '"' or text[-1] != '"' or '"' in text[1:-1]:
            return self._reply("EL")
        if len(text) - 2 > BALANCE_ID_MAX:
            return self._reply("I10 L")
        self._balance_id = text[1:-1]
        self._reply("I10 A")

    def _cmd_i11(self, args: list[str]) -> None:
        self._reply("EL" if args else f'I11 A "{self.spec.model_name.split()[0]}"')

    def _cmd_i14(self, args: list[str]) -> None:
        if len(args) != 1 or not args[0].isdigit():
            return self._reply("EL")
        texts = {0: "Balance", 1: self.spec.model_name.split()[0], 2: SOFTWARE_ID, 3: SOFTWARE_VERSION,
                 4: self.spec.serial, 5: TYPE_DEFINITION}
        number = int(args[0])
        if number not in texts:
            return self._reply("I14 L")
        self._reply(f'I14 A {number} 1 "{texts[number]}"')

    def _cmd_i15(self, args: list[str]) -> None:
        self._reply("EL" if args else f"I15 A {int(self.clock.now_s // 60)}")


class _Wait:
    """A pending S, Z or T: what to answer when stable, or at the deadline."""

    __slots__ = ("on_stable", "on_timeout", "next_tick", "deadline_s", "timer")

    def __init__(self, on_stable: Callable[[int], str], on_timeout: str, next_tick: int, deadline_s: float) -> None:
        self.on_stable = on_stable
        self.on_timeout = on_timeout
        self.next_tick = next_tick
        self.deadline_s = deadline_s
        self.timer: Timer | None = None

    def cancel(self) -> None:
        if self.timer is not None:
            self.timer.cancel()
