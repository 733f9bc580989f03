"""The plain point-by-point assembly of the flexible XSF: the reference the fast kernel is checked against.

Same equations as ``flexible.py`` (its module docstring), written the direct way: every point's partial velocities
P = [I, -[s]x, J] in body axes and M += m P^T P, f += P^T (F - m a_b), over all 136 points.  It shares the
kinematics (``flexible._tip_point``, ``_rotor_offset``, ...) with the fast kernel; only the summation differs.
Not used by the integrator; tests/test_kernels.py compares the two.
"""

from __future__ import annotations

import math

import numpy as np

from .flexible import (
    WORK_ROWS,
    ZERO3,
    _arm_perp_rate2,
    _arm_tip,
    _bias_load,
    _central_body,
    _clamp_base,
    _elastic_block,
    _matvec,
    _rotor_motion,
    _rotor_offset,
    _tip_point,
    _to_arm,
    _to_body,
)
from .ground import ground_contact
from .jit import kernel
from .rotation import quat_to_matrix
from .structure import S_ARM_LENGTH, S_FIXED_BASE, S_GRAVITY, S_KD, S_KL, S_LAG_MODES, S_MAST


@kernel
def _blade_point_load(T, i, gravity, thrust_blade, drag_blade, sgn, flap, lag):
    """Mass and external load of blade point i (paper eq. 39-40): its weight, and the blade's thrust along -flap
    (the rotor axis points down the thrust) and drag against the spin along the lag direction, distributed ~ r^2
    by the table weights; in the components of ``gravity``, ``flap`` and ``lag`` (any one frame)."""
    mi = T.blade_m[i]
    ft = thrust_blade * T.blade_thrust_w[i]
    fd = -sgn * drag_blade * T.blade_drag_w[i]
    return mi, (mi * gravity[0] - ft * flap[0] + fd * lag[0],
                mi * gravity[1] - ft * flap[1] + fd * lag[1],
                mi * gravity[2] - ft * flap[2] + fd * lag[2])


@kernel
def _arm_point(phi, q, qd, o, nam, i):
    """(lateral, vertical) deflection of arm quadrature point i and their rates; arm coordinates from q[o]."""
    lat = ver = latd = verd = 0.0
    for k in range(nam):
        ph = phi[k, i]
        lat += ph * q[o + k]
        ver += ph * q[o + nam + k]
        latd += ph * qd[o + k]
        verd += ph * qd[o + nam + k]
    return lat, ver, latd, verd


@kernel
def _blade_point(r, phi, q, qd, o, nbl, nbm, i):
    """rho = (r_i, lag deflection, flap deflection) of blade quadrature point i and its rate; the blade's nbl lag
    coordinates from q[o], then its nbm flap ones."""
    lag = flap = lagd = flapd = 0.0
    for k in range(nbl):
        lag += phi[k, i] * q[o + k]
        lagd += phi[k, i] * qd[o + k]
    for k in range(nbm):
        flap += phi[k, i] * q[o + nbl + k]
        flapd += phi[k, i] * qd[o + nbl + k]
    return (r[i], lag, flap), (0.0, lagd, flapd)


@kernel
def _rotor_axes(ru, cb, sb, cpb, spb):
    """Arm axes of a blade's lag direction R_u R_x R_z e_y (increasing azimuth), of its span axis R_u R_x R_z e_x
    and of the rotor axis R_u R_x e_z (flap direction, down when not swivelled)."""
    lag = _matvec(ru, (-spb, cb * cpb, sb * cpb))
    span = _matvec(ru, (cpb, cb * spb, sb * spb))
    flap = _matvec(ru, (0.0, -sb, cb))
    return lag, span, flap


@kernel
def _rotor_frame_rate(omega_arm, omu, ru, betad, psid, sb, cb):
    """Angular velocity of the rotor frame, arm axes: C^T omega + omega_u + R_u (betad e_x + psid R_x e_z)."""
    t = _matvec(ru, (betad, -psid * sb, psid * cb))
    return (omega_arm[0] + omu[0] + t[0], omega_arm[1] + omu[1] + t[1], omega_arm[2] + omu[2] + t[2])


