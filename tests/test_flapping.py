"""The rigid model's quasi-steady flapping (``aero.disc_loads`` with ``structure.flap_tables``) against references
written here: the closed-form flapping of a centre-spring blade (Leishman, *Principles of Helicopter Aerodynamics*,
sec. 4.6-4.9; Johnson, *Helicopter Theory*, sec. 5-4 to 5-8) and the flexible model's blades flapping in their own
modes in the same condition.

Notation of the closed forms: flap angle beta up (the equivalent blade's tip deflection q is along the rotor axis,
down: beta = -q / R for a hinged blade), azimuth psi in the direction of the blade's motion from the downstream
direction, ( )' = d/dpsi, bars: divided by Omega (rates) or Omega R (speeds), Lock number gamma = rho a c R^4 / I_b,
nu^2 = 1 + K_beta / (I_b Omega^2).
"""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from xsf_sitl.dynamics.aero import AIR_FLAP, disc_loads, induced_velocity
from xsf_sitl.dynamics.models import MODELS
from xsf_sitl.dynamics.rigid import build_rigid_tables
from xsf_sitl.dynamics.simulation import Simulation
from xsf_sitl.dynamics.structure import FlapTables, build_tables
from xsf_sitl.vehicle import find_vehicle, load_vehicle

SPEED = 600.0  # rad/s: the closed-form rotor's Omega
STATIONS = 16  # Gauss points over the closed-form blade's span [0, R]


@cache
def shipped(name: str):
    """A shipped vehicle with balanced rotors (the imbalance's 1/rev hub force would enter the fits of the flap
    loads) and its rigid model's tables (built once: the calibration takes a second or two)."""
    vehicle = load_vehicle(find_vehicle(name)).with_balanced_rotors()
    return vehicle, build_rigid_tables(vehicle, build_tables(vehicle)[0])


# ---------------------------------------------------------------- closed form: a centre-spring blade
def closed_form(nu: float, gamma: float, theta: float, lam: float, mu: float, wx: float, wy: float):
    """(beta_0, beta_1c, beta_1s) of a rigid blade hinged on the axis with a hinge spring, linear lift, uniform
    inflow lam, advance ratio mu, in a rotor frame turning at (wx, wy) (rad/s, about the in-plane axes e_1 and
    e_2; the blade at psi spans (cos psi, sin psi, 0) and turns from e_1 to e_2 at Omega about e_3 = down).

    Flap equation (Leishman eq. 4.34 with the hub rates of Johnson sec. 5-7):
        beta'' + nu^2 beta = gamma Mbar + 2 w_span,   Mbar = 1/2 int_0^1 r (theta u_T^2 - u_P u_T) dr,
        u_T = r + mu sin psi,  u_P = lam + r (beta' + w_perp),
    w_span = wx cos psi + wy sin psi (the frame's rate about the span: its Coriolis and gyroscopic flap moment
    2 I_b Omega w_span) and w_perp = -wx sin psi + wy cos psi (about the lag axis: the blade moves down with it,
    an upflow r w_perp like its own flap rate).  The term mu beta cos psi of the textbook's u_P (the radial
    airspeed normal to the flapped blade) is left out: both models keep the loads in the undeformed blade axes
    (docs/model.md, "The rigid model"); in the textbook it gives beta_1s its -4/3 mu beta_0.
    Harmonic balance to first order in mu for the 1/rev, the mu^2 of the coning kept:
        nu^2 beta_0 = gamma (theta (1 + mu^2) / 8 - lam / 6)
        (nu^2 - 1) beta_1c + gamma/8 beta_1s = -gamma/8 wy + 2 wx
        (nu^2 - 1) beta_1s - gamma/8 beta_1c = gamma/8 wx + 2 wy + gamma mu (theta / 3 - lam / 4)
    which for nu = 1 gives Leishman's beta_1c = -(8/3 theta - 2 lam) mu and the gyroscopic flapping
    beta_1c = -16/gamma wy - wx, beta_1s = 16/gamma wx - wy (Leishman eq. 4.98-4.99 in these axes), and for
    nu > 1 turns the response by atan(8 (nu^2 - 1) / gamma) (Leishman sec. 4.9)."""
    wx, wy = wx / SPEED, wy / SPEED
    b0 = gamma / nu**2 * (theta * (1.0 + mu**2) / 8.0 - lam / 6.0)
    p, g8 = nu**2 - 1.0, gamma / 8.0
    rhs = np.array([-g8 * wy + 2.0 * wx, g8 * wx + 2.0 * wy + gamma * mu * (theta / 3.0 - lam / 4.0)])
    b1c, b1s = np.linalg.solve(np.array([[p, g8], [-g8, p]]), rhs)
    return b0, b1c, b1s


