"""The vehicle's modes linearised about hover (xsf_sitl/dynamics/linearize.py), against independent references.

References: the Euler-Bernoulli clamped-free beam with a tip mass and a tip rotary inertia, its frequency equation
solved here from the boundary conditions (checked against the tip-mass-free root (b L) = 1.87510 and the equal-mass
root 1.24792, Blevins, Formulas for Natural Frequency and Mode Shape, tables 8-1 and 8-8); and free decays of the
full nonlinear simulation (``Simulation``: periodic two-blade rotors, Newmark, no linearisation), whose frequency
and logarithmic decrement are fitted here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq, curve_fit

from xsf_sitl.dynamics.linearize import (AVERAGE_SAMPLES, component_damping, hover_context, linearise_at,
                                         linearise_hover, trim, vehicle_modes)
from xsf_sitl.dynamics.models import FlexibleModel
from xsf_sitl.dynamics.modes import modes_report
from xsf_sitl.dynamics.rotation import quat_mul_exp
from xsf_sitl.dynamics.simulation import Simulation
from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

EXCHANGE_S = 0.004


@pytest.fixture(scope="module")
def vehicle():
    # balanced rotors: the free decays below start from the trim at one azimuth, which would hold the imbalance's
    # 1/rev force as a static deflection (0.3 mm at the paper vehicle's arm tip) that the start then releases into
    # the arm mode (the stand decay's fit moves by 0.4 %); the imbalance is none of what they test
    return load_vehicle(default_vehicle_path()).with_balanced_rotors()


# ---------------------------------------------------------------- (a) closed form: the arm with its tip body
def _beam_determinant(beta: float, mass_ratio: float, inertia_ratio: float) -> float:
    """det of the four boundary conditions of W = a cos + b sin + c cosh + d sinh (of beta x / L): W = W' = 0 at
    the root, W'' = j beta^4 W' and W''' = -m beta^4 W at the tip (m = M / (rho A L), j = J / (rho A L^3))."""
    def derivatives(x):
        c, s, ch, sh = math.cos(beta * x), math.sin(beta * x), math.cosh(beta * x), math.sinh(beta * x)
        b = beta
        return np.array([[c, s, ch, sh], [-b * s, b * c, b * sh, b * ch],
                         [-b * b * c, -b * b * s, b * b * ch, b * b * sh],
                         [b**3 * s, -b**3 * c, b**3 * sh, b**3 * ch]])
    root, tip = derivatives(0.0), derivatives(1.0)
    rows = [root[0], root[1], tip[2] - inertia_ratio * beta**4 * tip[1], tip[3] + mass_ratio * beta**4 * tip[0]]
    return float(np.linalg.det(np.array(rows)))


def _beam_first_hz(ei: float, rho_a: float, length: float, tip_mass: float, tip_inertia: float) -> float:
    m, j = tip_mass / (rho_a * length), tip_inertia / (rho_a * length**3)
    grid = np.linspace(0.2, 1.9, 400)
    values = [_beam_determinant(b, m, j) for b in grid]
    k = next(i for i in range(len(grid) - 1) if values[i] * values[i + 1] < 0.0)
    beta = brentq(_beam_determinant, grid[k], grid[k + 1], args=(m, j), xtol=1e-14)
    return beta**2 * math.sqrt(ei / (rho_a * length**4)) / (2.0 * math.pi)


def test_beam_reference_reproduces_the_tabulated_roots():
    # The test's own reference first: Blevins' clamped-free roots with no tip mass and with M = rho A L.
    for m, root in ((0.0, 1.87510), (1.0, 1.24792)):
        f = _beam_first_hz(1.0, 1.0, 1.0, m, 0.0)
        assert abs(math.sqrt(2.0 * math.pi * f) - root) < 1e-5


def test_stopped_rotors_on_the_stand_give_the_arm_with_its_tip_body(vehicle):
    # Rigid blades (no blade modes), gravity off (no preload), rotors stopped at azimuth 0 (each blade along its arm),
    # body clamped: each arm is a clamped-free beam carrying a rigid tip body of mass m_tip whose rotary inertia
    # about the tip is, for vertical bending (about the arm's y axis) J_s + m_h rho^2 / 2 + m_h e^2 + I_b + 2 m_b e^2
    # and for lateral bending (about z) J_s + m_h rho^2 + I_b (J_s the stator's, m_h and rho the hub's mass and
    # radius of gyration, I_b = 2 rho_b ((R0 + L)^3 - R0^3) / 3 the blades' second moment about the axis, e the
    # mast height: the rotor plane's offset from the arm's axis).  The retained Ritz shapes are the exact modes of
    # the same beam with the azimuth-averaged tip inertia (which differs from these by tens of %), so 0.2 % bounds
    # the basis error.
    # The arms are rigid in torsion here: torsion turns the rotor, a mast height above the arm's axis, sideways and
    # so couples to lateral bending (-0.3 % on this mode), which the beam reference does not have.
    rigid_blades = vehicle.with_changes(blade={"modes": 0, "lag_modes": 0, "damping_ratio": ()},
                                        arm={"torsion_modes": 0})
    lin = linearise_hover(FlexibleModel(rigid_blades, fixed_base=True, gravity=False), 0.0)
    modes = vehicle_modes(lin)
    arm, blade, rotor = vehicle.arm, vehicle.blade, vehicle.rotor
    blade_second = 2.0 * blade.mass_per_length_kg_m * ((blade.hub_radius_m + blade.length_m) ** 3
                                                       - blade.hub_radius_m**3) / 3.0
    e, hub, rho = rotor.mast_height_m, rotor.hub_mass_kg, rotor.hub_radius_of_gyration_m
    j_vertical = (arm.tip_rotary_inertia_kg_m2 + 0.5 * hub * rho**2 + hub * e**2 + blade_second
                  + 2.0 * blade.mass_kg * e**2)
    j_lateral = arm.tip_rotary_inertia_kg_m2 + hub * rho**2 + blade_second
    for direction, inertia in (("vertical", j_vertical), ("lateral", j_lateral)):
        reference = _beam_first_hz(arm.bending_stiffness_nm2, arm.mass_per_length_kg_m, arm.length_m,
                                   vehicle.mass_at_arm_tip_kg, inertia)
        ours = [m for m in modes if lin.directions[int(np.argmax(np.abs(m.shape)))] == direction]
        assert len(ours) >= 4, direction  # the four arms
        first = min(m.hz for m in ours)
        print(f"{direction}: linearised {first:.5f} Hz, beam {reference:.5f} Hz")
        assert abs(first / reference - 1.0) < 2e-3, (direction, first, reference)


def _torsion_first_hz(gj: float, rho_j: float, length: float, tip_inertia: float) -> float:
    """First torsion mode of a clamped shaft (polar mass moment rho J per length) with a tip inertia:
    beta L tan(beta L) = rho J L / I_tip, w = beta sqrt(GJ / rho J) (Blevins, Formulas for natural frequency and
    mode shape, table 8-4)."""
    ratio = rho_j * length / tip_inertia
    beta_l = brentq(lambda b: b * math.tan(b) - ratio, 1e-9, 0.5 * math.pi - 1e-9, xtol=1e-15)
    return beta_l / length * math.sqrt(gj / rho_j) / (2.0 * math.pi)


def test_arm_torsion_with_its_tip_inertia_against_the_shaft_formula(vehicle):
    # Arms rigid in bending, blades rigid, gravity off, rotors stopped, body clamped: the arm's torsion coordinate
    # alone turns everything at its tip about the arm's axis, whose inertia there is, with the blades along the arm
    # (azimuth 0) J_s + m_h (rho^2 / 2 + e^2) + 2 m_b e^2 and across it (90 degrees) that + I_b (J_s the stator's,
    # m_h and rho the hub's mass and radius of gyration, e the mast height, I_b the blades' second moment about the
    # rotor axis).  The linearised frequency is the light-shaft one, sqrt(GJ / (L I)), within the central
    # differences (1e-5), and above the distributed shaft's by what the model leaves out, the tube's own polar
    # inertia (rho J L / 3, 0.4-0.7 % of I: half that on the frequency, bound with 10 % to spare).  A free decay of the full simulation from a
    # 1 mrad twist rings at that frequency within 0.3 % (a 0.25 s fit, 13 cycles) and with the file's damping ratio
    # scaled to this inertia within 5 %.
    arm, blade, rotor = vehicle.arm, vehicle.blade, vehicle.rotor
    torsion_only = vehicle.with_changes(blade={"modes": 0, "lag_modes": 0, "damping_ratio": ()},
                                        arm={"modes": 0, "damping_ratio": ()})
    e, hub, rho = rotor.mast_height_m, rotor.hub_mass_kg, rotor.hub_radius_of_gyration_m
    blade_second = 2.0 * blade.mass_per_length_kg_m * ((blade.hub_radius_m + blade.length_m) ** 3
                                                       - blade.hub_radius_m**3) / 3.0
    along = arm.tip_rotary_inertia_kg_m2 + hub * (0.5 * rho**2 + e**2) + 2.0 * blade.mass_kg * e**2
    gj = arm.shear_modulus_pa * math.pi / 32.0 * (arm.outer_diameter_m**4
                                                  - (arm.outer_diameter_m - 2.0 * arm.wall_thickness_m) ** 4)
    model = FlexibleModel(torsion_only, fixed_base=True, gravity=False)
    light_hz = {}
    for azimuth, inertia in ((0.0, along), (0.5 * math.pi, along + blade_second)):
        context = hover_context(model, 0.0, azimuth)
        mass, damping, stiffness, _ = linearise_at(model, context, trim(model, context))
        t = model.layout.arm(0)  # arm 1's torsion coordinate (its only one)
        linearised = math.sqrt(stiffness[t, t] / mass[t, t]) / (2.0 * math.pi)
        light = light_hz[azimuth] = math.sqrt(gj / (arm.length_m * inertia)) / (2.0 * math.pi)
        shaft = _torsion_first_hz(gj, arm.density_kg_m3 * gj / arm.shear_modulus_pa, arm.length_m, inertia)
        print(f"torsion at azimuth {math.degrees(azimuth):.0f}: linearised {linearised:.4f} Hz, light shaft "
              f"{light:.4f}, distributed {shaft:.4f}")
        assert abs(linearised / light - 1.0) < 1e-5
        tube = arm.density_kg_m3 * gj / arm.shear_modulus_pa * arm.length_m / 3.0  # rho J L / 3
        assert 0.0 < linearised / shaft - 1.0 < 1.1 * 0.5 * tube / inertia  # w^2 ~ 1 / (I + rho J L / 3)
    sim = Simulation(torsion_only, fixed_base=True, gravity=False)  # rotors stopped at azimuth 0
    light = light_hz[0.0]
    q = np.zeros(sim.layout.flexible_dofs)
    q[sim.layout.arm(0) - 6] = 1e-3
    sim.set_state(modal_coords=q)
    times, twist = _run(sim, 0.0, 0.25, lambda s: sim.context.x[7 + sim.layout.arm(0) - 6],
                        dt=2.0 * sim.step_s)
    # the file's ratio holds for the azimuth-mean inertia (a spinning rotor's): c = 2 zeta sqrt(k I_mean)
    expected = arm.torsion_damping_ratio * math.sqrt((along + 0.5 * blade_second) / along)
    hz, zeta = _fit_decay(times, twist, light, expected)
    print(f"torsion free decay: {hz:.4f} Hz zeta {zeta:.5f} (expected {expected:.5f})")
    assert abs(hz / (light * math.sqrt(1.0 - expected**2)) - 1.0) < 3e-3
    assert abs(zeta / expected - 1.0) < 0.05


# ---------------------------------------------------------------- free decays of the full simulation
def _fit_decay(times: np.ndarray, signal: np.ndarray, hz: float, zeta: float) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of c0 + c1 t + A exp(-zeta w t) cos(w_d t + phi), least squares."""
    def model(t, c0, c1, amplitude, w_d, sigma, phase):
        return c0 + c1 * t + amplitude * np.exp(-sigma * t) * np.cos(w_d * t + phase)

    w_d = 2.0 * math.pi * hz
    sigma = zeta * w_d
    best = None
    for phase in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False):  # a start per phase octant: no local minimum
        guess = (signal.mean(), 0.0, np.ptp(signal) / 2.0, w_d, sigma, phase)
        try:
            p, _ = curve_fit(model, times, signal, p0=guess, maxfev=20000)
        except RuntimeError:
            continue
        cost = float(np.sum((model(times, *p) - signal) ** 2))
        if best is None or cost < best[0]:
            best = (cost, p)
    p = best[1]
    w_d, sigma = abs(p[3]), p[4]
    return w_d / (2.0 * math.pi), sigma / math.hypot(sigma, w_d)


