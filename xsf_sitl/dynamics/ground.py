"""Ground contact of the airframe: points fixed to the central body meet the plane z_NED = 0.

The points are the landing-gear feet and the airframe's other contact points (arm tips, rotor disc rims, the top
of the body: ``Vehicle.contact_points_m``), at their undeformed positions in body axes, so that a vehicle that
flips or falls on its side rests on its airframe (docs/model.md, "Ground contact").  Every point has the same law:

Normal force N = k d + c d' for penetration d > 0 (zero when that would pull), friction F_t = -mu N v_t /
sqrt(|v_t|^2 + v_reg^2): Coulomb above the regularisation speed v_reg, viscous below, so the force is smooth and
the implicit integrator converges.  Forces act at the points and enter the body's generalised forces (F, s x F).

The contact's stiffness k and damping (c normal, mu N / sqrt(|v_t|^2 + v_reg^2) tangential: the regularised
friction is a stiff viscous damper at low slip speed) are added to the iteration matrix through the point's
Jacobian J = [I, -[s]x] (body components): K_t += J^T A^T diag(0, 0, k) A J, C_t += J^T A^T diag(c_t, c_t, c) A J,
so that a rigid model with a 1 ms step stays stable on the ground.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import generic_kernel, kernel

from .rotation import cross


@generic_kernel
def ground_contact(pos, vel, omega, att, gear, rhs, kt, ct, tmp, fb, v):
    """The feet, then the other contact points, on the ground plane z_NED = 0 (``_point_contact`` for each point
    below it).

    ``gear``: ``structure.GroundTables``."""
    for points in (gear.feet, gear.airframe):
        for i in range(points.shape[0]):
            sf = (points[i, 0], points[i, 1], points[i, 2])
            depth = pos[2] + att[2, 0] * sf[0] + att[2, 1] * sf[1] + att[2, 2] * sf[2]
            if depth > 0.0:
                _point_contact(sf, depth, pos, vel, omega, att, gear, rhs, kt, ct, tmp, fb, v)


@kernel
def _point_contact(sf, depth, pos, vel, omega, att, gear, rhs, kt, ct, tmp, fb, v):
    """One point ``sf`` (body axes) ``depth`` below the ground: spring-damper normal force, regularised Coulomb
    friction, added to the body's generalised forces ``rhs`` and to the iteration matrices ``kt``, ``ct`` (module
    docstring)."""
    k, c, mu, vreg = gear.stiffness, gear.damping, gear.friction, gear.friction_speed
    cross(omega, sf, tmp)
    for r in range(3):
        v[r] = vel[r] + att[r, 0] * tmp[0] + att[r, 1] * tmp[1] + att[r, 2] * tmp[2]
    normal = k * depth + c * v[2]
    if normal <= 0.0:
        return
    scale = mu * normal / math.sqrt(v[0] * v[0] + v[1] * v[1] + vreg * vreg)
    fx, fy, fz = -scale * v[0], -scale * v[1], -normal
    for r in range(3):  # body components A^T F
        fb[r] = att[0, r] * fx + att[1, r] * fy + att[2, r] * fz
        rhs[r] += fb[r]
    cross(sf, fb, tmp)
    for r in range(3):
        rhs[3 + r] += tmp[r]
    damping_t = mu * normal / math.sqrt(v[0] * v[0] + v[1] * v[1] + vreg * vreg)
    _add_point_matrix(att, sf, 0.0, 0.0, k, kt)
    _add_point_matrix(att, sf, damping_t, damping_t, c, ct)


@kernel
def _add_point_matrix(att, sf, dx, dy, dz, out):
    """out[0:6, 0:6] += J^T A^T diag(dx, dy, dz) A J with J = [I, -[sf]x] (a contact point's velocity Jacobian)."""
    # B = A^T diag A (3 x 3, body components)
    b = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            b[i, j] = att[0, i] * dx * att[0, j] + att[1, i] * dy * att[1, j] + att[2, i] * dz * att[2, j]
    # J = [I, S] with S = -[sf]x
    sm = np.empty((3, 3))
    sm[0, 0], sm[0, 1], sm[0, 2] = 0.0, sf[2], -sf[1]
    sm[1, 0], sm[1, 1], sm[1, 2] = -sf[2], 0.0, sf[0]
    sm[2, 0], sm[2, 1], sm[2, 2] = sf[1], -sf[0], 0.0
    for i in range(3):
        for j in range(3):
            bs = b[i, 0] * sm[0, j] + b[i, 1] * sm[1, j] + b[i, 2] * sm[2, j]  # (B S)_ij
            out[i, j] += b[i, j]
            out[i, 3 + j] += bs
            out[3 + j, i] += bs
            sbs = 0.0
            for k in range(3):
                sbs += sm[k, i] * (b[k, 0] * sm[0, j] + b[k, 1] * sm[1, j] + b[k, 2] * sm[2, j])
            out[3 + i, 3 + j] += sbs