def hinged_rotor(nu: float, gamma: float, theta: float):
    """Aero and flap tables of the closed form's rotor: the XSF's section (lift slope, chord, density, R) with no
    zero-lift angle, no profile drag and no stall within the test's angles, constant pitch ``theta`` at STATIONS
    Gauss points over [0, R]; the blade a hinged rigid rod on the axis: z = r beta, so with the tip deflection as
    coordinate phi = r / R, generalised mass and centrifugal stiffening I_b / R^2, gyroscopic coupling
    sum m r phi = I_b / R and a hinge spring K_beta / R^2 = (nu^2 - 1) I_b Omega^2 / R^2; I_b from gamma."""
    aero = shipped("xsf")[1].aero
    radius = aero.radius
    x, w = np.polynomial.legendre.leggauss(STATIONS)
    r, dr = 0.5 * radius * (x + 1.0), 0.5 * radius * w
    A = aero._replace(zero_lift_angle=0.0, profile_drag=0.0, stall_angle=1.0, station_r=r, station_dr=dr,
                      station_pitch=np.full(STATIONS, theta))
    i_b = aero.density * aero.lift_slope * aero.chord * radius**4 / gamma
    F = FlapTables(station_phi=r / radius, mass=i_b / radius**2, stiffness=(nu**2 - 1.0) * i_b * SPEED**2 / radius**2,
                   kg1=i_b / radius**2, damping=0.0, mxphi=i_b / radius)
    return A, F


def solved_flap(v_rel, omega, spin, inflow, A, F, iterations: int = 8):
    """The flap harmonics disc_loads converges to from zero (one Newton step per call), and its last step."""
    flap = (0.0, 0.0, 0.0)
    last = np.zeros(3)
    for _ in range(iterations):
        _, _, new, _ = disc_loads(np.asarray(v_rel, float), np.asarray(omega, float), spin, inflow, 1.0, A, F, flap)
        last = np.subtract(new, flap)
        flap = new
    return np.array(flap), last


CASES = [  # (nu, gamma, mu, wx, wy): hover, edgewise flight, pitch rate, roll rate, articulated and hingeless
    (1.0, 6.0, 0.05, 0.0, 0.0),
    (1.0, 6.0, 0.0, 0.0, 2.0),
    (1.0, 6.0, 0.0, 2.0, 0.0),
    (1.15, 6.0, 0.05, 0.0, 0.0),
    (1.15, 6.0, 0.0, 0.0, 2.0),
    (1.17, 0.8, 0.05, 1.0, 2.0),  # about the paper blade's nu and Lock number (docs/model.md)
]