def _assert_decays_as(label: str, times: np.ndarray, signal: np.ndarray, mode, zeta_tol: float) -> None:
    """The free decay ``signal`` (the largest-swinging column if 2-D) at the mode's frequency within 0.3 % and its
    damping ratio within ``zeta_tol`` (relative), printed beside the linearisation's."""
    if signal.ndim == 2:
        signal = signal[:, int(np.argmax(np.ptp(signal, axis=0)))]
    hz, zeta = _fit_decay(times, signal, mode.hz, mode.damping_ratio)
    print(f"{label}: linearised {mode.hz:.4f} Hz zeta {mode.damping_ratio:.5f}; free decay {hz:.4f} Hz zeta {zeta:.5f}")
    assert abs(hz / mode.hz - 1.0) < 3e-3
    assert abs(zeta / mode.damping_ratio - 1.0) < zeta_tol


def _start_in_mode(sim: Simulation, model: FlexibleModel, mode, lin, speed: float, amplitude: float) -> None:
    """The simulation at the linearisation's trim at azimuth 0 plus the real part of the mode's state there, scaled
    so that its largest modal coordinate is ``amplitude`` (m) and real."""
    context = hover_context(model, speed, 0.0)
    trim(model, context)
    n = model.layout.total
    m = len(lin.coordinates)
    dx, du = np.zeros(n, dtype=complex), np.zeros(n, dtype=complex)
    dx[lin.coordinates], du[lin.coordinates] = mode.state[:m], mode.state[m:2 * m]
    scale = amplitude / dx[6 + int(np.argmax(np.abs(dx[6:])))]
    dx, du = (dx * scale).real, (du * scale).real
    quat = np.empty(4)
    quat_mul_exp(context.x[3:7], dx[3:6], quat)
    sim.set_state(position_ned_m=context.x[0:3] + dx[0:3], attitude_wxyz=quat, modal_coords=context.x[7:] + dx[6:],
                  velocity_ned_m_s=du[0:3], angular_velocity_frd_rad_s=du[3:6], modal_rates=du[6:],
                  rotor_speed_rad_s=[speed] * 4)


