"""Where one time step of the flexible model goes: assembly, solve, rest (printed numbers, not a test).

    python tools/profile_step.py [--modes 1 2 3 4] [--lag-modes N] [--repeat 3]

Times, in compiled loops (no Python call per evaluation): ``assemble_model`` at a hover state, the linear solve of
the iteration matrix as the integrator does it (``linalg.block_arrow_solve``), and a whole ``run_steps`` step;
"rest" is the step less the other two.  Best of ``--repeat``.  Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

from xsf_sitl.linalg import block_arrow_solve
from xsf_sitl.models import assemble_model
from xsf_sitl.simulation import Simulation
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle



@njit
def _time_assembly(n, model, flex, rigid, x, u, rotor, mass, rhs, kt, ct, work):
    for _ in range(n):
        assemble_model(model, flex, rigid, x[0:3], x[3:7], u[0:3], u[3:6], x[7:], u[6:], rotor, mass, rhs, kt, ct, work)
    return rhs[0]


@njit
def _time_solve(n, s0, s, r0, r, nb, hub, leaf, leaf2):
    ok = True
    for _ in range(n):
        m = s0.shape[0]
        for i in range(m):
            r[i] = r0[i]
            for k in range(m):
                s[i, k] = s0[i, k]
        ok &= block_arrow_solve(s, r, nb, hub, leaf, leaf2)
    return ok


@njit
def _time_copy(n, s0, s, r0, r):
    for _ in range(n):
        m = s0.shape[0]
        for i in range(m):
            r[i] = r0[i]
            for k in range(m):
                s[i, k] = s0[i, k]
    return r[0]


def profile(modes: int, lag_modes: int | None, repeat: int) -> dict:
    vehicle = load_vehicle(default_vehicle_path())
    vehicle = vehicle.with_modes(modes, lag_modes)
    sim = Simulation(vehicle, "flexible", on_ground=False)
    hover = vehicle.rotor.hover_speed_rad_s
    sim.set_state(position_ned_m=[0.0, 0.0, -50.0], rotor_speed_rad_s=[hover] * 4)
    command = [hover / vehicle.rotor.max_speed_rad_s] * 4
    sim.step(command, [0.0, 0.0], 0.1)  # warm up, arms bent, rotors turning
    n = sim.layout.total
    work = sim._jac
    mass, rhs, kt, ct = np.zeros((n, n)), np.zeros(n), np.zeros((n, n)), np.zeros((n, n))
    args = (sim._model, sim._flex_tables, sim._rigid_tables, sim._x, sim._u, sim._rotor, mass, rhs, kt, ct, work)
    h = sim.step_s
    s0 = mass + 0.5 * h * ct + 0.25 * h * h * kt
    r0 = rhs.copy()
    s, r = np.empty_like(s0), np.empty_like(r0)
    nb = (sim.layout.per_rotor, sim.layout.arm_dofs, sim.layout.blade_lag_modes, sim.layout.blade_modes)
    _time_assembly(1, *args)
    _time_solve(1, s0, s, r0, r, *nb)
    _time_copy(1, s0, s, r0, r)
    s0 = mass + 0.5 * h * ct + 0.25 * h * h * kt
    r0 = rhs.copy()
    count = 20000 // max(1, modes)
    best = {"assembly": np.inf, "solve": np.inf, "step": np.inf}
    for _ in range(repeat):
        t = time.perf_counter()
        _time_assembly(count, *args)
        best["assembly"] = min(best["assembly"], (time.perf_counter() - t) / count)
        t = time.perf_counter()
        _time_solve(count, s0, s, r0, r, *nb)
        solve = time.perf_counter() - t
        t = time.perf_counter()
        _time_copy(count, s0, s, r0, r)
        best["solve"] = min(best["solve"], (solve - (time.perf_counter() - t)) / count)
        chunk = 0.1
        steps = round(chunk / h)
        t = time.perf_counter()
        sim.step(command, [0.0, 0.0], chunk)
        best["step"] = min(best["step"], (time.perf_counter() - t) / steps)
    out = {k: 1e6 * v for k, v in best.items()}
    out["rest"] = out["step"] - out["assembly"] - out["solve"]
    out["dofs"] = n
    out["step_s"] = h
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--modes", type=int, nargs="+", default=[1, 2, 3, 4])
    p.add_argument("--lag-modes", type=int, help="blade lag modes (default: as many as --modes)")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    print("solve: block-arrow Cholesky (linalg.block_arrow_solve)")
    print(f"{'modes':>5}{'DOF':>5}{'h [us]':>8}{'assembly':>10}{'solve':>8}{'rest':>8}{'step':>8}{'x real time':>13}")
    for modes in args.modes:
        o = profile(modes, args.lag_modes, args.repeat)
        print(f"{modes:>5}{o['dofs']:>5}{1e6 * o['step_s']:>8.2f}{o['assembly']:>10.2f}{o['solve']:>8.2f}"
              f"{o['rest']:>8.2f}{o['step']:>8.2f}{o['step_s'] / (1e-6 * o['step']):>13.2f}")


if __name__ == "__main__":
    main()
