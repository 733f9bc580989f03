"""Fixed-step implicit time integration: Newmark average acceleration on the rotation group.

Newmark (beta = 1/4, gamma = 1/2; the paper integrates with "a semi explicit stable Newmark method"): with the
increment vector d = h u_n + h^2 [(1/2 - beta) a_n + beta a_{n+1}],

    position_{n+1} = position_n + d[0:3]                 (inertial NED)
    attitude_{n+1} = attitude_n * exp(d[3:6] / 2)        (body-frame rotation vector: Lie-group Newmark)
    q_{n+1}        = q_n + d[6:]
    u_{n+1}        = u_n + h [(1 - gamma) a_n + gamma a_{n+1}]

and a_{n+1} found from the residual r(a) = M a - f = 0 by Newton corrections with the iteration matrix
S = M + gamma h C_t + beta h^2 K_t (structural damping, elastic plus centrifugal stiffness), which is symmetric
positive definite, so Cholesky solves it.  M, C_t, K_t and S are block arrows (each rotor's block couples only to
the 6 rigid coordinates, and inside it each blade direction only to its arm): the residual and S are formed on the
arrow only and S is solved by block Cholesky, blade directions eliminated onto their arm and the rigid block, arms
onto the rigid block (``linalg.block_arrow_solve``).  Unconditionally stable and energy-conserving for the linear part,
second order.  The prescribed rotor spin and swivel (motor and servo models, ``actuators.py``) are advanced
exactly over the step before the solve.

``newmark_steps`` is the compiled loop, generic in the model's assembly and the linear solve; ``advance`` steps a
model (``models.py``) from a context (``context.py``).
"""

from __future__ import annotations

import math

from typing import TYPE_CHECKING

import numpy as np
from .jit import generic_kernel, kernel

from .actuators import advance_rotors
from .aero import relax_inflow
from .linalg import block_arrow_solve
from .rotation import quat_mul_exp, quat_to_matrix

if TYPE_CHECKING:
    from .context import Context
    from .models import Model, Workspace

NEWMARK_BETA = 0.25
NEWMARK_GAMMA = 0.5

# return codes of run_steps
OK, NON_FINITE, NOT_POSITIVE_DEFINITE = 0, 1, 2


@generic_kernel
def _configure(x, u, a, anew, h, nq, pos, quat, vel, omega, q, qd, d):
    """State at the end of the step for the trial acceleration ``anew`` (Newmark update, see module doc)."""
    n = 6 + nq
    for i in range(n):
        d[i] = h * u[i] + h * h * ((0.5 - NEWMARK_BETA) * a[i] + NEWMARK_BETA * anew[i])
    for i in range(3):
        pos[i] = x[i] + d[i]
        vel[i] = u[i] + h * ((1.0 - NEWMARK_GAMMA) * a[i] + NEWMARK_GAMMA * anew[i])
        omega[i] = u[3 + i] + h * ((1.0 - NEWMARK_GAMMA) * a[3 + i] + NEWMARK_GAMMA * anew[3 + i])
    quat_mul_exp(x[3:7], d[3:6], quat)
    for i in range(nq):
        q[i] = x[7 + i] + d[6 + i]
        qd[i] = u[6 + i] + h * ((1.0 - NEWMARK_GAMMA) * a[6 + i] + NEWMARK_GAMMA * anew[6 + i])


@generic_kernel
def iteration_system(mass, rhs, kt, ct, d, c1, c2, n_full, nb, r, s):
    """r = f - M d and the lower triangle of S = M + c1 C_t + c2 K_t, on a block-arrow pattern only.

    Rows 0:n_full couple to everything (the 6 rigid rows; n_full = n: the whole matrix); the rotor block rows
    o:o+nb after them to those columns and to their own block.
    """
    n = rhs.shape[0]
    n0 = min(n, n_full)
    for i in range(n0):
        acc = rhs[i]
        for k in range(n):
            acc -= mass[i, k] * d[k]
        r[i] = acc
        for k in range(i + 1):
            s[i, k] = mass[i, k] + c1 * ct[i, k] + c2 * kt[i, k]
    blocks = (n - n0) // nb if nb > 0 else 0
    for b in range(blocks):
        o = n0 + b * nb
        for i in range(o, o + nb):
            acc = rhs[i]
            for k in range(n0):
                acc -= mass[i, k] * d[k]
                s[i, k] = mass[i, k] + c1 * ct[i, k] + c2 * kt[i, k]
            for k in range(o, o + nb):
                acc -= mass[i, k] * d[k]
            for k in range(o, i + 1):
                s[i, k] = mass[i, k] + c1 * ct[i, k] + c2 * kt[i, k]
            r[i] = acc


@generic_kernel
def block_arrow_iteration(mass, rhs, kt, ct, d, c1, c2, blocks, r, s):
    """One Newton correction's linear solve: r = f - M d, S = M + c1 C_t + c2 K_t on the block arrow, r <- S^-1 r
    (``linalg.block_arrow_solve``; ``blocks`` = (rotor block, arm, blade lag, blade flap) sizes).  False if S is
    not positive definite."""
    nb, n_arm, n_lag, n_flap = blocks
    iteration_system(mass, rhs, kt, ct, d, c1, c2, 6, nb, r, s)
    return block_arrow_solve(s, r, nb, n_arm, n_lag, n_flap)


