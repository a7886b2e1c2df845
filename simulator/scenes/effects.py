"""The effects a scene can switch on, with their parameters (all off unless a scene names them).

Each effect is a frozen dataclass of parameters; :data:`EFFECTS` maps the name used in scene
files (``[effects.packing_noise]``) to it. Effects that need randomness draw from their own
stream (:mod:`simulator.world.streams`), named after the effect, so switching one on never changes
the numbers another one draws, and an effect that is off draws nothing.

What each effect does is documented on its class and in docs/guide/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .spec import SceneError, param

DEVICES = ("balance", "stepper", "tapper")


@dataclass(frozen=True)
class PackingNoise:
    """Run-to-run dispersion of M_e from the random packing (the paper's Fig. 1 inset (a)).

    The recorded M_e deviates from the truth by ``sd(M_e) * (sqrt(w) a + sqrt(1-w) b_k)``,
    ``a`` drawn once per fill, ``b_k`` an AR(1) sequence over the tap sessions of that fill
    (correlation ``step_correlation``), ``w = fill_fraction``. ``sd`` grows with the gravity
    part of the apparent mass: ``sd = saturation_sd_g * (M_e(Q=0) / M_inf) ** exponent``.
    """

    saturation_sd_g: float = param(3.0, unit="g", low=0.0, high=50.0, doc="dispersion at M_e = M_inf")
    exponent: float = param(2.0, low=0.0, high=10.0, doc="growth of the dispersion with M_e/M_inf")
    fill_fraction: float = param(0.6, low=0.0, high=1.0, doc="share of the variance fixed per fill")
    step_correlation: float = param(0.5, low=0.0, high=1.0, open_high=True, doc="AR(1) correlation between steps")


@dataclass(frozen=True)
class DensityScatter:
    """Each fill starts from a slightly different loose density (Gaussian, per fill)."""

    loose_sd_g_cm3: float = param(0.004, unit="g/cm3", low=0.0, high=0.05, doc="sd of the loose density")


@dataclass(frozen=True)
class Mobilisation:
    """Pouring and tapping leave wall friction unmobilised; lowering the plate mobilises it.

    Before a lowering the plate carries ``truth + excess_fraction * (M_t + Q - truth)``. Lowering
    by ``d`` first unloads the balance spring (rig ``plate_stiffness_n_m``) and lets the column
    slide by ``s``; the mobilised share is ``1 - exp(-s / slip_scale_um)`` (a step when 0), with
    ``s + (excess unloaded) g / k = d``. Too small a lowering leaves the reading above the truth.
    """

    excess_fraction: float = param(0.3, low=0.0, high=1.0,
                                   doc="share of the wall-borne weight on the plate before lowering")
    slip_scale_um: float = param(2.0, unit="um", low=0.0, high=1000.0, doc="slip that mobilises 63% of the friction")


@dataclass(frozen=True)
class Relaxation:
    """Changes of the column's load reach the plate over a time constant (granular creep)."""

    tau_s: float = param(5.0, unit="s", low=0.0, high=3600.0, open_low=True, doc="time constant")


@dataclass(frozen=True)
class Settling:
    """After a sudden change of load the reading rings down (plate on its spring, balance filter)."""

    tau_s: float = param(0.4, unit="s", low=0.0, high=60.0, open_low=True, doc="decay time of the ringing")
    frequency_hz: float = param(2.0, unit="Hz", low=0.0, high=100.0, doc="ringing frequency")


@dataclass(frozen=True)
class TapVibration:
    """Each tap shakes the plate: the reading jumps and decays, so it reads dynamic for a while."""

    amplitude_g: float = param(0.5, unit="g", low=0.0, high=100.0, doc="typical size of the shake")
    decay_s: float = param(0.3, unit="s", low=0.0, high=60.0, open_low=True, doc="decay time")
    frequency_hz: float = param(8.0, unit="Hz", low=0.0, high=100.0, doc="shake frequency")


@dataclass(frozen=True)
class ReadingNoise:
    """White noise on each internal balance reading."""

    sd_g: float = param(0.002, unit="g", low=0.0, high=10.0, doc="standard deviation per reading")


@dataclass(frozen=True)
class Drift:
    """Slow drift of the balance zero: a linear rate plus a random walk."""

    rate_g_per_h: float = param(0.02, unit="g/h", low=-100.0, high=100.0, doc="linear drift")
    walk_g_per_sqrt_h: float = param(0.01, unit="g/sqrt(h)", low=0.0, high=100.0, doc="random-walk strength")


@dataclass(frozen=True)
class GaugeNoise:
    """Gaussian noise on the column height the gauge reports."""

    sd_mm: float = param(0.02, unit="mm", low=0.0, high=10.0, doc="standard deviation per reading")


@dataclass(frozen=True)
class GaugeDropout:
    """The gauge sometimes loses its target and the controller answers ``ERR 3``."""

    probability: float = param(0.02, low=0.0, high=1.0, doc="chance per H? query")


@dataclass(frozen=True)
class TapperFault:
    """The solenoid driver faults part-way through a TAP (``ERR 6 tapper fault``)."""

    probability: float = param(0.01, low=0.0, high=1.0, doc="chance per TAP command")


@dataclass(frozen=True)
class StepperStall:
    """The stepper silently loses steps: GRBL reports the move done, the plate moved less."""

    probability: float = param(0.05, low=0.0, high=1.0, doc="chance per motion block")
    lost_fraction: float = param(1.0, low=0.0, high=1.0, open_low=True, doc="share of the move lost")


@dataclass(frozen=True)
class LimitAlarm:
    """A noisy limit switch trips mid-move: ``ALARM:1`` (hard limit), locked until reset."""

    probability: float = param(0.01, low=0.0, high=1.0, doc="chance per motion block")


@dataclass(frozen=True)
class SerialFaults:
    """Faults of the serial link of the listed devices (each device has its own stream).

    Probabilities are per line: a command line from the host may arrive with one corrupted
    byte (UART framing error: MT-SICS answers ``ET``, the others see a wrong character); a reply
    line may arrive with a corrupted byte (>= 0x80), be dropped, or come ``late_reply_s`` late.
    After ``disconnect_after_commands`` command lines (0 = never) the port goes dead until it
    is closed and opened again, like an unplugged USB adapter.
    """

    devices: tuple = param(DEVICES, doc="devices whose links are faulty")
    garble_command_probability: float = param(0.0, low=0.0, high=1.0, doc="per command line")
    garble_reply_probability: float = param(0.0, low=0.0, high=1.0, doc="per reply line")
    drop_reply_probability: float = param(0.0, low=0.0, high=1.0, doc="per reply line")
    late_reply_probability: float = param(0.0, low=0.0, high=1.0, doc="per reply line")
    late_reply_s: float = param(1.0, unit="s", low=0.0, high=600.0, doc="extra delay of a late reply")
    disconnect_after_commands: int = param(0, low=0, high=10**9, doc="0 = never")

    def __post_init__(self) -> None:
        bad = [d for d in self.devices if d not in DEVICES]
        if bad or not self.devices:
            raise SceneError(f"effects.serial_faults.devices={list(self.devices)!r}: choose from {', '.join(DEVICES)}")


@dataclass(frozen=True)
class BootDelay:
    """Opening the port resets the Arduino-based controllers; their bootloader takes a while.

    Bytes sent during the boot are lost; the banner (``Grbl 1.1h ...``, ``TAPR/1 ready``) comes
    at the end of it. Without this effect the banner follows the open immediately.
    """

    stepper_s: float = param(1.5, unit="s", low=0.0, high=30.0, doc="GRBL boot time")
    tapper_s: float = param(1.0, unit="s", low=0.0, high=30.0, doc="tapper controller boot time")


@dataclass(frozen=True)
class SecondPour:
    """The operator pours grains once more, ``after_s`` after the rig's first pour (once per rig).

    With ``empty_first`` the tube is emptied and ``mass_g`` poured afresh, loose (pouring the fill
    twice); without it ``mass_g`` of loose grains go on top of the column (grains added mid-run),
    which then compact under the taps with the rest. Either way the fill's M_t no longer holds.
    """

    after_s: float = param(20.0, unit="s", low=0.0, high=1e6, doc="time after the first pour")
    mass_g: float = param(30.0, unit="g", low=0.0, high=1e5, open_low=True, doc="grains poured")
    empty_first: bool = param(False, doc="empty the tube first (pour twice) instead of adding on top")


EFFECTS: dict[str, type] = {
    "packing_noise": PackingNoise,
    "density_scatter": DensityScatter,
    "mobilisation": Mobilisation,
    "relaxation": Relaxation,
    "settling": Settling,
    "tap_vibration": TapVibration,
    "reading_noise": ReadingNoise,
    "drift": Drift,
    "gauge_noise": GaugeNoise,
    "gauge_dropout": GaugeDropout,
    "tapper_fault": TapperFault,
    "stepper_stall": StepperStall,
    "limit_alarm": LimitAlarm,
    "serial_faults": SerialFaults,
    "boot_delay": BootDelay,
    "second_pour": SecondPour,
}


def packing_sd_g(effect: PackingNoise, gravity_apparent_g: float, m_inf_g: float) -> float:
    """Return the packing dispersion (g) at a given gravity part of M_e (see :class:`PackingNoise`)."""
    if m_inf_g <= 0.0 or gravity_apparent_g <= 0.0:
        return 0.0
    return effect.saturation_sd_g * (gravity_apparent_g / m_inf_g) ** effect.exponent


def settling_g(jump_g: float, dt_s: float, effect: Settling) -> float:
    """Return the ringing left ``dt_s`` after a load jump: the reading starts at the old value.

    Underdamped step response: ``-jump * exp(-dt/tau) * cos(2 pi f dt)``.
    """
    return -jump_g * math.exp(-dt_s / effect.tau_s) * math.cos(2.0 * math.pi * effect.frequency_hz * dt_s)


def vibration_g(amplitude_g: float, dt_s: float, effect: TapVibration) -> float:
    """Return the shake left ``dt_s`` after a tap of the given amplitude (damped sine)."""
    return amplitude_g * math.exp(-dt_s / effect.decay_s) * math.sin(2.0 * math.pi * effect.frequency_hz * dt_s)
