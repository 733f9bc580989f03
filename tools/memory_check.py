"""Resident memory over a long recorded run: does it stay bounded?  (Printed numbers, not a test.)

    python tools/memory_check.py [--model rigid|flexible] [--minutes 60] [--every 5] [--output FILE]

Flies a hover of ``--minutes`` simulated minutes with the recorder writing every exchange (4 ms) to a ``.rrd``
file in a temporary directory (or ``--output``), as ``fly --record`` does, and prints the process's resident set
size (from /proc/self/statm) every ``--every`` simulated minutes and the growth per simulated hour over the second
half (the start-up, the compiled kernels and Rerun's buffers come first).  The file's size is printed beside it:
that is the recording sink, which grows by design.  At the end: the time the recorder took to close (which adds the
file's footer: ``xsf_sitl/recording/footer.py``), the final size, whether the file has its footer, and this
process's peak RSS.

The figures of a 60-minute run, with the footer added at close and with the footer written by Rerun's file sink,
are in ``docs/recording.md`` ("Rates and cost").
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from xsf_sitl.recording.recorder import Recorder
from xsf_sitl.dynamics.simulation import Simulation
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

EXCHANGE_S = 0.004


def resident_mb() -> float:
    """The current (not peak) resident set size of this process."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def has_footer(path: Path) -> bool:
    """Whether the file ends with an RRD stream footer (its last 8 bytes: "FOOT" and a version); cheap, unlike
    ``rerun_bindings.check_for_rrd_footer``, which reads the whole file into memory."""
    with open(path, "rb") as f:
        f.seek(max(0, path.stat().st_size - 8))
        return f.read(4) == b"FOOT"


def peak_resident_mb() -> float:
    """The peak resident set size of this process so far (VmHWM)."""
    with open("/proc/self/status") as f:
        line = next(line for line in f if line.startswith("VmHWM:"))
    return int(line.split()[1]) / 1024


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", choices=("rigid", "flexible"), default="rigid")
    p.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default %(default)s)")
    p.add_argument("--every", type=float, default=5.0, help="report every so many simulated minutes")
    p.add_argument("--output", type=Path, help="keep the recording in this file (default: a temporary directory)")
    args = p.parse_args(argv)
    vehicle = load_vehicle(default_vehicle_path())
    sim = Simulation(vehicle, args.model, on_ground=False)
    hover = vehicle.rotor.hover_speed_rad_s
    sim.set_state(position_ned_m=[0.0, 0.0, -50.0], rotor_speed_rad_s=[hover] * 4)
    command = [hover / vehicle.rotor.max_speed_rad_s] * 4
    samples: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        path = args.output or Path(tmp) / "long.rrd"
        wall0 = time.perf_counter()
        with Recorder(sim, path) as recorder:
            per_report = round(args.every * 60.0 / EXCHANGE_S)
            for k in range(round(args.minutes * 60.0 / EXCHANGE_S)):
                state = sim.step(command, [0.0, 0.0], EXCHANGE_S)
                recorder.log_state(state, [*command, 0.0, 0.0])
                if (k + 1) % per_report == 0:
                    samples.append((state.time_s, resident_mb()))
                    print(f"t = {state.time_s / 60.0:6.1f} min  RSS {samples[-1][1]:7.1f} MB  "
                          f".rrd {path.stat().st_size / 2**20:7.1f} MB  wall {time.perf_counter() - wall0:6.0f} s",
                          flush=True)
            closing = time.perf_counter()
        footer = "with" if has_footer(path) else "WITHOUT"
        print(f"closed in {time.perf_counter() - closing:.1f} s: .rrd {path.stat().st_size / 2**20:.1f} MB {footer} "
              f"its footer; RSS {resident_mb():.1f} MB, peak {peak_resident_mb():.1f} MB")
    half = samples[len(samples) // 2:]
    if len(half) >= 2:
        growth = (half[-1][1] - half[0][1]) / ((half[-1][0] - half[0][0]) / 3600.0)
        print(f"RSS growth over the second half: {growth:+.1f} MB per simulated hour")
    return 0


if __name__ == "__main__":
    sys.exit(main())