@generic_kernel
def newmark_steps(assemble, iterate, tables, blocks, x, u, a, a_prev, rotor, command, wind, aero, actuator, h,
                  n_steps, n_corrections, work, scratch):
    """Advance the state (x = [pos, quat, q], u = [v_NED, omega_body, qdot], a = du/dt) by n_steps of h.

    ``assemble(pos, quat, vel, omega, q, qd, rotor, wind, aero, tables, mass, rhs, kt, ct, scratch)`` fills the model's
    system (``flexible.assemble_flexible``); ``iterate(mass, rhs, kt, ct, d, c1, c2, blocks, r, s)`` forms the
    residual r = f - M d and the iteration matrix S = M + c1 C_t + c2 K_t and overwrites r with S^-1 r
    (``block_arrow_iteration``), returning False if S is not positive definite.  Both are compiled functions,
    passed in by a model's entry kernel (``models.flexible_steps``) so that each pair compiles into one plain
    function.  ``command``: the 4 motor + 2 swivel commands held over the steps; ``wind``: the air's velocity (NED),
    held; ``aero``: the rotors' inflow states and outputs (``aero.AIR_*``; the assembly writes the outputs, the
    inflow is relaxed after each step, ``aero.relax_inflow``); ``work``: four n x n arrays
    (M, K_t, C_t, S) that are zero where the assembly does not write; ``scratch``: the assembly's workspace.
    Returns (code, steps done): code OK, NON_FINITE (state blew up) or NOT_POSITIVE_DEFINITE.
    """
    nq = x.shape[0] - 7
    n = 6 + nq
    mass, kt, ct, s = work[0], work[1], work[2], work[3]
    rhs = np.empty(n)
    anew = np.empty(n)
    d = np.empty(n)
    r = np.empty(n)
    pos = np.empty(3)
    quat = np.empty(4)
    vel = np.empty(3)
    omega = np.empty(3)
    q = np.empty(nq)
    qd = np.empty(nq)
    att = np.empty((3, 3))
    c1 = NEWMARK_GAMMA * h
    c2 = NEWMARK_BETA * h * h
    for step in range(n_steps):
        advance_rotors(rotor, command, actuator, h)
        for i in range(n):  # predictor: linear extrapolation of the acceleration
            anew[i] = 2.0 * a[i] - a_prev[i]
        for _ in range(n_corrections):
            _configure(x, u, a, anew, h, nq, pos, quat, vel, omega, q, qd, d)
            assemble(pos, quat, vel, omega, q, qd, rotor, wind, aero, tables, mass, rhs, kt, ct, scratch)
            quat_to_matrix(quat, att)
            # the kernel's translational unknown is A^T dv/dt (body components): r = f - M [A^T a_v, a_w, a_q]
            for i in range(3):
                d[i] = att[0, i] * anew[0] + att[1, i] * anew[1] + att[2, i] * anew[2]
            for i in range(3, n):
                d[i] = anew[i]
            if not iterate(mass, rhs, kt, ct, d, c1, c2, blocks, r, s):
                return NOT_POSITIVE_DEFINITE, step
            for i in range(3):
                anew[i] += att[i, 0] * r[0] + att[i, 1] * r[1] + att[i, 2] * r[2]
            for i in range(3, n):
                anew[i] += r[i]
        _configure(x, u, a, anew, h, nq, pos, quat, vel, omega, q, qd, d)
        finite = True
        for i in range(n):
            if not math.isfinite(anew[i]):
                finite = False
        if not finite:
            return NON_FINITE, step
        for i in range(3):
            x[i] = pos[i]
            u[i] = vel[i]
            u[3 + i] = omega[i]
        for i in range(4):
            x[3 + i] = quat[i]
        for i in range(nq):
            x[7 + i] = q[i]
            u[6 + i] = qd[i]
        for i in range(n):
            a_prev[i] = a[i]
            a[i] = anew[i]
        relax_inflow(aero, h)
    return OK, n_steps


def advance(model: Model, context: Context, step_s: float, n_steps: int, corrections: int = 1,
            workspace: Workspace | None = None) -> int:
    """Advance ``context`` in place by ``n_steps`` of ``step_s`` under ``model`` (``models.FlexibleModel`` or
    ``RigidModel``), its command held; ``workspace``: ``model.workspace()``, made here if not given.

    Returns the code of ``newmark_steps`` (OK, NON_FINITE, NOT_POSITIVE_DEFINITE); ``context.steps`` and
    ``context.time_s`` count the steps done (on a failure: those before the failed one, whose state is kept).
    """
    work = workspace if workspace is not None else model.workspace()
    args = (model.tables, model.blocks, context.x, context.u, context.a, context.a_prev, context.rotor,
            context.command, context.wind_ned_m_s, context.aero, model.actuator, step_s, n_steps, corrections,
            work.matrices, work.scratch)
    kernel = model.steps_kernel
    if model.steps_entry is None:  # numba's dispatch: compiles, or loads from the cache
        code, done = kernel(*args)
        # the compiled function for these argument types, called directly from now on: the dispatcher's typeof of
        # the tables' ~40 arrays costs more than a step (the types of a model's arguments never change)
        model.steps_entry = kernel.get_overload(tuple(kernel.typeof_pyval(a) for a in args))
    else:
        code, done = model.steps_entry(*args)
    context.steps += done
    context.time_s = context.steps * step_s
    return code