def _run(sim: Simulation, speed: float, duration_s: float, read, dt: float = EXCHANGE_S
         ) -> tuple[np.ndarray, np.ndarray]:
    command = [speed / sim.vehicle.rotor.max_speed_rad_s] * 4
    times, values = [], []
    for _ in range(round(duration_s / dt)):
        state = sim.step(command, [0.0, 0.0], dt)
        times.append(state.time_s)
        values.append(read(state))
    return np.array(times), np.array(values)


def _lowest_mode(vehicle, speed: float, **options):
    model = FlexibleModel(vehicle, **options)
    lin = linearise_hover(model, speed)
    return model, lin, vehicle_modes(lin)


def test_stand_arm_mode_at_hover_matches_a_free_decay(vehicle):
    # The paper vehicle on the stand at hover: its lowest mode is a rotor-arm mode.  With the arms rigid in torsion
    # it is near 8.78 Hz (issue 15's independent Floquet check, arms rigid in torsion and without the rotor
    # aerodynamics; with them the linearisation gives 9.02 Hz, 2.7 % above), below the 9.44 Hz clamped component
    # (the rotor's gyroscopic coupling to its flexible blades).  The arms' torsion, which the rotor's angular
    # momentum couples to their vertical bending, lowers it to 8.4 Hz.  The full simulation started in that mode
    # (1 mm in its largest modal coordinate)
    # decays at the same frequency within 0.3 % (the fit of 1 s, 9 cycles, with the 2/rev ripple of the two-blade
    # rotors and the neighbouring 9.5 Hz mode) and with the same damping ratio within 5 % (the log decrement over 9
    # cycles of a decay to 30 %, same contamination).  Its damping is mostly aerodynamic, and the induced inflow
    # (time constant a few ms) follows this slow mode: the linearisation's inflow states carry that (with the
    # inflow held at its trim the damping ratio comes out 0.115 against the decay's 0.093).
    speed = vehicle.rotor.hover_speed_rad_s
    _, _, rigid_torsion = _lowest_mode(vehicle.with_changes(arm={"torsion_modes": 0}), speed, fixed_base=True)
    assert abs(rigid_torsion[0].hz - 8.78) < 0.05 * 8.78, rigid_torsion[0].hz  # the independent check's number
    model, lin, modes = _lowest_mode(vehicle, speed, fixed_base=True)
    mode = modes[0]
    assert mode.dominant[0].startswith("arm")
    assert mode.hz < 0.97 * rigid_torsion[0].hz
    sim = Simulation(vehicle, fixed_base=True)
    _start_in_mode(sim, model, mode, lin, speed, 1e-3)
    arm = int(mode.dominant[0][3:]) - 1
    times, tip = _run(sim, speed, 1.0, lambda s: s.arm_tip_deflection_m[arm])
    _assert_decays_as("stand at hover", times, tip, mode, 0.05)