@pytest.mark.parametrize("nu, gamma, mu, wx, wy", CASES)
def test_flapping_matches_the_closed_form(nu, gamma, mu, wx, wy):
    """Coning and 1/rev flapping against ``closed_form`` at theta = 0.08 rad, lam = 0.02 (uniform inflow held).

    Tolerance: coning and the 1/rev (against the largest 1/rev angle) 1 %.  Error budget: the closed form's small
    inflow angles (phi = u_P / u_T; the code uses the exact atan2 and U = sqrt(u_T^2 + u_P^2): about phi^2 / 2,
    0.3 % where the flap moment is made, more towards the root), its first order in mu for the 1/rev (mu^2 =
    0.25 %) and the 2/rev the code keeps (it feeds back into the 1/rev at mu^2).  Measured: coning within 0.5 %,
    1/rev within 0.4 %.  The Newton iteration converges to 1e-12 of the flapping in 8 calls (quadratic: the
    aerodynamics is nearly linear in the flap)."""
    theta, lam = 0.08, 0.02
    A, F = hinged_rotor(nu, gamma, theta)
    tip_speed = SPEED * A.radius
    flap, last = solved_flap((-mu * tip_speed, 0.0, 0.0), (wx, wy, 0.0), SPEED, lam * tip_speed, A, F)
    beta = -flap / A.radius
    b0, b1c, b1s = closed_form(nu, gamma, theta, lam, mu, wx, wy)
    assert np.max(np.abs(last)) < 1e-12 * np.max(np.abs(flap))
    assert beta[0] == pytest.approx(b0, rel=0.01)
    scale = max(abs(b1c), abs(b1s))
    assert abs(beta[1] - b1c) < 0.01 * scale and abs(beta[2] - b1s) < 0.01 * scale, (beta, (b0, b1c, b1s))


@pytest.mark.parametrize("wx, wy", [(0.0, 0.0), (0.7, 1.3)])
def test_clockwise_rotor_flaps_as_the_mirror_image(wx, wy):
    """A rotor turning the other way (spin rate -Omega) is the closed form's seen in a mirror through the e_1-e_3
    plane, which maps the edgewise flow along e_1 to itself and the frame's rate (wx, wy, 0) (a pseudovector) to
    (-wx, wy, 0): the same coning and beta_1c, beta_1s of opposite sign (exact up to rounding: the 8 disc azimuths
    are symmetric about e_1)."""
    A, F = hinged_rotor(1.15, 6.0, 0.08)
    v = (-0.05 * SPEED * A.radius, 0.0, 0.0)
    ccw, _ = solved_flap(v, (wx, wy, 0.0), SPEED, 0.02 * SPEED * A.radius, A, F)
    cw, _ = solved_flap(v, (-wx, wy, 0.0), -SPEED, 0.02 * SPEED * A.radius, A, F)
    np.testing.assert_allclose(cw, ccw * np.array([1.0, 1.0, -1.0]), rtol=1e-9, atol=1e-12 * abs(ccw[0]))


# ---------------------------------------------------------------- hover: coning only, k_L and k_D unchanged
@pytest.mark.parametrize("vehicle_name", ["xsf", "xsf_carbon"])
def test_hover_flaps_in_coning_only_and_keeps_k_l_and_k_d(vehicle_name):
    """In hover (no wind, no body rate) at the momentum inflow of k_L w^2: the flapping is coning only (1/rev
    below 1e-12 of it: the 8 azimuths see the same air) and thrust and torque stay k_L w^2 and k_D w^2 to 1e-9
    (the calibration holds them to 1e-12 on unflapped blades; steady coning does not change the air the stations
    meet).  The coning's sign: up (q_0 < 0), 1-3 mm of tip deflection (docs/model.md)."""
    vehicle, T = shipped(vehicle_name)
    w = vehicle.rotor.hover_speed_rad_s
    thrust, torque = vehicle.rotor.lift_coefficient_n_s2 * w**2, vehicle.rotor.drag_coefficient_nm_s2 * w**2
    v_h = math.sqrt(thrust / (2.0 * T.aero.density * T.aero.disc_area))
    flap, _ = solved_flap((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), w, v_h, T.aero, T.flap)
    force, moment, _, _ = disc_loads(np.zeros(3), np.zeros(3), w, v_h, 1.0, T.aero, T.flap, tuple(flap))
    assert -3e-3 < flap[0] < -1e-3
    assert np.max(np.abs(flap[1:])) < 1e-12 * abs(flap[0])
    assert -force[2] == pytest.approx(thrust, rel=1e-9)
    assert -moment[2] == pytest.approx(torque, rel=1e-9)


