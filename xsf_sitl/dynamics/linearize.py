"""The vehicle linearised about hover: its damped modes as it flies (free) or on a test stand (body clamped).

The model's equations M(x) udot = f(x, u, t) (``models.Equations``; the translational unknown is A^T dv/dt) are
linearised by central finite differences of whatever ``model.assemble(context)`` returns, so every load the model
has (elastic, centrifugal, gyroscopic, gravity, rotor aerodynamics with its dependence on the air's velocity and on the
induced inflow)
enters without being named here.

Trim.  The vehicle is level at rest, TRIM_ALTITUDE_M above the ground (no contact), rotors at the given speed,
swivels at zero; the modal coordinates are at their static equilibrium q0 under the loads of that speed and
azimuth (gravity, thrust, centrifugal), found by Newton iterations with the model's tangent stiffness.  A free
vehicle whose thrust does not equal its weight accelerates: the trim is then the vehicle at rest in that uniformly
accelerating frame (rigid acceleration a0, body components, from M_rr a0 = f_r), which is hover under the apparent
gravity g - a0; at the file's hover speed a0 is nearly zero (0.024 m/s^2 for the paper vehicle: the bent arms tilt
the rotor axes).  The residual linearised is

    g(x, u) = f(x, u) - M(x) [A(x)^T A0 a0_v, a0_w, 0]

about x0 = (position, attitude, q0), u0 = 0, with the perturbation of the attitude a body-frame rotation vector
(the integrator's own, ``integrator``), so that d(dx)/dt = du at u0 = 0 and

    M0 ddx'' + C dx' + K dx = 0,   K = -dg/dx,   C = -dg/du     (C includes the gyroscopic coupling of the rotors)

On the stand (``fixed_base``) the body's six coordinates are clamped and only the modal ones remain.  The rotor
states (speed, azimuth: the motor model's) are prescribed, not perturbed.

Inflow.  Each rotor's induced inflow v_j is a state of its own (``aero``: Pitt-Peters, dv/dt = (v_qs - v) / tau,
v_qs the quasi-steady value ``model.assemble`` writes to AIR_TARGET for the loads of the state it assembles, tau
its AIR_TAU), trimmed at v = v_qs.  It is linearised with the rest: the generalised forces' dependence on v
(F = dg/dv) and

    dv' = (dv_qs/dx dx + dv_qs/du du + (dv_qs/dv - I) dv) / tau      (tau at the trim; v_qs - v = 0 there)

by the same central differences (STEP_SPEED in v), so the state is z = [q, q', v] (``InflowCoupling``).  A mode
much slower than the inflow's few milliseconds (the arm mode, 9 Hz) sees the inflow follow the thrust, one much
faster (the blades' flap, 114 Hz) sees it nearly frozen; the linearisation has both.  Eigenvectors carried by the
inflow (participation, ``INFLOW_SHARE``) are its own lags, not structural modes, and are not reported; the rigid
model has inflow states and no flexible coordinates.

Periodicity.  Each two-blade rotor makes the coefficients periodic in its azimuth, period one revolution.  The blade
coordinates turn with the rotor, so their coupling to the arms and the body varies at 1/rev: averaging M, C and K
over a revolution would remove it (on the stand at hover it puts the arm mode at 9.42 Hz where the simulation rings
at 8.81 Hz).  The vehicle's modes are therefore those of Floquet theory (``floquet_modes``) over AZIMUTH_SAMPLES
samples of a revolution, every rotor advanced by its own spin direction, each sample at its own quasi-static
trim.  Averaged matrices serve one component alone (``component_damping``), whose coefficients vary at 2/rev at
most.  With the rotors stopped the system is time-invariant: one sample at the context's azimuths.

Modes.  Each oscillatory structural mode is reported with its damped frequency w_d / 2 pi (what a free decay and a notch filter
see), its damping ratio zeta = -Re(lambda) / |lambda| and its dominant bodies by modal kinetic energy share: body
b's share of the mode shape v (its mechanical part) is Re(v_b^H (M0 v)_b) / Re(v^H M0 v), summed over b's coordinates (the central
body's six are "body"; for the periodic system summed over the harmonics of the Floquet eigenvector).  Modes with
w_d / 2 pi below ``MIN_MODE_HZ`` are the free vehicle's rigid-body motions (zero-frequency without control) and
are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.linalg

from .aero import AIR_INFLOW, AIR_TARGET, AIR_TAU
from .context import Context
from .flexible import R_AZIMUTH, R_SPEED
from .models import FlexibleModel, Model
from .structure import body_directions
from .rotation import quat_mul_exp, quat_to_matrix
from ..vehicle import Vehicle

AZIMUTH_SAMPLES = 64  # azimuth samples per revolution of the Floquet monodromy matrix (128: within 0.01 % in Hz)
TRIM_ALTITUDE_M = 100.0  # above the ground: no contact
STEP_COORDINATE = 1e-6  # central-difference step for positions (m), angles (rad) and modal coordinates (m)
STEP_SPEED = 1e-6  # for velocities (m/s, rad/s)
MIN_MODE_HZ = 0.5  # slower modes are the free vehicle's rigid-body motions
DOMINANT_SHARE = 0.8  # the dominant bodies: the fewest whose kinetic energy shares reach this fraction
TRIM_ITERATIONS = 200
FLOQUET_SUBSTEPS = 4  # trapezoidal steps per azimuth sample in the monodromy matrix
AVERAGE_SAMPLES = 8  # azimuth samples of the averaged matrices of the component modes (exact to the 7th harmonic)
INFLOW_SHARE = 0.5  # an eigenvector whose inflow states have this share of its participation is an inflow mode


@dataclass(frozen=True)
class InflowCoupling:
    """The rotors' induced inflow v (one per rotor) in the linearisation (module docstring, "Inflow"):

        M0 q'' + C q' + K q = force v,     v' = position q + rate q' + relax v

    ``force`` (n, r): dg/dv; ``position``, ``rate`` (r, n): dv_qs/dx / tau, dv_qs/du / tau; ``relax`` (r, r):
    (dv_qs/dv - I) / tau (tau per row: each rotor's Pitt-Peters time constant at the trim)."""

    force: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    relax: np.ndarray

    def select(self, coordinates: Sequence[int], rotors: Sequence[int]) -> InflowCoupling:
        """The coupling of the given coordinates and rotors only (the others held at their trim)."""
        q, r = np.asarray(coordinates, dtype=int), np.asarray(rotors, dtype=int)
        return InflowCoupling(self.force[np.ix_(q, r)], self.position[np.ix_(r, q)], self.rate[np.ix_(r, q)],
                              self.relax[np.ix_(r, r)])


@dataclass(frozen=True)
class Linearisation:
    """M0 q'' + C q' + K q = F v, v' = G_x q + G_u q' + G_v v over the free coordinates and the rotors' inflow of a
    trimmed vehicle (module docstring).

    ``samples``: (M, C, K, InflowCoupling) at the azimuth samples of a revolution (midpoints of equal intervals,
    from azimuth 0); ``mass``, ``damping``, ``stiffness``, ``inflow``: their averages (the one sample itself with
    the rotors stopped).

    ``coordinates``: indices of the free generalised coordinates (all 6 + modal free, modal only on the stand);
    ``bodies``: their owner, "body" or the flexible body's name (``structure.body_names``), one per coordinate;
    ``directions``: the body's direction ("rigid", "lateral", "vertical", "torsion", "lag", "flap"), one per
    coordinate;
    ``rotors``: the rotor (0-3) whose arm or blade the coordinate belongs to, -1 for the body's.
    """

    rotor_speed_rad_s: float
    fixed_base: bool
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    inflow: InflowCoupling
    samples: tuple[tuple[np.ndarray, np.ndarray, np.ndarray, InflowCoupling], ...]
    coordinates: np.ndarray
    bodies: tuple[str, ...]
    directions: tuple[str, ...]
    rotors: tuple[int, ...]


@dataclass(frozen=True)
class VehicleMode:
    """One damped mode: damped frequency (Hz), damping ratio, kinetic energy share by body, dominant bodies
    (largest share first), the eigenvalue, the displacement shape over the linearisation's coordinates (of the
    dominant harmonic for a periodic system) and ``state``, the eigenvector [dx, du, dv] at azimuth 0 (dv: the
    rotors' inflow; what starts the vehicle in this mode)."""

    hz: float
    damping_ratio: float
    energy_share: dict[str, float]
    dominant: tuple[str, ...]
    eigenvalue: complex
    shape: np.ndarray
    state: np.ndarray


def hover_context(model: Model, rotor_speed_rad_s: float, azimuth_rad: float = 0.0) -> Context:
    """A context of ``model`` level at rest TRIM_ALTITUDE_M above the ground, undeformed, every rotor at
    ``rotor_speed_rad_s`` and at azimuth spin_sign_j * ``azimuth_rad``."""
    if not (rotor_speed_rad_s >= 0.0 and math.isfinite(rotor_speed_rad_s)):
        raise ValueError(f"rotor speed must be a finite speed >= 0 rad/s, got {rotor_speed_rad_s}")
    context = model.new_context()
    context.x[2] = -TRIM_ALTITUDE_M
    context.rotor[:, R_SPEED] = rotor_speed_rad_s
    context.rotor[:, R_AZIMUTH] = np.asarray(model.tables.spin_sign, dtype=float) * azimuth_rad
    return context


def trim(model: Model, context: Context) -> np.ndarray:
    """Put the context's modal coordinates at static equilibrium (no modal acceleration) and each rotor's induced
    inflow at its quasi-steady value for the thrust it makes there, and return the rigid acceleration a0 (6, body
    components) that goes with it: the fixed point of M_rr a0 = f_r(q), K_t,qq dq = f_q(q) - M_qr a0 (the model's
    tangent stiffness K_t as Newton matrix) and v = v_qs(T(v)) (half steps: the thrust falls as the inflow rises).
    The linearisation perturbs the inflow about this value (``linearise_at``)."""
    nq = model.layout.flexible_dofs
    for _ in range(TRIM_ITERATIONS):
        eq = model.assemble(context)  # writes each rotor's quasi-steady inflow target into context.aero
        a0 = np.linalg.solve(eq.mass[:6, :6], eq.rhs[:6])
        inflow_step = 0.5 * (context.aero[:, AIR_TARGET] - context.aero[:, AIR_INFLOW])
        context.aero[:, AIR_INFLOW] += inflow_step
        dq = np.linalg.solve(eq.kt[6:, 6:], eq.rhs[6:] - eq.mass[6:, :6] @ a0) if nq else np.zeros(0)
        context.x[7:] += dq
        if (np.max(np.abs(dq), initial=0.0) <= 1e-13 * max(1.0, float(np.max(np.abs(context.x[7:]), initial=0.0)))
                and np.max(np.abs(inflow_step)) <= 1e-12):
            break
    else:
        raise ValueError(f"no static equilibrium of the modal coordinates and the inflow in {TRIM_ITERATIONS} "
                         f"iterations at {context.rotor[0, R_SPEED]:g} rad/s")
    eq = model.assemble(context)
    return np.linalg.solve(eq.mass[:6, :6], eq.rhs[:6])


def linearise_at(model: Model, context: Context, trim_acceleration: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, InflowCoupling]:
    """(M0, C, K, inflow coupling) over all generalised coordinates and the rotors' inflow at the context's state
    (u0 = 0), by central differences of g(x, u, v) = f - M [A^T A0 a0_v, a0_w, 0] and of the quasi-steady inflow
    v_qs(x, u, v) that ``model.assemble`` writes (module docstring)."""
    n = model.layout.total
    base = context.copy()
    att0 = np.empty((3, 3))
    quat_to_matrix(base.x[3:7], att0)
    a_ned = att0 @ trim_acceleration[:3]
    att = np.empty((3, 3))

    def residual(c: Context) -> tuple[np.ndarray, np.ndarray]:
        eq = model.assemble(c)
        quat_to_matrix(c.x[3:7], att)
        acc = np.zeros(n)
        acc[:3] = att.T @ a_ned
        acc[3:6] = trim_acceleration[3:6]
        return eq.rhs - eq.mass @ acc, c.aero[:, AIR_TARGET].copy()

    def perturbed_x(i: int, step: float) -> Context:
        c = base.copy()
        if i < 3:
            c.x[i] += step
        elif i < 6:
            rot = np.zeros(3)
            rot[i - 3] = step
            quat_mul_exp(base.x[3:7], rot, c.x[3:7])
        else:
            c.x[7 + i - 6] += step
        return c

    def perturbed_u(i: int, step: float) -> Context:
        c = base.copy()
        c.u[i] += step
        return c

    def perturbed_v(j: int, step: float) -> Context:
        c = base.copy()
        c.aero[j, AIR_INFLOW] += step
        return c

    def derivative(perturbed, i: int, step: float) -> tuple[np.ndarray, np.ndarray]:
        (g_plus, v_plus), (g_minus, v_minus) = residual(perturbed(i, step)), residual(perturbed(i, -step))
        return (g_plus - g_minus) / (2.0 * step), (v_plus - v_minus) / (2.0 * step)

    rotors = base.aero.shape[0]
    stiffness, damping = np.empty((n, n)), np.empty((n, n))
    target_x, target_u = np.empty((rotors, n)), np.empty((rotors, n))
    force, target_v = np.empty((n, rotors)), np.empty((rotors, rotors))
    for i in range(n):
        dg, dv = derivative(perturbed_x, i, STEP_COORDINATE)
        stiffness[:, i], target_x[:, i] = -dg, dv
        dg, dv = derivative(perturbed_u, i, STEP_SPEED)
        damping[:, i], target_u[:, i] = -dg, dv
    for j in range(rotors):
        force[:, j], target_v[:, j] = derivative(perturbed_v, j, STEP_SPEED)
    mass = model.assemble(base).mass
    rate = 1.0 / base.aero[:, AIR_TAU]
    inflow = InflowCoupling(force, rate[:, None] * target_x, rate[:, None] * target_u,
                            rate[:, None] * (target_v - np.eye(rotors)))
    return mass, damping, stiffness, inflow


def linearise_hover(model: Model, rotor_speed_rad_s: float, azimuth_samples: int = AZIMUTH_SAMPLES
                    ) -> Linearisation:
    """The model trimmed at ``rotor_speed_rad_s`` (``hover_context``, ``trim``) and linearised (``linearise_at``)
    at ``azimuth_samples`` evenly spaced azimuths of a revolution, the midpoints of its intervals (one sample at the
    context's azimuths with the rotors stopped); the stand's body coordinates (``model.fixed_base``) dropped."""
    samples = azimuth_samples if rotor_speed_rad_s > 0.0 else 1
    n = model.layout.total
    free = np.arange(6 if model.fixed_base else 0, n)
    sub = np.ix_(free, free)
    matrices = []
    for k in range(samples):
        azimuth = 2.0 * math.pi * (k + 0.5) / samples if samples > 1 else 0.0
        context = hover_context(model, rotor_speed_rad_s, azimuth)
        mass, damping, stiffness, inflow = linearise_at(model, context, trim(model, context))
        rotors = np.arange(inflow.relax.shape[0])
        matrices.append((mass[sub], damping[sub], stiffness[sub], inflow.select(free, rotors)))
    bodies = ["body"] * 6
    directions = ["rigid"] * 6
    owners = [-1] * 6
    for name, kind, first, counts in model.flexible_bodies:
        names = body_directions(kind)
        rotor = int(name[len(kind)]) - 1  # "arm<j+1>", "blade<j+1><a|b>" (``structure.body_names``)
        for d, count in zip(names, counts):
            bodies += [name] * count
            directions += [d] * count
            owners += [rotor] * count
    mass, damping, stiffness = (sum(m[i] for m in matrices) / samples for i in range(3))
    inflow = InflowCoupling(*(sum(getattr(m[3], f) for m in matrices) / samples
                              for f in ("force", "position", "rate", "relax")))
    return Linearisation(float(rotor_speed_rad_s), bool(model.fixed_base), mass, damping, stiffness, inflow,
                         tuple(matrices), free, tuple(bodies[i] for i in free), tuple(directions[i] for i in free),
                         tuple(owners[i] for i in free))


def _state_matrix(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray, inflow: InflowCoupling
                  ) -> np.ndarray:
    """z' = A z for z = [q, q', v] (``InflowCoupling``):
    [[0, I, 0], [-M^-1 K, -M^-1 C, M^-1 F], [G_x, G_u, G_v]]."""
    n, r = mass.shape[0], inflow.relax.shape[0]
    return np.block([[np.zeros((n, n)), np.eye(n), np.zeros((n, r))],
                     [-np.linalg.solve(mass, stiffness), -np.linalg.solve(mass, damping),
                      np.linalg.solve(mass, inflow.force)],
                     [inflow.position, inflow.rate, inflow.relax]])


def _inflow_participation(vectors: np.ndarray, n: int) -> np.ndarray:
    """Per eigenvector (columns of ``vectors``, of z = [q, q', v] with 2n mechanical states), the inflow states'
    share of its participation factors |w_ik v_ki| (w_i the left eigenvector: the rows of V^-1; Perez-Arriaga,
    Verghese & Schweppe 1982), which does not depend on the states' units."""
    factors = np.abs(np.linalg.inv(vectors).T * vectors)  # (state, mode)
    return factors[2 * n:].sum(axis=0) / factors.sum(axis=0)


def _mode(lam: complex, shape: np.ndarray, state: np.ndarray, weighted: np.ndarray, owners: Sequence[str]
          ) -> VehicleMode:
    """The mode of eigenvalue ``lam`` and displacement ``shape``, its kinetic energy (``weighted``: per coordinate)
    shared by ``owners``."""
    total = float(weighted.sum())
    share: dict[str, float] = {}
    for name, w in zip(owners, weighted):
        share[name] = share.get(name, 0.0) + float(w) / total
    dominant, acc = [], 0.0
    for name in sorted(share, key=lambda b: -share[b]):
        dominant.append(name)
        acc += share[name]
        if acc >= DOMINANT_SHARE:
            break
    return VehicleMode(hz=float(lam.imag / (2.0 * math.pi)), damping_ratio=float(-lam.real / abs(lam)),
                       energy_share=share, dominant=tuple(dominant), eigenvalue=complex(lam), shape=shape,
                       state=state)


def _no_inflow(n: int) -> InflowCoupling:
    """The coupling of n coordinates to no inflow state."""
    return InflowCoupling(np.zeros((n, 0)), np.zeros((0, n)), np.zeros((0, n)), np.zeros((0, 0)))


def damped_modes(mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray, owners: Sequence[str],
                 min_hz: float = MIN_MODE_HZ, inflow: InflowCoupling | None = None) -> list[VehicleMode]:
    """The oscillatory structural modes of M q'' + C q' + K q = F v, v' = G_x q + G_u q' + G_v v with constant
    coefficients (state-space eigenproblem; ``inflow`` None: no inflow states), by increasing frequency; the
    energy shares are by ``owners`` (one name per coordinate); inflow modes (``INFLOW_SHARE``) left out."""
    n = mass.shape[0]
    if n == 0:
        return []
    values, vectors = scipy.linalg.eig(_state_matrix(mass, damping, stiffness, inflow or _no_inflow(n)))
    participation = _inflow_participation(vectors, n)
    modes = [_mode(lam, vec[:n], vec, np.real(np.conj(vec[:n]) * (mass @ vec[:n])), owners)
             for lam, vec, p in zip(values, vectors.T, participation)
             if lam.imag > 2.0 * math.pi * min_hz and p < INFLOW_SHARE]
    return sorted(modes, key=lambda m: m.hz)


def floquet_modes(lin: Linearisation, min_hz: float = MIN_MODE_HZ) -> list[VehicleMode]:
    """The oscillatory structural modes of the periodic linearisation (rotors spinning) by Floquet theory.

    Over one revolution T = 2 pi / Omega the monodromy matrix is the product over the N azimuth samples of the
    transition of z' = A_k z (z = [q, q', v]) over the sample's interval T / N (A_k held: the sample is the
    interval's midpoint, second order in T / N), each by FLOQUET_SUBSTEPS steps of the trapezoidal rule (Cayley
    transform (I - A h/2)^-1 (I + A h/2): moduli of the multipliers kept, phase error (w h)^2 / 12, 5e-4 at 300 Hz
    at hover with 64 samples).  Each multiplier mu gives the exponent
    lambda_0 = ln(mu) / T, defined modulo i Omega; its eigenvector z(t) = exp(lambda_0 t) p(t) with p periodic,
    p = sum_h c_h exp(i h Omega t), and the frequency reported is that of the harmonic carrying the most modal
    kinetic energy Re(c_h^H M c_h) (the dominant-harmonic rule): fixed-frame for the arms and the body, the rotating
    frame for modes carried by the blades, whose coordinates rotate.  The damping ratio follows from
    Re(lambda_0) = ln|mu| / T, which is unambiguous; the energy shares are over all harmonics (the average over a
    revolution of p^H M p, by Parseval), since the blades' part of a mode sits in other harmonics than the arms'.
    Multipliers whose eigenvector's inflow participation (at azimuth 0) is INFLOW_SHARE or more are the inflow's
    own lags, not structural modes, and are left out.
    """
    n = lin.mass.shape[0]
    if n == 0:
        return []
    samples = len(lin.samples)
    if lin.rotor_speed_rad_s == 0.0 or samples == 1:
        return damped_modes(lin.mass, lin.damping, lin.stiffness, lin.bodies, min_hz, lin.inflow)
    omega = lin.rotor_speed_rad_s
    period = 2.0 * math.pi / omega
    dt = period / samples
    h = dt / FLOQUET_SUBSTEPS
    size = 2 * n + lin.inflow.relax.shape[0]
    eye = np.eye(size)
    steps = []
    for m in lin.samples:  # the trapezoidal rule (Cayley transform) over the sample's interval
        a = _state_matrix(*m) * (0.5 * h)
        step = np.linalg.solve(eye - a, eye + a)
        steps.append(np.linalg.matrix_power(step, FLOQUET_SUBSTEPS))
    partial = [eye]  # Phi(t_k, 0) at the interval boundaries t_k = k dt
    for step in steps:
        partial.append(step @ partial[-1])
    multipliers, vectors = scipy.linalg.eig(partial[-1])
    participation = _inflow_participation(vectors, n)
    times = dt * np.arange(samples)
    harmonics = np.fft.fftfreq(samples, 1.0 / samples)  # h = 0, 1, ..., -1
    displacement = np.array(partial[:samples])[:, :n, :]
    trajectories = (displacement @ vectors.real) + 1j * (displacement @ vectors.imag)  # (sample, coordinate, mode)
    modes = []
    for i, mu in enumerate(multipliers):
        if participation[i] >= INFLOW_SHARE:
            continue
        lam0 = complex(np.log(mu)) / period
        periodic = trajectories[:, :, i] * np.exp(-lam0 * times)[:, None]
        coefficients = np.fft.fft(periodic, axis=0) / samples  # c_h, rows in the order of ``harmonics``
        energy = np.real(np.einsum("hi,ij,hj->h", np.conj(coefficients), lin.mass, coefficients))
        best = int(np.argmax(energy))
        lam = complex(lam0.real, lam0.imag + harmonics[best] * omega)
        if lam.imag > 2.0 * math.pi * min_hz:
            weighted = np.real(np.conj(coefficients) * (coefficients @ lin.mass.T)).sum(axis=0)
            modes.append(_mode(lam, coefficients[best], vectors[:, i], weighted, lin.bodies))
    return sorted(modes, key=lambda m: m.hz)


def vehicle_modes(lin: Linearisation, min_hz: float = MIN_MODE_HZ) -> list[VehicleMode]:
    """The damped modes of a linearisation (``floquet_modes``), energy shared by body."""
    return floquet_modes(lin, min_hz)


def component_damping(lin: Linearisation, body: str, slots: Sequence[tuple[str, float]]) -> list[float]:
    """Damping ratios of one flexible body's modes in the linearised vehicle, one per slot (direction, Hz of the
    clamped component mode, ``modes.modes_report``).

    The body alone in the averaged linearisation, every other coordinate held at its trim: an arm carries its
    rotor's inertia, gyroscopic coupling and loads, with its rotor's inflow state following; a blade its
    centrifugal stiffening and loads with its rotor's inflow held.  A blade's mode is so its motion against its
    partner's (the two-blade rotor's differential flap and lag, whose thrust changes cancel and leave the inflow
    alone); the collective motion, which moves the inflow, is a mode of the vehicle (``vehicle_modes``).  The
    body's structural modes are matched to the slots by the kinetic energy share in the slot's direction, then by
    the nearest frequency (an assignment problem, so that modes mixed by the rotor's gyroscopic coupling are still
    each used once)."""
    from scipy.optimize import linear_sum_assignment

    idx = [i for i, b in enumerate(lin.bodies) if b == body]
    if len(idx) != len(slots):
        raise ValueError(f"{body}: {len(slots)} component modes for {len(idx)} coordinates")
    sub = np.ix_(idx, idx)
    owners = [lin.directions[i] for i in idx]
    blade = body.startswith("blade")
    inflow = lin.inflow.select(idx, [] if blade else sorted({lin.rotors[i] for i in idx}))
    modes = damped_modes(lin.mass[sub], lin.damping[sub], lin.stiffness[sub], owners, min_hz=0.0, inflow=inflow)
    if len(modes) != len(slots):
        raise ValueError(f"{body}: {len(modes)} oscillatory modes for {len(slots)} component modes")
    cost = np.array([[1.0 - m.energy_share.get(d, 0.0) + 1e-3 * abs(math.log(m.hz / hz)) for d, hz in slots]
                     for m in modes])
    rows, cols = linear_sum_assignment(cost)
    ratios = [0.0] * len(slots)
    for r, c in zip(rows, cols):
        ratios[c] = modes[r].damping_ratio
    return ratios


def vehicle_modes_report(vehicle: Vehicle, rotor_speeds: Sequence[float], stand: bool) -> list[dict[str, Any]]:
    """``[{"rotor_speed_rad_s", "modes": [{"hz", "damping_ratio", "dominant", "energy_share"}]}]``: the flexible
    model's modes at each rotor speed, free or on the stand (the JSON of ``xsf-sitl modes --coupled``)."""
    model = FlexibleModel(vehicle, fixed_base=stand)
    out = []
    for speed in rotor_speeds:
        modes = vehicle_modes(linearise_hover(model, float(speed)))
        out.append({
            "rotor_speed_rad_s": float(speed),
            "modes": [{"hz": m.hz, "damping_ratio": m.damping_ratio, "dominant": list(m.dominant),
                       "energy_share": {b: s for b, s in m.energy_share.items() if abs(s) >= 1e-4}}
                      for m in modes],
        })
    return out


def vehicle_modes_table(report: dict[str, Any], stand: bool) -> str:
    """Plain-text listing of a report's "vehicle_modes" (``vehicle_modes_report``)."""
    where = "on the stand (central body clamped)" if stand else "in free flight"
    lines = [f"Vehicle modes of '{report['vehicle']}' {where}, linearised about hover (Floquet over a revolution)"]
    for entry in report["vehicle_modes"]:
        lines.append("")
        lines.append(f"  rotor speed {entry['rotor_speed_rad_s']:.2f} rad/s")
        lines.append(f"  {'Hz':>10} {'damping %':>10}  dominant bodies (kinetic energy share)")
        for mode in entry["modes"]:
            bodies = ", ".join(f"{b} {100.0 * mode['energy_share'].get(b, 0.0):.0f} %" for b in mode["dominant"])
            lines.append(f"  {mode['hz']:10.2f} {100.0 * mode['damping_ratio']:10.2f}  {bodies}")
    return "\n".join(lines)