def test_free_vehicle_roll_pitch_mode_at_hover_matches_a_free_decay(vehicle):
    # The free vehicle at hover: the mode with the largest kinetic energy share of the central body is the coupled
    # roll-pitch mode.  With the arms rigid in torsion it is about 14.5 Hz (issue 15's independent check, arms rigid
    # in torsion); the arms' torsion lowers it to 11.7 Hz.  With the rotor aerodynamics it is heavily damped (zeta
    # about 0.27; the body carries about 37 % of its energy, the arms most of the rest).  The full simulation
    # started in it (1 mm in its largest modal coordinate, 100 m up, no ground) rocks the body at that frequency:
    # its angular rate, sampled every 1 ms, is fitted over 0.25 s (3.6 cycles, decay to 0.3 %) with a linear trend
    # for the rigid-body drift of an imperfect start; frequency within 0.3 % and damping ratio within 5 % (the fit;
    # the roll/pitch partner 0.8 % away).  The simulation runs at a quarter of its default step: at the default step
    # (26 steps per 4 ms exchange) its integration adds damping (about 0.007 to this mode without aerodynamics),
    # which is the integrator's to answer for, not the linearisation's.
    speed = vehicle.rotor.hover_speed_rad_s

    def roll_pitch(modes):
        return max(modes, key=lambda m: m.energy_share.get("body", 0.0))

    rigid_torsion = roll_pitch(_lowest_mode(vehicle.with_changes(arm={"torsion_modes": 0}), speed)[2])
    assert abs(rigid_torsion.hz - 14.5) < 0.05 * 14.5, rigid_torsion.hz
    model, lin, modes = _lowest_mode(vehicle, speed)
    mode = roll_pitch(modes)
    sim = Simulation(vehicle, on_ground=False, step_s=model.step_s(EXCHANGE_S) / 4.0)
    _start_in_mode(sim, model, mode, lin, speed, 1e-3)
    times, rate = _run(sim, speed, 0.25, lambda s: s.angular_velocity_frd_rad_s, dt=EXCHANGE_S / 4.0)
    _assert_decays_as("free at hover", times, rate, mode, 0.05)