# ---------------------------------------------------------------- against the flexible model's blades
@cache
def one_way_stand(name: str) -> object:
    """The vehicle with rigid arms and all four rotors clockwise: on the test stand the four rotors then see the
    same air in their own axes, so the body's load is four times one rotor's (plus the body drag), and the arms do
    not tilt the discs, in bending or twist (what is left of the flexible model is its blades); balanced rotors (no
    1/rev hub force)."""
    v = load_vehicle(find_vehicle(name)).with_balanced_rotors()
    return v.with_changes(rotors=tuple(replace(r, spin="cw") for r in v.rotors),
                         arm={"modes": 0, "damping_ratio": (), "torsion_modes": 0})


def first_harmonics(psi, values) -> np.ndarray:
    """(q_0, q_1c, q_1s) of the least-squares fit q_0 + q_1c cos psi + q_1s sin psi to samples at azimuths psi."""
    psi = np.asarray(psi)
    basis = np.column_stack([np.ones(psi.size), np.cos(psi), np.sin(psi)])
    return np.linalg.lstsq(basis, np.asarray(values), rcond=None)[0]


@cache
def stand_models(vehicle, model: str):
    """The model on the stand and the same free and without gravity (whose equations give the stand's load)."""
    return MODELS[model](vehicle, fixed_base=True), MODELS[model](vehicle, gravity=False)


def rotor_loads(vehicle, model: str, wind: float, settle_s: float = 0.2):
    """One rotor's mean load [force (3), hub moment about its centre (3)] (body axes) and rotor 2's flap harmonics
    (q_0, q_1c, q_1s; rotor 2 along body x, so its axes are the body's) on the stand in an edgewise wind along x.

    The load on the held body is its equations' generalised force less the flexible coordinates' inertia,
    f[0:6] - M[0:6, q] qddot (the stand supplies the rest), in a copy without gravity, averaged over two
    revolutions after ``settle_s`` (the flap and lag modes decay by e^-6 in 0.2 s); less the body drag, over
    four, less the rotor force's moment about O_c (the rotor centres' mean is (0, 0, -mast)).  Flexible: the
    harmonics fitted to blade 2a's tip flap deflection over the two revolutions; rigid: its quasi-steady solution."""
    stand, free = stand_models(vehicle, model)
    sim = Simulation(vehicle, stand, on_ground=False)
    sim.context.wind_ned_m_s[:] = (wind, 0.0, 0.0)
    w = vehicle.rotor.hover_speed_rad_s
    sim.set_state(position_ned_m=[0.0, 0.0, -100.0], rotor_speed_rad_s=[w] * 4)
    command = list(sim.context.command[:4])
    sim.step(command, [0.0, 0.0], sim.step_s * round(settle_s / sim.step_s))
    lay = sim.system.layout
    n = round(2 * 2.0 * math.pi / w / sim.step_s)
    loads, tip, psi = [], [], []
    for _ in range(n):
        sim.step(command, [0.0, 0.0], sim.step_s)
        c = sim.context.copy()
        eq = free.assemble(c)
        loads.append(eq.rhs[:6] - eq.mass[:6, 6:] @ c.a[6:])
        if lay.blade_modes:
            o = 1 + lay.blade(1, 0) + lay.blade_lag_modes  # x index: 7 + (generalised index - 6)
            tip.append(c.x[o:o + lay.blade_modes].sum())  # every flap shape is 1 at the tip
            psi.append(c.rotor[1, 2])
    load = np.mean(loads, axis=0) / 4.0
    air = free.tables.aero
    v_rel = -sim.context.wind_ned_m_s
    load[:3] -= -0.5 * air.density * np.linalg.norm(v_rel) * air.body_drag_area * v_rel / 4.0
    load[3:] -= np.cross((0.0, 0.0, -vehicle.rotor.mast_height_m), load[:3])
    if lay.blade_modes:
        flap = first_harmonics(psi, tip)
    else:
        flap = sim.context.aero[1, AIR_FLAP:AIR_FLAP + 3].copy()
    return load, flap