@kernel
def _add_point(m, s, e, jac, cols, ncols, base, mass, rhs):
    """Add one point mass's Kane terms: M += m P^T P, f += P^T e with e = F - m a_b (body axes).

    ``cols[:ncols]`` lists the point's nonzero J columns (local to the rotor block starting at ``base``).
    """
    sx, sy, sz = s[0], s[1], s[2]
    ex, ey, ez = e[0], e[1], e[2]
    # rigid-rigid block
    mass[0, 0] += m
    mass[1, 1] += m
    mass[2, 2] += m
    mass[0, 4] += m * sz
    mass[0, 5] -= m * sy
    mass[1, 3] -= m * sz
    mass[1, 5] += m * sx
    mass[2, 3] += m * sy
    mass[2, 4] -= m * sx
    mass[4, 0] += m * sz
    mass[5, 0] -= m * sy
    mass[3, 1] -= m * sz
    mass[5, 1] += m * sx
    mass[3, 2] += m * sy
    mass[4, 2] -= m * sx
    ss = sx * sx + sy * sy + sz * sz
    mass[3, 3] += m * (ss - sx * sx)
    mass[4, 4] += m * (ss - sy * sy)
    mass[5, 5] += m * (ss - sz * sz)
    mass[3, 4] -= m * sx * sy
    mass[4, 3] -= m * sx * sy
    mass[3, 5] -= m * sx * sz
    mass[5, 3] -= m * sx * sz
    mass[4, 5] -= m * sy * sz
    mass[5, 4] -= m * sy * sz
    rhs[0] += ex
    rhs[1] += ey
    rhs[2] += ez
    rhs[3] += sy * ez - sz * ey
    rhs[4] += sz * ex - sx * ez
    rhs[5] += sx * ey - sy * ex
    for a in range(ncols):
        ca = cols[a]
        g = base + ca
        jx, jy, jz = jac[0, ca], jac[1, ca], jac[2, ca]
        mass[0, g] += m * jx
        mass[1, g] += m * jy
        mass[2, g] += m * jz
        mass[g, 0] += m * jx
        mass[g, 1] += m * jy
        mass[g, 2] += m * jz
        cx = m * (sy * jz - sz * jy)
        cy = m * (sz * jx - sx * jz)
        cz = m * (sx * jy - sy * jx)
        mass[3, g] += cx
        mass[4, g] += cy
        mass[5, g] += cz
        mass[g, 3] += cx
        mass[g, 4] += cy
        mass[g, 5] += cz
        rhs[g] += jx * ex + jy * ey + jz * ez
        for b in range(a, ncols):
            cb = cols[b]
            val = m * (jx * jac[0, cb] + jy * jac[1, cb] + jz * jac[2, cb])
            mass[g, base + cb] += val
            if b != a:
                mass[base + cb, g] += val


@kernel
def _arm_tip_columns(frame, big_w, ey1, phi_tip, dphi_tip, nam, jac):
    """J columns of the arm modes for a point at W = R_u w from the tip: dt/dq + domega_u/dqdot x W, body axes.

    Lateral mode k moves the tip by phi_k(L) along y and turns the section about z by phi_k'(L); vertical mode k
    moves it along z and turns it about the once-turned y axis ey1 = R_z e_y by -phi_k'(L).
    """
    for k in range(nam):
        a, b = phi_tip[k], dphi_tip[k]
        v = _to_body(frame, (-b * big_w[1], a + b * big_w[0], 0.0))
        for i in range(3):
            jac[i, k] = v[i]
        # a e_z - b ey1 x W
        v = _to_body(frame, (-b * (ey1[1] * big_w[2]), -b * (-ey1[0] * big_w[2]),
                             a - b * (ey1[0] * big_w[1] - ey1[1] * big_w[0])))
        for i in range(3):
            jac[i, nam + k] = v[i]


