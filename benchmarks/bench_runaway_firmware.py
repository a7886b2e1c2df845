"""Benchmark: over-travel of corrupted lowerings on the real GRBL 1.1h firmware (issue 19).

    SILOLAB_GRBL_FIRMWARE=<folder> .venv/bin/python -m benchmarks.bench_runaway_firmware [--moves 15] [--seed 0]

The firmware (grbl-sim build on a pseudo-terminal, configured as the simulated stage: 3200
steps/mm, 60 mm/min, 5 mm/s^2, 20 mm of travel) is driven by daq's stepper driver through a
garbling proxy on the driver's side of the line: every third jog line sent loses one byte, chosen
at random (seeded), before it reaches the firmware, as a byte lost on the serial line would.
Each move is a 30 um lowering (a fast leg and a final approach); after it, the stage's position
at rest is read from the firmware itself.  Over-travel = how far past the commanded target it
rests (downwards), wrong way = how far above the move's start.  The firmware decelerates after
a jog cancel as the board does, so these are the numbers the 5 um bar is about.

Prints one row per move and the worst over all.  Needs the firmware; skips, saying so, without it.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import time

from daq.errors import DaqError, RunawayError
from daq.instruments.stepper.driver import GrblStepper
from daq.procedure.clock import WallClock


def _garbling(stage: GrblStepper, rng: random.Random, every: int, log: list[str]) -> None:
    send, count = stage.channel.send_bytes, [0]

    def garble(data: bytes) -> None:
        if data.startswith(b"$J="):
            count[0] += 1
            if count[0] % every == 0:
                at = rng.randrange(len(data) - 1)  # any byte but the line feed
                data = data[:at] + data[at + 1:]
                log.append(data.decode(errors="replace").strip())
        send(data)

    stage.channel.send_bytes = garble


def _rest(stage: GrblStepper, timeout_s: float = 60.0) -> float:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if stage.status().state == "Idle":
                return stage.position_um()
        except DaqError:
            pass
        time.sleep(0.1)
    raise RuntimeError("the firmware did not come to rest")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=3, help="every n-th jog line loses a byte")
    args = parser.parse_args()
    if not os.environ.get("SILOLAB_GRBL_FIRMWARE"):
        print("skipped: set SILOLAB_GRBL_FIRMWARE to the folder with grbl_sim.exe and grbl_pty_bridge.py")
        return
    sys.path.insert(0, os.getcwd())
    from tests.helpers.grbl_firmware import start_firmware

    rng, garbled = random.Random(args.seed), []
    gen = start_firmware()
    path = next(gen)
    rows = []
    try:
        stage = GrblStepper.open(path, clock=WallClock())
        stage.connect(unlock=True, welcome_timeout_s=30.0)
        _garbling(stage, rng, args.every, garbled)
        position = stage.position_um()
        for k in range(args.moves):
            target, before = position - 30.0, len(garbled)
            outcome = "ok"
            try:
                stage.move_by_um(-30)
            except RunawayError:
                outcome = "runaway"
            except DaqError as exc:
                outcome = type(exc).__name__
            rest = _rest(stage)
            rows.append((k, position, target, rest, outcome, garbled[before:]))
            position = rest
        stage.close()
    finally:
        gen.close()
    load = os.getloadavg()[0]
    print(f"real GRBL 1.1h firmware (grbl-sim), every {args.every}rd jog line loses a byte (seed {args.seed}), "
          f"load {load:.1f}")
    print("| move | start um | target um | rest um | past target um | wrong way um | outcome | garbled line(s) |")
    print("|-----:|---------:|----------:|--------:|---------------:|-------------:|:--------|:----------------|")
    for k, start, target, rest, outcome, lines in rows:
        print(f"| {k:>4} | {start:>8.0f} | {target:>9.0f} | {rest:>7.0f} | {max(target - rest, 0.0):>14.1f} | "
              f"{max(rest - start, 0.0):>12.1f} | {outcome:<7} | {'; '.join(lines)} |")
    print(f"worst: {max(max(t - r, 0.0) for _, _, t, r, _, _ in rows):.1f} um past the target, "
          f"{max(max(r - s, 0.0) for _, s, _, r, _, _ in rows):.1f} um the wrong way (bar: 5 um past)")


if __name__ == "__main__":
    main()