@pytest.mark.parametrize("name, wind, tol_load, tol_flap", [
    ("xsf_carbon", 2.0, 0.005, 0.005),
    ("xsf_carbon", 5.0, 0.005, 0.005),
    ("xsf", 2.0, 0.01, 0.01),
    ("xsf", 5.0, 0.01, 0.01),
])
def test_edgewise_loads_and_flapping_match_the_flexible_blades(name, wind, tol_load, tol_flap):
    """Edgewise wind of 2 and 5 m/s (mu 0.03-0.07) at the hover speed: the rigid model's per-rotor H-force, side
    force, thrust, hub moments and torque and its flapping against the flexible model's (``rotor_loads``).

    Tolerances: each in-plane force within ``tol_load`` of the H-force (the side force is 0.06-0.15 of it), each
    hub moment within ``tol_load`` of the in-plane hub moment, thrust and torque within ``tol_load`` of themselves;
    the 1/rev flap within ``tol_flap`` of its amplitude; the coning within 2 %.  xsf_carbon keeps one flap mode, so
    the equivalent blade is that mode and what differs is the lag mode, the two-blade rotor's 2/rev, the blade's
    weight (1.3 % of the coning, which the quasi-steady blade leaves out) and the settling left after 0.2 s:
    measured loads within 0.2 %, 1/rev flap 0.07 %, coning 1.3 %; 0.5 % allowed.  The paper blade keeps two flap
    modes and the equivalent blade is their first rotating mode at the hover speed: measured loads within 0.4 %,
    1/rev flap 0.4 %, coning 0.4 %; 1 % allowed (the second mode's share of the response)."""
    vehicle = one_way_stand(name)
    flex, flex_flap = rotor_loads(vehicle, "flexible", wind)
    rigid, rigid_flap = rotor_loads(vehicle, "rigid", wind)
    h = abs(flex[0])
    assert abs(rigid[0] - flex[0]) < tol_load * h  # H-force
    assert abs(rigid[1] - flex[1]) < tol_load * h  # side force
    assert rigid[2] == pytest.approx(flex[2], rel=tol_load)  # thrust
    moment = np.hypot(flex[3], flex[4])
    assert abs(rigid[3] - flex[3]) < tol_load * moment and abs(rigid[4] - flex[4]) < tol_load * moment
    assert rigid[5] == pytest.approx(flex[5], rel=tol_load)  # torque
    amplitude = np.hypot(flex_flap[1], flex_flap[2])
    assert np.max(np.abs(rigid_flap[1:] - flex_flap[1:])) < tol_flap * amplitude, (rigid_flap, flex_flap)
    assert rigid_flap[0] == pytest.approx(flex_flap[0], rel=0.02)


def test_flapping_changes_the_rotor_loads_in_edgewise_flight():
    """Control for the test above: the same rotor on unflapped blades (zero flap shape) misses the flexible
    blades' side force and pitching moment (zero, against 8 % of the H-force and 12 % of the rolling moment at
    5 m/s) and is 1.3 % off on the H-force -- so the agreement there is the flapping's."""
    vehicle, T = shipped("xsf_carbon")
    w = vehicle.rotor.hover_speed_rad_s
    rigid_blades = T.flap._replace(station_phi=np.zeros_like(T.flap.station_phi))
    results = []
    for F in (T.flap, rigid_blades):
        inflow, flap = 0.0, (0.0, 0.0, 0.0)
        for _ in range(60):  # thrust, inflow and flapping together
            force, moment, flap, _ = disc_loads(np.array([5.0, 0.0, 0.0]), np.zeros(3), w, inflow, 1.0, T.aero, F, flap)
            inflow = 0.5 * inflow + 0.5 * induced_velocity(-force[2], 0.0, 5.0, T.aero)
        results.append((np.array(force), np.array(moment)))
    (f1, m1), (f0, m0) = results
    assert abs(f0[1]) < 1e-12 and abs(m0[1]) < 1e-12
    assert abs(f1[1]) > 0.05 * abs(f1[0]) and abs(m1[1]) > 0.08 * abs(m1[0])