@kernel
def _carried_point(frame, root, tip, tipd, ru, omu, omub, ey1, w, wd, wb, T, nam, jac):
    """Body-axes position s, rate sd and bias acceleration sb of a point carried by the arm tip; fills the arm
    J columns.  ``w, wd, wb``: the point's offset from the tip (before the tip rotation), its rate and bias."""
    big_w, pd, pb = _tip_point(tipd, ru, omu, omub, w, wd, wb)
    p = _to_body(frame, (tip[0] + big_w[0], tip[1] + big_w[1], tip[2] + big_w[2]))
    s = (root[0] + p[0], root[1] + p[1], root[2] + p[2])
    _arm_tip_columns(frame, big_w, ey1, T.arm_phi_tip, T.arm_dphi_tip, nam, jac)
    return s, _to_body(frame, pd), _to_body(frame, pb)


@kernel
def assemble_flexible_reference(pos, quat, vel, omega, q, qd, rotor, T, mass, rhs, kt, ct, work):
    """Fill M (mass), f (rhs), the tangent stiffness kt and damping ct of the flexible XSF at one state, point by
    point (every entry of the n x n arrays is set).

    ``work`` is ``flexible.workspace(layout)`` (the same as the fast kernel's; its last rows hold the J columns of
    one point, transposed).  ``rotor`` holds, per rotor, speed, its rate, azimuth,
    swivel, swivel rate and swivel acceleration (prescribed by the motor and servo models).
    """
    jac = work[WORK_ROWS:].T
    n = mass.shape[0]
    for i in range(n):
        rhs[i] = 0.0
        for k in range(n):
            mass[i, k] = 0.0
            kt[i, k] = 0.0
            ct[i, k] = 0.0
    sc = T.scalars
    att = np.empty((3, 3))
    quat_to_matrix(quat, att)
    grav = sc[S_GRAVITY]
    g_body = (grav * att[2, 0], grav * att[2, 1], grav * att[2, 2])  # A^T (0, 0, g)
    om = (omega[0], omega[1], omega[2])
    _central_body(om, g_body, T, mass, rhs)

    nam = T.arm_phi.shape[0]
    nbm = T.blade_phi.shape[0]  # flap modes
    nbl = int(sc[S_LAG_MODES])  # lag modes
    na = 2 * nam
    nb = nbl + nbm
    nj = na + 2 * nb
    mast = sc[S_MAST]
    cols = np.arange(nj)
    for j in range(4):
        base = 6 + j * nj
        frame = T.arm_frame[j]
        root = (T.arm_root[j, 0], T.arm_root[j, 1], T.arm_root[j, 2])
        sgn = T.spin_sign[j]
        speed, psid, psidd, psi, beta, betad, betadd, cb, sbeta = _rotor_motion(rotor, j, sgn)
        for i in range(3):
            for k in range(nj):
                jac[i, k] = 0.0
        for k in range(nj):
            cols[k] = k
        # ---- arm quadrature points: p = (x, phi q_lat, phi q_vert)
        for i in range(T.arm_x.shape[0]):
            lat, ver, latd, verd = _arm_point(T.arm_phi, q, qd, base - 6, nam, i)
            for k in range(nam):
                ph = T.arm_phi[k, i]
                for r in range(3):
                    jac[r, k] = ph * frame[r, 1]
                    jac[r, nam + k] = ph * frame[r, 2]
            p = _to_body(frame, (T.arm_x[i], lat, ver))
            s = (root[0] + p[0], root[1] + p[1], root[2] + p[2])
            sd = _to_body(frame, (0.0, latd, verd))
            mi = T.arm_m[i]
            e = _bias_load(mi, s, sd, ZERO3, (mi * g_body[0], mi * g_body[1], mi * g_body[2]), om)
            _add_point(mi, s, e, jac, cols, na, base, mass, rhs)
        # ---- arm tip: deflection t and exact section rotation R_u (``flexible._arm_tip``)
        tip, tipd, ru, ey1, omu, omub = _arm_tip(T.arm_phi_tip, T.arm_dphi_tip, q, qd, base - 6, nam, sc[S_ARM_LENGTH])
        # ---- non-spinning tip masses (stator, mount)
        for i in range(T.stator_m.shape[0]):
            w = (T.stator_offset[i, 0], T.stator_offset[i, 1], T.stator_offset[i, 2])
            s, sd, sb = _carried_point(frame, root, tip, tipd, ru, omu, omub, ey1, w, ZERO3, ZERO3, T, nam, jac)
            mi = T.stator_m[i]
            e = _bias_load(mi, s, sd, sb, (mi * g_body[0], mi * g_body[1], mi * g_body[2]), om)
            _add_point(mi, s, e, jac, cols, na, base, mass, rhs)
        # ---- spinning hub ring
        cpsi, spsi = math.cos(psi), math.sin(psi)
        for i in range(T.hub_m.shape[0]):
            rho = (T.hub_offset[i, 0], T.hub_offset[i, 1], T.hub_offset[i, 2])
            w, wd, wb = _rotor_offset(rho, ZERO3, cpsi, spsi, psid, psidd, cb, sbeta, betad, betadd, mast)
            s, sd, sb = _carried_point(frame, root, tip, tipd, ru, omu, omub, ey1, w, wd, wb, T, nam, jac)
            mi = T.hub_m[i]
            e = _bias_load(mi, s, sd, sb, (mi * g_body[0], mi * g_body[1], mi * g_body[2]), om)
            _add_point(mi, s, e, jac, cols, na, base, mass, rhs)
        thrust_blade = 0.5 * sc[S_KL] * speed * speed
        drag_blade = 0.5 * sc[S_KD] * speed * speed
        om_rot = _rotor_frame_rate(_to_arm(frame, om), omu, ru, betad, psid, sbeta, cb)
        # ---- blades
        for bl in range(2):
            bbase = na + bl * nb  # local column of this blade's first coordinate
            psib = psi + math.pi * bl
            cpb, spb = math.cos(psib), math.sin(psib)
            lag_a, span, flap_a = _rotor_axes(ru, cb, sbeta, cpb, spb)
            t3 = _to_body(frame, lag_a)  # lag direction, body axes
            t4 = _to_body(frame, flap_a)  # rotor axis (thrust along -t4), body axes
            for k in range(nb):  # J columns of a blade point: the arm's, then this blade's
                cols[na + k] = bbase + k
            for i in range(T.blade_r.shape[0]):
                rho, rhod = _blade_point(T.blade_r, T.blade_phi, q, qd, base - 6 + bbase, nbl, nbm, i)
                for k in range(nbm):
                    ph = T.blade_phi[k, i]
                    for r in range(3):
                        if k < nbl:
                            jac[r, bbase + k] = ph * t3[r]
                        jac[r, bbase + nbl + k] = ph * t4[r]
                w, wd, wb = _rotor_offset(rho, rhod, cpb, spb, psid, psidd, cb, sbeta, betad, betadd, mast)
                s, sd, sb = _carried_point(frame, root, tip, tipd, ru, omu, omub, ey1, w, wd, wb, T, nam, jac)
                mi, force = _blade_point_load(T, i, g_body, thrust_blade, drag_blade, sgn, t4, t3)
                e = _bias_load(mi, s, sd, sb, force, om)
                _add_point(mi, s, e, jac, cols, na + nb, base, mass, rhs)
            # blade elasticity with centrifugal stiffening: K + w_perp^2 K_g1, w_perp from the rotor frame's rate
            ax = om_rot[0] * span[0] + om_rot[1] * span[1] + om_rot[2] * span[2]
            wperp2 = om_rot[0] ** 2 + om_rot[1] ** 2 + om_rot[2] ** 2 - ax * ax
            _elastic_block(base + bbase, nbl, T.blade_k[0], T.blade_kg, T.blade_c[0], wperp2, q, qd, kt, ct, rhs)
            _elastic_block(base + bbase + nbl, nbm, T.blade_k[1], T.blade_kg, T.blade_c[1], wperp2,
                           q, qd, kt, ct, rhs)
        # arm elasticity, stiffened by the body's rate perpendicular to the arm
        wperp2 = _arm_perp_rate2(frame, omega)
        for d in range(2):
            _elastic_block(base + d * nam, nam, T.arm_k, T.arm_kg, T.arm_c[d], wperp2, q, qd, kt, ct, rhs)
    if sc[S_FIXED_BASE] > 0.0:
        _clamp_base(mass, rhs)
        return
    ground_contact(pos, vel, omega, att, T.feet, sc, rhs, kt, ct, np.empty(3), np.empty(3), np.empty(3))
