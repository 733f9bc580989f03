"""Where one time step of the flexible model goes: assembly (and its aerodynamic part), solve, rest (printed numbers, not a test).

    python tools/profile_step.py [--modes 1 2 3 4] [--lag-modes N] [--repeat 3]

The split ``xsf-sitl bench`` prints for its rows (``bench.step_split``: assembly and solve each timed in a compiled
loop at a hover state; "rest" is a whole step, timed over 0.1 s of simulated time, less the two), for any mode
counts.  Best of ``--repeat``.  Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import time

from xsf_sitl.commands.bench import hovering, step_split
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

CHUNK_S = 0.1


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--modes", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--lag-modes", type=int, help="blade lag modes (default: as many as --modes)")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    vehicle = load_vehicle(default_vehicle_path())
    print("solve: block-arrow Cholesky (linalg.block_arrow_solve)")
    print(f"{'modes':>5}{'lag':>4}{'DOF':>5}{'h [us]':>8}{'assembly':>10}{'(aero)':>8}{'solve':>8}{'rest':>8}"
          f"{'step':>8}{'x real time':>13}")
    for modes in args.modes:
        sim, command = hovering(vehicle.with_modes(modes, args.lag_modes), "flexible")
        sim.step(command, [0.0, 0.0], CHUNK_S)  # warm up: arms bent, rotors turning
        step = min(_timed_chunk(sim, command) for _ in range(args.repeat))
        assembly, aero, solve = step_split(sim, args.repeat)
        print(f"{modes:>5}{sim.layout.blade_lag_modes:>4}{sim.layout.total:>5}{1e6 * sim.step_s:>8.2f}"
              f"{assembly:>10.2f}{aero:>8.2f}{solve:>8.2f}{step - assembly - solve:>8.2f}{step:>8.2f}"
              f"{sim.step_s / (1e-6 * step):>13.2f}")


def _timed_chunk(sim, command) -> float:
    """Microseconds per step over CHUNK_S of simulated time."""
    start = time.perf_counter()
    sim.step(command, [0.0, 0.0], CHUNK_S)
    return 1e6 * (time.perf_counter() - start) / round(CHUNK_S / sim.step_s)


if __name__ == "__main__":
    main()
