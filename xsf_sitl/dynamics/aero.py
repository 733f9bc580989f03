"""Rotor aerodynamics shared by both models: blade-element sections, induced inflow, ground effect, body drag.

Blade element (paper eq. 38; Leishman, *Principles of Helicopter Aerodynamics*, ch. 3): a section of chord c at
radius r sees the air at (u_t, u_p) -- u_t against the blade's motion (~ Omega r), u_p through the disc along the
rotor axis (down: induced + climb + wind - the station's own flap velocity).  With U^2 = u_t^2 + u_p^2, inflow angle
phi = atan2(u_p, u_t) and angle of attack alpha = theta(r) - phi (pitch theta = collective + linear twist), the
force per unit span is

    f_t = 1/2 rho c U (-C_L u_p - C_D u_t)     along the blade's motion   (lift tilted back + profile drag)
    f_n = 1/2 rho c U (-k_ge C_L u_t + C_D u_p) along the rotor axis       (lift up = negative: the axis is down)

Section polar, bounded post-stall model: attached C_L = a (alpha - alpha_0), C_D = C_d0 for |alpha - alpha_0| <=
alpha_s; over the next ``stall_blend`` radians a smoothstep blends to the flat plate C_L = sin 2 alpha_e,
C_D = C_d0 + 2 sin^2 alpha_e (alpha_e = alpha - alpha_0, wrapped to (-pi, pi]: reversed flow is a flat plate too),
so |C_L| <= max(a (alpha_s + blend), 1) and C_D <= C_d0 + 2 at any angle (Hoerner's flat plate: C_D(90 deg) ~ 2).

Induced inflow, uniform over each disc (momentum theory): v_h^2 = |T| / (2 rho A).  Climb or forward flight:
Glauert's v = v_h^2 / sqrt(V_ip^2 + (V_c + v)^2) (V_c: the air's speed through the disc along the axis, positive
down as in a climb; V_ip its in-plane speed), solved by Newton from above (its largest root).  Axial descent
(x = V_c / v_h < 0): Young's linear fit of the measured vortex-ring inflow (Young 1978, in Leishman sec. 2.14 and
Johnson, *Rotorcraft Aeromechanics* sec. 4.1) v / v_h = 1 - x for -1.5 <= x < 0, 7 + 3x for -2 <= x < -1.5, and
the windmill-brake root v / v_h = -x/2 - sqrt(x^2/4 - 1) below -2: continuous, at most 2.5 v_h.  It is faded into
Glauert's solution by w = min(1, -2x) exp(-(V_ip / v_h)^2), so edgewise flight leaves the vortex ring.
Dynamic inflow (Pitt & Peters 1981, uniform mode): dv/dt = (v_qs - v) / tau, tau = 0.849 R / (4 V_T),
V_T = sqrt(V_ip^2 + (V_c + v)^2) (the mass-flow speed; 0.849 / (4 lambda Omega) in hover), V_T at least
INFLOW_MIN_MASS_FLOW_M_S; advanced exactly over each step after it (``relax_inflow``), the loads of a step use the
inflow at its start.  The wake of one rotor on another is out of scope.

Ground effect (Cheeseman & Bennett 1955): the section lift is multiplied by k_ge = 1 / (1 - (R / 4z)^2), z the
rotor centre's height above the ground, at least ``ground_min_height`` (0.5 R: k_ge <= 4/3); the inflow is computed
from T / k_ge, so at a fixed rotor speed the thrust ratio is Cheeseman-Bennett's.
Body drag: F = -1/2 rho |V| diag(C_D A) V at O_c, V the central body's velocity relative to the air (body axes).

Calibration (``calibrate``): the paper gives only k_L and k_D (eq. 40) and the blade's planform; the collective
pitch and the profile drag C_d0 are solved so that hover at ``hover_speed_rad_s`` (uniform momentum inflow, the
model's own quadrature stations) gives exactly k_L w^2 thrust and k_D w^2 torque.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import generic_kernel, kernel

PITT_PETERS_TAU = 0.849 / 4.0  # tau = 0.849 / (4 lambda Omega) (Pitt & Peters 1981): tau V_T / R
INFLOW_MIN_MASS_FLOW_M_S = 1.0  # floor of V_T in tau: a stopped rotor in still air relaxes in <= 0.21 R s/m
INFLOW_SLOPE_STEP = 1e-4  # relative thrust step of the forward difference of the inflow target (``inflow_update``)
INFLOW_SLOPE_FLOOR_N = 1e-3  # its absolute floor (N), where the target's slope in the thrust is infinite (T = 0)
GLAUERT_ITERATIONS = 8  # Newton steps from above: monotone convergence, ~1e-12 relative after 6 in hover

# columns of Context.aero (4, AERO_COLUMNS): the inflow state and per-rotor outputs of the last assembly, then the
# rigid model's quasi-steady flapping (``disc_loads``: tip deflection q_0, q_1c, q_1s of its equivalent blade, m)
AIR_INFLOW, AIR_TARGET, AIR_TAU, AIR_THRUST, AIR_TORQUE = 0, 1, 2, 3, 4
AIR_FLAP = 5  # first of the three flap columns
AIR_SLOPE = 8  # S = -d(target)/d(inflow) >= 0 through the thrust: the inflow's coupling to its own target
AERO_COLUMNS = 9
DISC_AZIMUTHS = 8  # azimuths of the rigid model's disc integration (``disc_loads``)


@kernel
def polar(A):
    """The section constants of ``A`` as a tuple of floats (passes no array: no reference counting per call)."""
    return (A.lift_slope, A.zero_lift_angle, A.stall_angle, A.stall_blend, A.profile_drag, 0.5 * A.density * A.chord)


@generic_kernel
def section(alpha, P):
    """(C_L, C_D, dC_L/dalpha, dC_D/dalpha) of the bounded polar at angle of attack ``alpha`` (module docstring);
    ``A``: ``structure.AeroTables``."""
    lift_slope, zero_lift_angle, stall_angle, stall_blend, profile_drag, _ = P
    ae = alpha - zero_lift_angle
    if ae < -math.pi or ae >= math.pi:  # to [-pi, pi)
        ae -= 2.0 * math.pi * math.floor((ae + math.pi) / (2.0 * math.pi))
    s = (abs(ae) - stall_angle) / stall_blend
    if s <= 0.0:
        return lift_slope * ae, profile_drag, lift_slope, 0.0
    sn, cs = math.sin(ae), math.cos(ae)
    cl_fp = 2.0 * sn * cs
    cd_fp = profile_drag + 2.0 * sn * sn
    dcl_fp = 2.0 * (cs * cs - sn * sn)
    dcd_fp = 4.0 * sn * cs
    if s >= 1.0:
        return cl_fp, cd_fp, dcl_fp, dcd_fp
    w = s * s * (3.0 - 2.0 * s)
    dw = 6.0 * s * (1.0 - s) / stall_blend * (1.0 if ae > 0.0 else -1.0)
    cl_at = lift_slope * ae
    return ((1.0 - w) * cl_at + w * cl_fp, (1.0 - w) * profile_drag + w * cd_fp,
            (1.0 - w) * lift_slope + w * dcl_fp + dw * (cl_fp - cl_at), w * dcd_fp + dw * (cd_fp - profile_drag))


@generic_kernel
def blade_element(u_t, u_p, theta, k_ge, P):
    """Force per unit span (f_t along the blade's motion, f_n along the rotor axis, down) of a section at pitch
    ``theta`` in the relative air (u_t, u_p), and its damping derivatives c_n = df_n/du_p, c_t = -df_t/du_t, each
    at least 0 (they enter the iteration matrix only, not the loads).  Module docstring."""
    u2 = u_t * u_t + u_p * u_p
    if u2 <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    u = math.sqrt(u2)
    # inflow angle: atan2, by the cheaper atan where the section moves forward into the air (all but reversed flow)
    phi = math.atan(u_p / u_t) if u_t > 0.0 else math.atan2(u_p, u_t)
    cl, cd, dcl, dcd = section(theta - phi, P)
    cl *= k_ge
    dcl *= k_ge
    k = P[5]
    f_t = k * u * (-cl * u_p - cd * u_t)
    f_n = k * u * (-cl * u_t + cd * u_p)
    # d alpha / du_p = -u_t / U^2, d alpha / du_t = u_p / U^2, dU/du = u / U
    c_n = k * ((u_p / u) * (-cl * u_t + cd * u_p) + (dcl * u_t * u_t - dcd * u_t * u_p) / u + cd * u)
    c_t = -k * ((u_t / u) * (-cl * u_p - cd * u_t) - (dcl * u_p * u_p + dcd * u_p * u_t) / u - cd * u)
    return f_t, f_n, max(c_n, 0.0), max(c_t, 0.0)


@kernel
def ground_factor(height, A):
    """Cheeseman-Bennett thrust ratio 1 / (1 - (R / 4z)^2), z at least ``ground_min_height``."""
    z = max(height, A.ground_min_height)
    x = A.radius / (4.0 * z)
    return 1.0 / (1.0 - x * x)


@generic_kernel
def _glauert(vh2, vc, vip):
    """Largest root v of v sqrt(vip^2 + (vc + v)^2) = vh2 (Newton from v_h + max(0, -vc), where f >= vh2)."""
    v = math.sqrt(vh2) + max(0.0, -vc)
    for _ in range(GLAUERT_ITERATIONS):
        s = math.sqrt(vip * vip + (vc + v) * (vc + v))
        f = v * s - vh2
        df = s + v * (vc + v) / s
        if df <= 0.0 or f <= 1e-13 * vh2:  # converged (from above, f >= 0 up to round-off)
            break
        v -= f / df
    return v


@kernel
def _axial_descent(x):
    """Young's vortex-ring fit and the windmill-brake root, v / v_h for x = V_c / v_h < 0."""
    if x >= -1.5:
        return 1.0 - x
    if x >= -2.0:
        return 7.0 + 3.0 * x
    return -0.5 * x - math.sqrt(0.25 * x * x - 1.0)


@generic_kernel
def induced_velocity(thrust, vc, vip, A):
    """Quasi-steady uniform induced velocity (m/s, along the axis, down) of a rotor of thrust ``thrust`` (N, up)
    with the air through its disc at vc (m/s, down) and vip in its plane: module docstring."""
    sign = 1.0 if thrust >= 0.0 else -1.0
    vh2 = abs(thrust) / (2.0 * A.density * A.disc_area) if A.density > 0.0 else 0.0
    if vh2 <= 0.0:
        return 0.0
    vc = sign * vc
    v = _glauert(vh2, vc, vip)
    if vc < 0.0:
        vh = math.sqrt(vh2)
        w = min(1.0, -2.0 * vc / vh) * math.exp(-(vip / vh) ** 2)
        v = w * vh * _axial_descent(vc / vh) + (1.0 - w) * v
    return sign * v


@generic_kernel
def inflow_update(aero, j, thrust, torque, k_ge, vc, vip, A, thrust_slope=0.0):
    """Rotor j's outputs of this assembly into ``aero`` (``AIR_*`` columns): thrust, torque, the quasi-steady
    inflow target (from the thrust out of ground effect), the Pitt-Peters time constant and the coupling
    S = -d(target)/d(inflow) = -(d target / dT) ``thrust_slope`` (``thrust_slope`` = dT/d(inflow) <= 0, the blade
    elements' -sum dr df_n/du_p; S at least 0), by a forward difference of ``induced_velocity``."""
    aero[j, AIR_THRUST] = thrust
    aero[j, AIR_TORQUE] = torque
    target = induced_velocity(thrust / k_ge, vc, vip, A)
    aero[j, AIR_TARGET] = target
    vt = math.sqrt(vip * vip + (vc + aero[j, AIR_INFLOW]) ** 2)
    aero[j, AIR_TAU] = PITT_PETERS_TAU * A.radius / max(vt, INFLOW_MIN_MASS_FLOW_M_S)
    dt = INFLOW_SLOPE_STEP * max(abs(thrust), INFLOW_SLOPE_FLOOR_N)
    d_target = (induced_velocity((thrust + dt) / k_ge, vc, vip, A) - target) / dt
    aero[j, AIR_SLOPE] = max(-d_target * thrust_slope, 0.0)


@kernel
def relax_inflow(aero, h):
    """Advance each rotor's inflow state v over a step h: dv/dt = (g(v) - v) / tau, the target g depending on v
    through the thrust, linearised at the step's start (g' = -S, ``AIR_SLOPE``) and integrated exactly,

        v <- v + (g - v) (1 - exp(-(1 + S) h / tau)) / (1 + S),

    the exponential integrator of the linearised inflow dynamics (Pitt-Peters with the thrust's feedback, whose
    time constant is tau / (1 + S)); with the target held (S = 0) it is exact for a held target.  Without the
    feedback term, a step longer than tau / (1 + S) makes the update a fixed-point iteration that diverges
    (the rigid model's 1 ms step in a steep descent)."""
    for j in range(aero.shape[0]):
        tau = aero[j, AIR_TAU]
        if tau > 0.0:
            s = aero[j, AIR_SLOPE]
            aero[j, AIR_INFLOW] += ((aero[j, AIR_TARGET] - aero[j, AIR_INFLOW])
                                    * (1.0 - math.exp(-(1.0 + s) * h / tau)) / (1.0 + s))


@kernel
def body_drag(v_rel, A):
    """Parasitic drag (body axes, N) of the central body and arms moving at ``v_rel`` through the air."""
    speed = math.sqrt(v_rel[0] ** 2 + v_rel[1] ** 2 + v_rel[2] ** 2)
    k = -0.5 * A.density * speed
    cda = A.body_drag_area
    return (k * cda[0] * v_rel[0], k * cda[1] * v_rel[1], k * cda[2] * v_rel[2])


@kernel
def disc_loads(v_rel, omega, spin_rate, inflow, k_ge, A, F, flap):
    """Loads of one rotor whose blades flap quasi-steadily, blade elements integrated over the disc (the rigid model).

    Rotor axes (e_1, e_2 in the plane, e_3 = the axis, down), origin the rotor centre: ``v_rel`` the centre's
    velocity relative to the air, ``omega`` the rotor frame's angular velocity, ``spin_rate`` s the signed azimuth
    rate about e_3.  The blade at azimuth psi (span (cos psi, sin psi, 0)) deflects as the equivalent flap shape
    ``F`` (``structure.FlapTables``): its station i sits at rho_i = (r_i cos psi, r_i sin psi, z_i),
    z_i = phi_i q(psi), q = q_0 + q_1c cos psi + q_1s sin psi (``flap``, the tip deflection along e_3, m), moves at
    qdot = s dq/dpsi, and meets the air at u = (0, 0, inflow) - v_rel - (omega + s e_3) x rho_i - phi_i qdot e_3 (as
    the flexible model's blade does, ``flexible._blade_aero_add``: loads in the undeformed blade axes, at the
    deflected stations).  The loads are averaged over ``DISC_AZIMUTHS`` azimuths (exact for the 0-4/rev harmonics
    of a steady state); the flapping blade's inertia adds nothing to them there (its 1/rev flap acceleration
    cancels the centrifugal moment of its deflection, sum m r phi (qddot + s^2 q) = s^2 q_0 mxphi on every blade).

    Flap equation of the equivalent blade (the flexible blade's, one shape, hub not accelerating):

        M qddot + C qdot + (K + (s + omega_3)^2 K_g1) q = sum_i phi_i f_n,i dr_i - mxphi omega_span (2 s + omega_3)

    (f_n the section load along e_3, omega_span = omega . span: the rotor frame's rate about the blade's span,
    whose gyroscopic and Coriolis acceleration 2 s omega_span r flaps the blade).  Its harmonic balance at 0 and
    1/rev, R(q_0, q_1c, q_1s) = 0, is advanced by one Newton step from ``flap`` with the aerodynamic damping
    D(psi) = sum_i phi_i^2 dr_i df_n/du_p in the 3 x 3 Jacobian: the loads are those at ``flap``, the returned flap
    the next iterate (as the inflow, the state a step's loads use is the one at its start; in steady conditions
    the iterate converges quadratically).  Returns (force (3), moment about the centre (3), rotor axes, on the
    rotor; the next flap (q_0, q_1c, q_1s); the thrust's slope in the inflow dT/dv = -sum dr df_n/du_p, for
    ``inflow_update``)."""
    n_az = DISC_AZIMUTHS
    P = polar(A)
    sgn = 1.0 if spin_rate >= 0.0 else -1.0
    s = spin_rate
    q0, qc, qs = flap
    fx = fy = fz = mx = my = mz = 0.0
    g0 = gc = gs = 0.0  # the modal force's harmonics: mean, 2 x its cos and sin parts
    ds = dc = dsc = dcc = dss = 0.0  # means of D sin, D cos, D sin cos, D cos^2, D sin^2
    slope = 0.0  # dT/d(inflow) = -sum dr df_n/du_p
    wx, wy, wz = omega[0], omega[1], omega[2] + s
    share = A.blades / n_az
    phi = F.station_phi
    for a in range(n_az):
        psi = 2.0 * math.pi * (a + 0.5) / n_az
        cp, sp = math.cos(psi), math.sin(psi)
        qa = q0 + qc * cp + qs * sp
        qda = s * (qs * cp - qc * sp)
        gen = -F.mxphi * (wx * cp + wy * sp) * (s + wz)
        damp = 0.0
        for i in range(A.station_r.shape[0]):
            r = A.station_r[i]
            rx, ry = r * cp, r * sp
            z = phi[i] * qa
            # (omega x rho) with rho = (rx, ry, z), plus the flap rate
            vx = v_rel[0] + wy * z - wz * ry
            vy = v_rel[1] + wz * rx - wx * z
            vz = v_rel[2] + wx * ry - wy * rx + phi[i] * qda
            ux, uy, uz = -vx, -vy, inflow - vz
            u_t = -sgn * (-sp * ux + cp * uy)
            f_t, f_n, c_n, _ = blade_element(u_t, uz, A.station_pitch[i], k_ge, P)
            dr = A.station_dr[i]
            gen += phi[i] * f_n * dr
            damp += phi[i] * phi[i] * c_n * dr
            wgt = share * dr
            slope -= c_n * wgt
            gx = -sp * sgn * f_t * wgt
            gy = cp * sgn * f_t * wgt
            gz = f_n * wgt
            fx += gx
            fy += gy
            fz += gz
            mx += ry * gz - z * gy
            my += z * gx - rx * gz
            mz += rx * gy - ry * gx
        g0 += gen
        gc += 2.0 * gen * cp
        gs += 2.0 * gen * sp
        ds += damp * sp
        dc += damp * cp
        dsc += damp * sp * cp
        dcc += damp * cp * cp
        dss += damp * sp * sp
    g0 /= n_az
    gc /= n_az
    gs /= n_az
    ds *= s / n_az
    dc *= s / n_az
    dsc *= 2.0 * s / n_az
    dcc *= 2.0 * s / n_az
    dss *= 2.0 * s / n_az
    k_el = F.stiffness + wz * wz * F.kg1
    k_1 = k_el - F.mass * s * s  # the dynamic stiffness at 1/rev
    c_1 = F.damping * s
    # residual R and Jacobian J (rows: mean, cos, sin; columns q_0, q_1c, q_1s; dgen/dqdot = -D)
    r0 = g0 - k_el * q0
    rc = gc - k_1 * qc - c_1 * qs
    rs = gs - k_1 * qs + c_1 * qc
    j00, j01, j02 = -k_el, ds, -dc
    j11, j12 = dsc - k_1, -dcc - c_1
    j21, j22 = dss + c_1, -dsc - k_1
    det = j11 * j22 - j12 * j21
    # J d = -R (J's first column is (j00, 0, 0))
    d1 = (-rc * j22 + rs * j12) / det
    d2 = (-rs * j11 + rc * j21) / det
    d0 = (-r0 - j01 * d1 - j02 * d2) / j00
    return (fx, fy, fz), (mx, my, mz), (q0 + d0, qc + d1, qs + d2), slope


@kernel
def _station_loads(pitch, P, speed, inflow, A):
    """(thrust, torque) of one rotor's blades at rotor speed ``speed`` in the uniform axial ``inflow`` (m/s, down),
    by the blade elements at ``A``'s stations with pitch ``pitch`` and the section polar ``P``."""
    r, dr = A.station_r, A.station_dr
    thrust = torque = 0.0
    for i in range(r.shape[0]):
        f_t, f_n, _, _ = blade_element(speed * r[i], inflow, pitch[i], 1.0, P)
        thrust -= A.blades * dr[i] * f_n
        torque -= A.blades * dr[i] * f_t * r[i]
    return thrust, torque


@kernel
def hover_loads(pitch, profile_drag, speed, A):
    """(thrust, torque) of one rotor in hover at ``speed`` with uniform momentum inflow, by the blade elements at
    ``A``'s stations (``station_r``, ``station_dr``; the model's quadrature) with pitch ``pitch`` and profile drag
    ``profile_drag`` (``A``'s own ignored).  Thrust and inflow are solved together (bisection on v:
    T(v) = 2 rho A v^2)."""
    p = polar(A)
    P = (p[0], p[1], p[2], p[3], profile_drag, p[5])
    lo, hi = 0.0, speed * A.station_r[A.station_r.shape[0] - 1]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _station_loads(pitch, P, speed, mid, A)[0] > 2.0 * A.density * A.disc_area * mid * mid:
            lo = mid
        else:
            hi = mid
    return _station_loads(pitch, P, speed, 0.5 * (lo + hi), A)


def calibrate(A, twist: np.ndarray, speed: float, thrust: float, torque: float) -> tuple[np.ndarray, float]:
    """Collective pitch and profile drag C_d0 that give ``thrust`` and ``torque`` in hover at ``speed``.

    ``A``: the aero tables with ``station_r``/``station_dr`` set (pitch and C_d0 ignored); ``twist``: each station's
    pitch relative to the root.  Returns (station pitch, C_d0).  Thrust grows monotonically with the collective
    below stall: bisection; torque is nearly affine in C_d0 (the inflow moves a little with it): a secant step at the
    collective, and the two alternated until both hold to 1e-12."""
    cd0 = 0.01
    pitch = twist.copy()
    for _ in range(20):
        lo, hi = -0.2, 0.6
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if hover_loads(twist + mid, cd0, speed, A)[0] < thrust:
                lo = mid
            else:
                hi = mid
        pitch = twist + 0.5 * (lo + hi)
        q0 = hover_loads(pitch, cd0, speed, A)[1]
        q1 = hover_loads(pitch, cd0 + 0.01, speed, A)[1]
        cd0 += 0.01 * (torque - q0) / (q1 - q0)
        t, q = hover_loads(pitch, cd0, speed, A)
        if abs(t - thrust) < 1e-12 * thrust and abs(q - torque) < 1e-12 * torque:
            break
    if not (0.0 < cd0 < 0.2) or pitch.max() > 0.6 - 1e-6:
        raise ValueError(f"the rotor cannot be calibrated to k_L and k_D at hover (C_d0 {cd0:.4g}, collective at "
                         f"the root {pitch[0]:.3f} rad): check the blade planform and the aerodynamic section")
    return pitch, cd0


EDGEWISE_STEP_M_S = 0.5  # the central difference of the H-force in ``ekf2_drag_coefficients``


def ekf2_drag_coefficients(vehicle) -> tuple[float, float, float]:
    """PX4 EKF2's multirotor drag model fitted to this one: (EKF2_MCOEF in 1/s, EKF2_BCOEF_X, EKF2_BCOEF_Y in kg/m^2).

    EKF2 predicts the specific force along a body axis as -MCOEF v - rho v |v| / (2 BCOEF) for the air-relative
    velocity v along it (PX4's EKF2_MCOEF and EKF2_BCOEF_X/Y).  MCOEF: the four rotors' H-force per m/s of edgewise
    airspeed in hover, over the vehicle's mass (``disc_loads`` at the hover speed at +-``EDGEWISE_STEP_M_S``, each
    rotor's uniform inflow and quasi-steady flapping solved with its thrust out of ground effect); BCOEF =
    m / (C_D A) of the body and arms (``body_drag_area_m2``; 0 when that is zero, which PX4 reads as no bluff-body
    drag on the axis).
    """
    from .rigid import build_rigid_tables
    from .structure import build_tables

    T = build_rigid_tables(vehicle, build_tables(vehicle)[0])
    A = T.aero
    speed = vehicle.rotor.hover_speed_rad_s

    def edgewise_force(v: float) -> float:
        inflow = 0.0
        flap = (0.0, 0.0, 0.0)
        force = (0.0, 0.0, 0.0)
        for _ in range(100):  # thrust, inflow and flapping together (fixed point; the inflow settles in a few dozen)
            force, _, flap, _ = disc_loads(np.array([v, 0.0, 0.0]), np.zeros(3), speed, inflow, 1.0, A, T.flap, flap)
            inflow = 0.5 * inflow + 0.5 * induced_velocity(-force[2], 0.0, abs(v), A)
        return force[0]

    h = EDGEWISE_STEP_M_S
    drag_per_m_s = -(edgewise_force(h) - edgewise_force(-h)) / (2.0 * h)
    mass = vehicle.total_mass_kg
    cda = vehicle.aerodynamics.body_drag_area_m2
    return (len(vehicle.rotors) * drag_per_m_s / mass,
            mass / cda[0] if cda[0] > 0.0 else 0.0, mass / cda[1] if cda[1] > 0.0 else 0.0)