def test_gyroscopic_flapping_of_a_swivelling_rotor_matches_the_flexible_blades():
    """Rotor 1 swivelling at a constant 100 deg/s (its frame turning about e_1 at 1.75 rad/s, 2.9e-3 of the spin),
    on the stand in still air, no gravity: its blades flap at 1/rev by the gyroscopic and Coriolis moment
    2 s w_span mxphi (the closed form's 2 w_span; about 0.9 mm at the tip for xsf_carbon's blade, half the
    coning) and by the upflow of the swivel rate.  The rigid model's quasi-steady flapping against the flexible
    blade 1a's, fitted over two revolutions after 0.2 s at the constant rate (the servo travels +60 to -60 deg).
    The rotor centre, 3 cm above the swivel axis, swings at 5 cm/s: an edgewise flow that flaps the blade by 1 %
    of this (both models have it).  Tolerance 0.5 % of the 1/rev amplitude and of the coning (the flexible
    blade's lag mode, the two-blade rotor's 2/rev, the swivel turning by 4 deg over the fit); measured 0.13 % and
    0.01 % (no gravity: no blade weight).  xsf_carbon with rigid arms (their bending and twist would turn the disc
    too)."""
    v = load_vehicle(find_vehicle("xsf_carbon")).with_balanced_rotors()
    vehicle = v.with_changes(arm={"modes": 0, "damping_ratio": (), "torsion_modes": 0},
                             rotor={"swivel_max_deg": 60.0, "swivel_rate_max_deg_s": 100.0})
    w = vehicle.rotor.hover_speed_rad_s
    results = {}
    for model in ("flexible", "rigid"):
        sim = Simulation(vehicle, MODELS[model](vehicle, fixed_base=True, gravity=False), on_ground=False)
        sim.context.rotor[:, 3] = math.radians(60.0)  # flexible.R_SWIVEL: at +60 deg; command 1 takes rotor 1 to -60
        sim.set_state(position_ned_m=[0.0, 0.0, -100.0], rotor_speed_rad_s=[w] * 4)
        command = list(sim.context.command[:4])
        sim.step(command, [1.0, 1.0], sim.step_s * round(0.2 / sim.step_s))
        assert sim.context.rotor[0, 4] == pytest.approx(math.radians(-100.0), rel=1e-9)  # at the rate limit
        lay = sim.system.layout
        if not lay.blade_modes:
            results[model] = sim.context.aero[0, AIR_FLAP:AIR_FLAP + 3].copy()
            continue
        n = round(2 * 2.0 * math.pi / w / sim.step_s)
        o = 1 + lay.blade(0, 0) + lay.blade_lag_modes
        tip, psi = [], []
        for _ in range(n):
            sim.step(command, [1.0, 1.0], sim.step_s)
            tip.append(sim.context.x[o])
            psi.append(sim.context.rotor[0, 2])
        results[model] = first_harmonics(psi, tip)
    flex, rigid = results["flexible"], results["rigid"]
    amplitude = np.hypot(flex[1], flex[2])
    assert amplitude > 0.3 * abs(flex[0])  # the gyroscopic flapping is there
    assert np.max(np.abs(rigid[1:] - flex[1:])) < 0.005 * amplitude, (rigid, flex)
    assert rigid[0] == pytest.approx(flex[0], rel=0.005)
