"""Component modes of every flexible body, as simulated: the data behind ``xsf-sitl modes`` (Campbell diagrams).

Each arm and blade is clamped at its root; its retained Rayleigh-Ritz modes (``structure.discretise``) give the
frequencies, with the blades' centrifugal stiffening (and in-plane softening for lag) at each rotor speed.  The
arms' stiffening comes from the body's own rate, which is zero here, so their frequencies do not change with the
rotor speed.  The JSON shape is an interface (issue "dynamics core"): keep it stable.

Each mode's ``damping_ratio`` is structural plus aerodynamic, of the body linearised in hover at that rotor speed:
zeta_i = x_i^T (C + C_aero) x_i / (2 w_i), x_i the mass-normalised eigenvector of the component (blades with their
centrifugal stiffening).  C_aero from the blade elements (``aero.blade_element``) at hover inflow (momentum theory,
no inflow feedback): a blade's flap modes sum_i dr_i c_n,i phi phi^T, its lag modes sum_i dr_i c_t,i phi phi^T; an
arm's vertical modes carry the rotor's thrust derivative -dT/dV_c at the tip (its quasi-steady heave damping, the
inflow following), its lateral modes the rotor's in-plane drag derivative (b/2) sum_i dr_i c_t,i.  The rotor's
moment derivatives under the tip's rotation are left out.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy.linalg import eigh

from .aero import blade_element, induced_velocity
from .structure import ARM_DIRECTIONS, BLADE_DIRECTIONS, build_tables, retained_frequencies_hz
from ..vehicle import Vehicle


def _rotor_thrust(tables, speed: float, climb: float) -> tuple[float, float]:
    """(thrust, inflow) of a rotor at ``speed`` in an axial climb at ``climb`` m/s, the uniform inflow solved with
    the blade elements (fixed point, half steps)."""
    air = tables.aero
    v = thrust = 0.0
    for _ in range(200):
        thrust = 0.0
        for r, dr, pitch in zip(air.station_r, air.station_dr, air.station_pitch):
            thrust -= air.blades * dr * blade_element(speed * r, v + climb, pitch, 1.0, air)[1]
        v = 0.5 * v + 0.5 * induced_velocity(thrust, climb, 0.0, air)
    return thrust, v


def _ratios(mass: np.ndarray, stiffness: np.ndarray, damping: np.ndarray) -> list[float]:
    """x_i^T C x_i / (2 w_i) of the mass-normalised modes of (K, M)."""
    if mass.size == 0:
        return []
    w2, vecs = eigh(stiffness, mass)
    return [float(vecs[:, i] @ damping @ vecs[:, i] / (2.0 * math.sqrt(max(w2[i], 1e-300)))) for i in range(w2.size)]


def damping_ratios(vehicle: Vehicle, rotor_speed_rad_s: float, tables=None, disc=None) -> dict[str, list[float]]:
    """Damping ratio of each retained component mode in hover at a rotor speed, keyed like
    ``structure.retained_frequencies_hz`` (module docstring)."""
    if tables is None or disc is None:
        tables, _, disc = build_tables(vehicle)
    air = tables.aero
    speed = float(rotor_speed_rad_s)
    _, inflow = _rotor_thrust(tables, speed, 0.0)
    c_n = np.zeros(air.station_r.size)
    c_t = np.zeros(air.station_r.size)
    for i, (r, pitch) in enumerate(zip(air.station_r, air.station_pitch)):
        _, _, c_n[i], c_t[i] = blade_element(speed * r, inflow, pitch, 1.0, air)
    out: dict[str, list[float]] = {}
    if vehicle.arm.modes:
        step = 0.01
        heave = -(_rotor_thrust(tables, speed, step)[0] - _rotor_thrust(tables, speed, -step)[0]) / (2.0 * step)
        in_plane = 0.5 * air.blades * float(np.sum(air.station_dr * c_t))
        phi = np.outer(tables.arm_phi_tip, tables.arm_phi_tip)
        for d, name in enumerate(ARM_DIRECTIONS):
            rotor = in_plane if name == "lateral" else heave
            out[f"arm/{name}"] = _ratios(disc.arm_mass, disc.arm_stiffness, tables.arm_c[d] + rotor * phi)
    modes = {"lag": vehicle.blade.lag_modes, "flap": vehicle.blade.modes}
    for d, name in enumerate(BLADE_DIRECTIONS):
        n = modes[name]
        if not n:
            continue
        phi = tables.blade_phi[:n]
        coefficient = c_t if name == "lag" else c_n
        aero = (phi * (air.station_dr * coefficient)) @ phi.T
        mass = disc.blade_mass[:n, :n]
        stiffness = disc.blade_stiffness[name][:n, :n] + speed**2 * disc.blade_kg1[:n, :n]
        if name == "lag":
            stiffness = stiffness - speed**2 * mass
        out[f"blade/{name}"] = _ratios(mass, stiffness, tables.blade_c[d][:n, :n] + aero)
    return out


def modes_report(vehicle: Vehicle, rotor_speeds: Sequence[float]) -> dict[str, Any]:
    """``{"vehicle": name, "bodies": [...]}`` with one entry per arm and blade (see the issue for the shape)."""
    tables, _, disc = build_tables(vehicle)
    by_speed = [(float(w), retained_frequencies_hz(vehicle, float(w), disc),
                 damping_ratios(vehicle, float(w), tables, disc)) for w in rotor_speeds]
    arm, blade = vehicle.arm, vehicle.blade
    bodies: list[dict[str, Any]] = []
    for j in range(1, 5):
        if arm.modes:
            bodies.append(
                {
                    "name": f"arm{j}",
                    "kind": "arm",
                    "length_m": arm.length_m,
                    "hub_radius_m": 0.0,
                    "mass_per_length_kg_m": arm.mass_per_length_kg_m,
                    "tip_mass_kg": disc.arm_tip_mass_kg,
                    "tip_rotary_inertia_kg_m2": disc.arm_tip_inertia_kg_m2,
                    "EI_Nm2": {d: arm.bending_stiffness_nm2 for d in ARM_DIRECTIONS},
                    "frequencies": _frequencies(by_speed, "arm", ARM_DIRECTIONS),
                }
            )
        if blade.modes:
            for tag in "ab":
                bodies.append(
                    {
                        "name": f"blade{j}{tag}",
                        "kind": "blade",
                        "length_m": blade.length_m,
                        "hub_radius_m": blade.hub_radius_m,
                        "mass_per_length_kg_m": blade.mass_per_length_kg_m,
                        "tip_mass_kg": 0.0,
                        "tip_rotary_inertia_kg_m2": 0.0,
                        "EI_Nm2": {"flap": blade.flap_stiffness_nm2, "lag": blade.lag_stiffness_nm2},
                        "frequencies": _frequencies(by_speed, "blade", BLADE_DIRECTIONS),
                    }
                )
    return {"vehicle": vehicle.name, "bodies": bodies}


def _frequencies(by_speed, kind: str, directions: Sequence[str]) -> list[dict[str, Any]]:
    out = []
    for speed, freqs, damping in by_speed:
        modes = [
            {"direction": d, "index": i + 1, "hz": hz, "damping_ratio": damping[f"{kind}/{d}"][i]}
            for d in directions
            for i, hz in enumerate(freqs.get(f"{kind}/{d}", []))
        ]
        out.append({"rotor_speed_rad_s": speed, "modes": modes})
    return out


def modes_table(report: dict[str, Any]) -> str:
    """Plain-text table of a report: one row per body kind (the four arms, the eight blades are alike)."""
    lines = [f"Component modes of '{report['vehicle']}' (root clamped, retained modes, Hz)"]
    seen: set[str] = set()
    for body in report["bodies"]:
        if body["kind"] in seen:
            continue
        seen.add(body["kind"])
        names = [b["name"] for b in report["bodies"] if b["kind"] == body["kind"]]
        ei = ", ".join(f"{d} {v:.4g}" for d, v in body["EI_Nm2"].items())
        lines.append("")
        lines.append(
            f"{body['kind']} ({', '.join(names)}): L = {body['length_m']} m, rho A = "
            f"{body['mass_per_length_kg_m']:.4g} kg/m, tip mass {body['tip_mass_kg']:.4g} kg, EI [N m^2]: {ei}"
        )
        header = body["frequencies"][0]["modes"]
        cols = [f"{m['direction']} {m['index']}" for m in header]
        lines.append(f"  {'rotor rad/s':>12}" + "".join(f"{c:>12}" for c in cols))
        for entry in body["frequencies"]:
            row = "".join(f"{m['hz']:12.2f}" for m in entry["modes"])
            lines.append(f"  {entry['rotor_speed_rad_s']:12.2f}" + row)
    return "\n".join(lines)