def test_stand_blade_flap_mode_at_hover_matches_a_free_decay(vehicle):
    # The blades' first flap mode on the stand at hover (the lowest mode whose largest kinetic energy share is a
    # blade's; rotating frame, where the blade's own coordinates live), collective with the arm.  The simulation
    # started in it (0.2 mm) and sampled every two integration steps (the mode sits near the 4 ms exchange's Nyquist
    # frequency) decays at the same frequency within 0.3 % and damping within 10 % over 0.3 s
    # (35 cycles, decay to 80 %: the log decrement of a lightly damped mode is the fit's weakest number).
    speed = vehicle.rotor.hover_speed_rad_s
    model = FlexibleModel(vehicle, fixed_base=True)
    lin = linearise_hover(model, speed)
    mode = next(m for m in vehicle_modes(lin) if m.dominant[0].startswith("blade"))
    sim = Simulation(vehicle, fixed_base=True)
    _start_in_mode(sim, model, mode, lin, speed, 2e-4)
    j, b = int(mode.dominant[0][5]) - 1, "ab".index(mode.dominant[0][6])
    times, tip = _run(sim, speed, 0.3, lambda s: s.blade_tip_deflection_m[j, b, 1], dt=2.0 * sim.step_s)
    _assert_decays_as("stand blade flap at hover", times, tip, mode, 0.10)


