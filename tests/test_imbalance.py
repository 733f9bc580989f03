"""The rotors' 1/rev forcing: imbalance and blade pitch errors (``[rotor.balance]``, docs/model.md "Rotor imbalance
(1/rev forcing)"), against independent references.

References: ISO 21940-11's definition of the balance grade, G = e Omega (permissible eccentricity e at the service
speed Omega); Newton's second law for the vehicle in free space, where the imbalance is the only external load, so
the momentum is the heavy spots' missing momentum in closed form; thin-airfoil blade elements (attached flow: lift
slope a, constant profile drag) for the blades' thrust difference; and the single-degree-of-freedom resonance
estimate of the arm tip driven at 1/rev, x = (F / k) / sqrt((1 - r^2)^2 + (2 zeta r)^2), with the arm's tip
stiffness k = 3 EI / L^3 and the frequency and damping of its mode on the stand at hover from the linearisation
(``xsf-sitl modes --coupled --stand``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from xsf_sitl.dynamics.aero import AIR_INFLOW
from xsf_sitl.dynamics.linearize import hover_context, linearise_hover, trim, vehicle_modes
from xsf_sitl.dynamics.models import FlexibleModel, RigidModel
from xsf_sitl.dynamics.modes import modes_report
from xsf_sitl.dynamics.simulation import Simulation
from xsf_sitl.dynamics.structure import build_tables, rotor_polar_inertia
from xsf_sitl.vehicle import Vehicle, default_vehicle_path, find_vehicle, load_vehicle

EXCHANGE_S = 0.004
PHASES_DEG = (0.0, 40.0, 200.0, 300.0)  # every rotor's heavy spot somewhere else


@pytest.fixture(scope="module")
def xsf() -> Vehicle:
    return load_vehicle(default_vehicle_path())


def _with_balance(vehicle: Vehicle, **fields) -> Vehicle:
    return vehicle.with_changes(rotor={"balance": replace(vehicle.rotor.balance, **fields)})


def _order(vehicle: Vehicle):
    return sorted(vehicle.rotors, key=lambda p: p.number)


# ---------------------------------------------------------------- the grade
def test_the_grade_sets_each_rotors_static_imbalance(xsf):
    """ISO 21940-11: grade G6.3 is e Omega = 6.3 mm/s, so at the 607.37 rad/s hover e = 10.37 um and, with the
    spinning mass counted here from the file's parts (hub 18 g, two blades rho c t L = 6 g each), U = 3.11e-7 kg m
    and U Omega^2 = 0.1148 N (the issue's "about 10 um, 0.1 N").  An explicit ``static_kg_m`` replaces the grade;
    grade 0 or ``with_balanced_rotors`` give zero tables.  Tolerance: round-off."""
    b = xsf.blade
    spinning = xsf.rotor.hub_mass_kg + 2.0 * b.density_kg_m3 * b.chord_m * b.thickness_m * b.length_m
    omega = xsf.rotor.hover_speed_rad_s
    e = 6.3e-3 / omega
    assert xsf.rotor.balance.grade_mm_s == 6.3
    assert e == pytest.approx(10.37e-6, rel=1e-3)
    assert xsf.rotor_static_imbalance_kg_m == pytest.approx((spinning * e,) * 4, rel=1e-12)
    assert spinning * e * omega**2 == pytest.approx(0.1148, rel=1e-3)
    tables = build_tables(xsf)[0]
    # the heavy spots at 0, 90, 180, 270 deg in the sense of rotation: rotors 3 and 4 turn the other way
    angles = np.arctan2(tables.rotor_static_imbalance_kg_m[:, 1], tables.rotor_static_imbalance_kg_m[:, 0])
    np.testing.assert_allclose(np.cos(angles - np.radians([0.0, 90.0, -180.0, -270.0])), 1.0, atol=1e-12)
    explicit = _with_balance(xsf, static_kg_m=(1e-6, 0.0, 2e-6, 0.0))
    assert explicit.rotor_static_imbalance_kg_m == (1e-6, 0.0, 2e-6, 0.0)
    for balanced in (_with_balance(xsf, grade_mm_s=0.0), xsf.with_balanced_rotors()):
        t = build_tables(balanced)[0]
        assert not t.rotor_static_imbalance_kg_m.any() and not t.rotor_couple_imbalance_kg_m2.any()
        assert not t.blade_pitch_offset_rad.any()


# ---------------------------------------------------------------- the hub loads, by the momentum they put in
def _free_in_space(vehicle: Vehicle, model: str) -> Simulation:
    """Free vehicle 100 m up, gravity and aerodynamics off (the imbalance is the only external load), rotors at
    hover speed, flexible bodies rigid (no retained modes: a tilting rotor plane would turn the loads out of the
    body's plane, a second-order effect the reference leaves out), both models at the flexible model's step (the
    trapezoidal rule integrates a load turning by psid h per step to (psid h)^2 / 12: 7e-4 at hover)."""
    rigid_parts = vehicle.with_modes(0)
    step = FlexibleModel(rigid_parts).step_s(EXCHANGE_S)
    sim = Simulation(rigid_parts, model, step, on_ground=False, gravity=False, aerodynamics=False)
    sim.set_state(position_ned_m=[0.0, 0.0, -100.0], rotor_speed_rad_s=[vehicle.rotor.hover_speed_rad_s] * 4)
    return sim


def _spot_directions(sim: Simulation, phases_deg) -> np.ndarray:
    """(4, 3) NED unit vectors of each rotor's heavy spot: at arm azimuth + rotor azimuth + spin sign x phase about
    the body's z (the rotor plane is the body's x-y plane without swivel or deformation)."""
    state = sim.state
    att = state.rotation_body_to_ned
    out = []
    for j, p in enumerate(_order(sim.vehicle)):
        a = math.radians(p.arm_azimuth_deg) + state.rotor_azimuth_rad[j] + p.spin_sign * math.radians(phases_deg[j])
        out.append(att @ np.array([math.cos(a), math.sin(a), 0.0]))
    return np.array(out)


def _spin_rates(sim: Simulation) -> np.ndarray:
    return np.array([p.spin_sign for p in _order(sim.vehicle)]) * sim.state.rotor_speed_rad_s


def _spin_up(sim: Simulation, record) -> list[np.ndarray]:
    """0.06 s at hover, then rotors 1, 3 commanded to 0.95 and 2, 4 to 0.35 for 0.12 s (psidd up to 1.5e4 rad/s^2:
    the tangential load is then 4 % of the centrifugal one), ``record(sim)`` after every exchange."""
    hover = sim.vehicle.rotor.hover_speed_rad_s / sim.vehicle.rotor.max_speed_rad_s
    out = [record(sim)]
    for k in range(45):
        sim.step([hover] * 4 if k < 15 else [0.95, 0.35, 0.95, 0.35], [0.0, 0.0], EXCHANGE_S)
        out.append(record(sim))
    return out


@pytest.mark.parametrize("model", ["flexible", "rigid"])
def test_static_imbalance_is_the_heavy_spots_centrifugal_and_tangential_load(xsf, model):
    """The hub force F = psid^2 U u - psidd U e_z x u (u the heavy spot's direction) is the time derivative of
    -U psid e_z x u, so with nothing else acting the vehicle's linear momentum is p0 - sum_j U_j psid_j e_z x u_j
    exactly, through the spin-up (centrifugal amplitude m e w^2 at 1/rev, the tangential term, the phases, each
    rotor's own direction of spin).  Static imbalances 2-6 times G6.3's, different on every rotor.  Tolerance 0.5 %
    of sum U psid at hover: the integration's (psid h)^2 / 12, 7e-4 at hover and 2.2e-3 at the 1037 rad/s the
    spin-up reaches, where the momentum swings 1.7 times as far (3.7e-3 in all), and the reference turning body-axes
    loads by the attitude at the sample while the body turns a few mrad.  Measured 3.6e-3 (7e-4 before the
    spin-up), in both models."""
    static = (2e-6, 1e-6, 1.5e-6, 0.7e-6)
    sim = _free_in_space(_with_balance(xsf, static_kg_m=static, static_phase_deg=PHASES_DEG), model)

    def record(s: Simulation) -> np.ndarray:
        missing = -np.sum((np.array(static) * _spin_rates(s))[:, None]
                          * np.cross([0.0, 0.0, 1.0], _spot_directions(s, PHASES_DEG)), axis=0)
        return np.concatenate([s.momentum()[0], missing])

    rows = np.array(_spin_up(sim, record))
    momentum, reference = rows[:, :3] - rows[0, :3], rows[:, 3:] - rows[0, 3:]
    scale = float(np.sum(static) * xsf.rotor.hover_speed_rad_s)
    assert np.ptp(reference[:, 0]) > 0.5 * scale  # the momentum swings: the 1/rev load acts
    print(f"{model}: momentum against the heavy spots' {np.max(np.abs(momentum - reference)) / scale:.2e} of sum U psid")
    assert np.max(np.abs(momentum - reference)) < 5e-3 * scale


@pytest.mark.parametrize("model", ["flexible", "rigid"])
def test_couple_imbalance_is_the_heavy_spots_rotating_moment(xsf, model):
    """The couple M = psid^2 e_z x c + psidd c (c = U_c u) is the time derivative of psid U_c u: with no force the
    angular momentum about the centre of mass, the rotors' spin I_R psid n included, is h0 + sum_j psid_j U_c,j u_j
    exactly.  Couples of 0.4-2e-7 kg m^2, every rotor different, no static imbalance; tolerance and its reasons as
    for the static imbalance (measured 3.5e-3)."""
    couple = (2e-7, 1e-7, 1.5e-7, 0.4e-7)
    sim = _free_in_space(_with_balance(xsf, grade_mm_s=0.0, couple_kg_m2=couple, couple_phase_deg=PHASES_DEG), model)
    polar = rotor_polar_inertia(xsf)

    def record(s: Simulation) -> np.ndarray:
        p, h = s.momentum()
        state = s.state
        axis = state.rotation_body_to_ned @ np.array([0.0, 0.0, 1.0])
        spin = polar * np.sum(_spin_rates(s)) * axis  # the rotors' own angular momentum (not in M u)
        own = h - np.cross(state.position_ned_m, p) + spin
        missing = np.sum((np.array(couple) * _spin_rates(s))[:, None] * _spot_directions(s, PHASES_DEG), axis=0)
        return np.concatenate([own, missing])

    rows = np.array(_spin_up(sim, record))
    momentum, reference = rows[:, :3] - rows[0, :3], rows[:, 3:] - rows[0, 3:]
    scale = float(np.sum(couple) * xsf.rotor.hover_speed_rad_s)
    assert np.ptp(reference[:, 0]) > 0.5 * scale
    print(f"{model}: angular momentum against the couples' {np.max(np.abs(momentum - reference)) / scale:.2e}")
    assert np.max(np.abs(momentum - reference)) < 5e-3 * scale


# ---------------------------------------------------------------- blade pitch errors in the rigid model
def test_rigid_pitch_mismatch_is_the_blades_thrust_difference_turning(xsf):
    """Blade a 0.01 rad above, blade b 0.01 rad below their pitch: the rigid model (azimuth-averaged disc loads)
    adds the two blades' load difference at their azimuth.  In attached flow a pitch change d moves the lift only
    (lift slope a, profile drag constant): df_n = -1/2 rho c U a d u_t, so the blades' thrust difference makes a hub
    moment of magnitude rho c a d sum_i U_i u_t,i r_i dr_i about the rotor plane's axis perpendicular to blade a
    (u_t = Omega r, u_p the inflow at the trim), turning with it, and no net force change along the axis.  Checked
    at two azimuths a quarter turn apart, by the body moment with and without the mismatch.  Tolerance 1e-9: both
    are the same attached-flow section, the model's without small-angle steps (round-off)."""
    d = 0.01
    mismatched = _with_balance(xsf, grade_mm_s=0.0, blade_pitch_offset_rad=((d, -d), (0.0, 0.0), (0.0, 0.0),
                                                                            (0.0, 0.0)))
    air = xsf.aerodynamics
    omega = xsf.rotor.hover_speed_rad_s
    moments = []
    for psi in (0.3, 0.3 + 0.5 * math.pi):
        loads = []
        for vehicle in (xsf.with_balanced_rotors(), mismatched):
            model = RigidModel(vehicle)
            context = hover_context(model, omega, psi)
            trim(model, context)
            loads.append(model.assemble(context).rhs[:6])
        inflow = context.aero[0, AIR_INFLOW]
        moments.append(loads[1] - loads[0])
    a_t = model.tables.aero
    r, dr = a_t.station_r, a_t.station_dr
    u_t = omega * r
    height = 100.0 + xsf.rotor.mast_height_m  # the rotor centre's: Cheeseman-Bennett's factor on the lift
    k_ge = 1.0 / (1.0 - (a_t.radius / (4.0 * height)) ** 2)
    expected = air.air_density_kg_m3 * xsf.blade.chord_m * air.lift_slope_per_rad * k_ge * d * float(
        np.sum(np.hypot(u_t, inflow) * u_t * r * dr))
    frame = model.tables.arm_frame[0]
    centre = model.tables.rotor_centre[0]
    for psi, delta in zip((0.3, 0.3 + 0.5 * math.pi), moments):
        force, moment = delta[:3], delta[3:] - np.cross(centre, delta[:3])  # about the rotor centre
        assert abs(force @ frame[:, 2]) < 1e-10  # N: no thrust change along the axis (round-off of 20 N loads)
        perpendicular = frame @ np.array([-math.sin(psi), math.cos(psi), 0.0])  # rotor 1 turns clockwise: +psi
        np.testing.assert_allclose(moment, expected * perpendicular, rtol=0.0, atol=1e-9 * expected)


# ---------------------------------------------------------------- the carbon arm near resonance, on the stand
@pytest.fixture(scope="module")
def carbon() -> Vehicle:
    return load_vehicle(find_vehicle("xsf_carbon"))


def _stand_1rev(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """The stand at hover: 0.6 s to settle (the start's ring at the arm mode decays by e^-7 with zeta omega =
    11.9/s), then the arm tips (lateral, vertical) every 9 steps (750 Hz) over 48 revolutions; returns their 1/rev
    and 2/rev amplitudes (4, 2) by least squares on cos, sin at the rotor's speed (constant), with the mean."""
    sim = Simulation(vehicle, fixed_base=True)
    omega = vehicle.rotor.hover_speed_rad_s
    sim.set_state(position_ned_m=[0.0, 0.0, -100.0], rotor_speed_rad_s=[omega] * 4)  # out of ground effect
    command = [omega / vehicle.rotor.max_speed_rad_s] * 4
    sim.step(command, [0.0, 0.0], 0.6)
    dt = 9 * sim.step_s
    samples = round(48 * 2.0 * math.pi / omega / dt)
    times, tips = [], []
    for _ in range(samples):
        state = sim.step(command, [0.0, 0.0], dt)
        times.append(state.time_s)
        tips.append(state.arm_tip_deflection_m)
    t = np.array(times)
    basis = np.column_stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t), np.cos(2 * omega * t),
                             np.sin(2 * omega * t)])
    coefficients = np.linalg.lstsq(basis, np.array(tips).reshape(len(t), -1), rcond=None)[0]
    first = np.hypot(coefficients[1], coefficients[2]).reshape(4, 2)
    second = np.hypot(coefficients[3], coefficients[4]).reshape(4, 2)
    return first, second


def test_carbon_arm_1rev_on_the_stand_against_the_resonance_estimate(carbon):
    """The carbon arm's lateral mode on the stand at hover (94.30 Hz, zeta 2.03 % with the aerodynamics) sits 2.5 %
    below the 1/rev (96.67 Hz): G6.3's 0.115 N rotating in the rotor plane drives it, its component across the arm
    being F sin(wt).  The SDOF estimate with k = 3 EI / L^3 (EI, L as ``xsf-sitl modes`` reports them) gives 46.2 um
    (the issue's "about 48 um"; 1.7 g at the motor); the simulation's 1/rev lateral amplitude at each arm tip agrees
    within 5 %: the SDOF leaves out the two-blade rotor's periodic coupling, which makes the response depend on
    where the heavy spot sits relative to the blades (the arms' amplitudes differ by 1.5 % between spots along and
    across the blades), the higher arm modes' share of the static tip compliance, and the coupling to the vertical
    mode 2.6 % lower; and near resonance the estimate moves 2.4 % per 0.1 % of frequency (the linearisation's is
    within 0.01 %).  Measured: 46.04 um, -0.5 % (heavy spot along the blades, rotors 1, 3) and 45.41 um, -1.9 %
    (across, rotors 2, 4).

    Vertically the in-plane force acts 3 cm above the arm's axis (the mast): the force along the arm is a tip
    moment F e, static tip deflection F e L^2 / (2 EI) = 1.5 e / L of the lateral one, through the vertical mode
    (91.81 Hz, zeta 2.82 %): 4.8 um.  That mode carries the blades' flap (13 % of its energy), which the SDOF
    leaves out: tolerance 15 % (measured +7 % and +1 %).  The 2/rev line is far below (the periodic coupling's
    sideband: 0.2 nm, under 1e-3 of the 1/rev).

    The arms are rigid in torsion here, as the SDOF's beam: their twist turns the rotor, a mast height above the arm's
    axis, sideways too (docs/model.md, "Arm torsion in flight")."""
    carbon = carbon.with_changes(arm={"torsion_modes": 0})
    omega = carbon.rotor.hover_speed_rad_s
    lin = linearise_hover(FlexibleModel(carbon, fixed_base=True), omega)
    on_arm = np.array([b == "arm1" for b in lin.bodies])
    direction = {}  # arm 1's modes by the direction its own coordinates swing in
    for m in vehicle_modes(lin):
        if m.dominant[0] == "arm1":
            direction[np.array(lin.directions)[on_arm][int(np.argmax(np.abs(m.shape[on_arm])))]] = m
    body = next(b for b in modes_report(carbon, [omega])["bodies"] if b["name"] == "arm1")
    k_lateral = 3.0 * body["EI_Nm2"]["lateral"] / body["length_m"] ** 3
    force = carbon.rotor_static_imbalance_kg_m[0] * omega**2

    def sdof(mode, static: float) -> float:
        r = omega / (2.0 * math.pi * mode.hz)
        return static / math.hypot(1.0 - r * r, 2.0 * mode.damping_ratio * r)

    lateral = sdof(direction["lateral"], force / k_lateral)
    vertical = sdof(direction["vertical"], 1.5 * carbon.rotor.mast_height_m / body["length_m"] * force / k_lateral)
    assert 2.0 * math.pi * direction["lateral"].hz < omega  # below the 1/rev, within 3 %
    assert 2.0 * math.pi * direction["lateral"].hz > 0.97 * omega
    first, second = _stand_1rev(carbon)
    print(f"1/rev arm tips: lateral {first[:, 0] * 1e6} um (SDOF {lateral * 1e6:.2f}), vertical "
          f"{first[:, 1] * 1e6} um (SDOF {vertical * 1e6:.2f}); 2/rev at most {second.max() * 1e6:.4f} um")
    np.testing.assert_allclose(first[:, 0], lateral, rtol=0.05)
    np.testing.assert_allclose(first[:, 1], vertical, rtol=0.15)
    assert second.max() < 1e-3 * first.max()


def test_balanced_rotors_give_no_1rev_line(carbon):
    """Grade 0, no couple, matched blades: nothing turns with the rotor but the two-blade rotor's own periodicity,
    which on the stand at hover has no 1/rev (its blades are identical: their loads repeat every half turn).
    Bound: 1e-3 of the G6.3 rotor's 46 um (measured 1.3 nm: the start's ring at the arm mode, decayed by e^-7,
    leaking into the fit)."""
    first, _ = _stand_1rev(carbon.with_balanced_rotors())
    print(f"balanced: 1/rev arm tips at most {first.max() * 1e9:.3f} nm")
    assert first.max() < 46e-9