def _differential_flap_decay(vehicle, speed: float, aerodynamics: bool) -> tuple[np.ndarray, np.ndarray]:
    """Blade 1a's flap tip on the stand at ``speed`` after the trim with rotor 1's first flap coordinates moved
    apart, 1a by +0.2 mm and 1b by -0.2 mm (the blades' thrust changes cancel: the inflow is not moved)."""
    sim = Simulation(vehicle, fixed_base=True, aerodynamics=aerodynamics)
    context = hover_context(sim.system, speed, 0.0)
    trim(sim.system, context)
    q = context.x[7:].copy()
    for b, sign in ((0, 1.0), (1, -1.0)):
        q[sim.layout.blade(0, b) - 6 + sim.layout.blade_lag_modes] += sign * 2e-4
    # at the trim's height: on the ground the rotors would work in ground effect, which adds to the blades' lift
    # and to their aerodynamic damping (zeta 0.064 against 0.044 here)
    sim.set_state(position_ned_m=context.x[0:3], modal_coords=q, rotor_speed_rad_s=[speed] * 4)
    return _run(sim, speed, 0.3, lambda s: s.blade_tip_deflection_m[0, 0, 1], dt=2.0 * sim.step_s)


def test_modes_blade_flap_damping_at_hover_matches_a_free_decay(vehicle):
    # `modes --json`'s damping_ratio of a blade's first flap mode at hover is the component's in the linearised
    # stand, the rest of the vehicle and its rotor's inflow held (``component_damping``): the blade's motion against
    # its partner's.  With arms rigid in bending and torsion the stand holds the rest exactly, so free decays of the
    # full simulation started in that motion (``_differential_flap_decay``) must show it: frequency within 0.3 % of
    # the component's, damped, and damping ratio within 5 % (fit of 0.3 s, 34 cycles, decay to 85 %).
    # - Without the rotor's aerodynamics the ratio is the file's 1 %: the blades' damping is defined at the hover
    #   speed (``structure.blade_stiffness_damping``), so the linearisation gives it within 1 % (the component
    #   also carries its lag mode's Coriolis coupling) and the decay within 5 %.
    # - With them, the linearisation's blade-element damping.
    speed = vehicle.rotor.hover_speed_rad_s
    rigid_arms = vehicle.with_changes(arm={"modes": 0, "damping_ratio": (), "torsion_modes": 0})
    file_ratio = vehicle.blade.damping_ratio[0]
    for aerodynamics in (False, True):
        report = modes_report(rigid_arms, [speed]) if aerodynamics else None
        structural = linearise_hover(FlexibleModel(rigid_arms, fixed_base=True, aerodynamics=False), speed,
                                     AVERAGE_SAMPLES)
        component = modes_report(rigid_arms, [speed]) if report is None else report
        blade = next(b for b in component["bodies"] if b["name"] == "blade1a")
        hover = next(m for m in blade["frequencies"][0]["modes"] if (m["direction"], m["index"]) == ("flap", 1))
        if aerodynamics:
            expected = hover["damping_ratio"]
        else:
            slots = [(m["direction"], m["hz"]) for m in blade["frequencies"][0]["modes"]]
            expected = component_damping(structural, "blade1a", slots)[slots.index(("flap", hover["hz"]))]
            assert abs(expected / file_ratio - 1.0) < 0.01, (expected, file_ratio)
        times, tip = _differential_flap_decay(rigid_arms, speed, aerodynamics)
        hz, zeta = _fit_decay(times, tip, hover["hz"], expected)
        print(f"blade flap 1 at hover, aerodynamics {aerodynamics}: linearised {hover['hz']:.4f} Hz zeta "
              f"{expected:.5f} (file {file_ratio}); free decay {hz:.4f} Hz zeta {zeta:.5f}")
        assert abs(hz / (hover["hz"] * math.sqrt(1.0 - expected**2)) - 1.0) < 3e-3  # the damped frequency
        assert abs(zeta / expected - 1.0) < 0.05
