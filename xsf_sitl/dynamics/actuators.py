"""Motor and swivel-servo models: actuator commands -> prescribed rotor spin and swivel angle.

Motor j (first order, paper silent; docs/model.md): w_cmd = w_max * clip(u_j, 0, 1), dw/dt = (w_cmd - w) / tau_m,
integrated exactly over a step; the blade azimuth psi_j = spin_sign_j * integral of w (exact for the same
exponential).  The rotor speed is linear in the command, so hover (607 rad/s of 1100) sits at u = 0.55.

Swivel servo of rotors 1 and 3 (paper eq. 7, -20 deg <= beta <= 20 deg): beta_cmd = sign_j * beta_max *
clip(c, -1, 1), where sign_j makes a positive command tilt that rotor's thrust towards +x_c (forward) on either arm;
a first-order position loop dbeta/dt = (beta_cmd - beta) / tau_s, rate-limited to +-beta_rate_max.

Commands are [u1, u2, u3, u4, c1, c3] with motors in the XSF's rotor numbering; non-finite commands count as 0
(the MAVLink endpoint reports them, see issue "SITL endpoint").
"""

from __future__ import annotations

import math

import numpy as np
from .jit import kernel

from .structure import Field, table_type
from ..vehicle import Vehicle

ACTUATOR_FIELDS = (
    Field("max_speed", "", "rad/s", "rotor speed at a motor command of 1"),
    Field("tau_motor", "", "s", "motor time constant"),
    Field("swivel_max", "", "rad", "swivel angle at a swivel command of 1"),
    Field("swivel_rate", "", "rad/s", "servo rate limit"),
    Field("tau_servo", "", "s", "servo time constant"),
    Field("spin", "(4,)", "-", "spin sign of rotor j"),
    Field("tilt", "(4,)", "-", "sign making a positive swivel command tilt thrust forward; 0 if rotor j does not swivel"),
    Field("channel", "(4,)", "-", "index of rotor j's swivel command in the command vector, -1 if none"),
)
ActuatorTables = table_type("ActuatorTables", ACTUATOR_FIELDS, "What the compiled actuator model reads.")

N_COMMANDS = 6  # 4 motors (0..1) + swivels of rotors 1 and 3 (-1..1)


def actuator_parameters(vehicle: Vehicle) -> ActuatorTables:
    """The tables the compiled actuator model reads (``ACTUATOR_FIELDS``)."""
    r = vehicle.rotor
    spin, tilt = np.zeros(4), np.zeros(4)
    channels = np.full(4, -1, dtype=np.int64)
    channel = 4
    for j, placement in enumerate(sorted(vehicle.rotors, key=lambda p: p.number)):
        spin[j] = placement.spin_sign
        if placement.swivels:
            # thrust after a swivel beta about the arm axis tilts along +y_arm (sin beta); +y_arm . x_c = -sin(az)
            y_arm_x = -math.sin(math.radians(placement.arm_azimuth_deg))
            tilt[j] = 1.0 if y_arm_x >= 0.0 else -1.0
            channels[j] = channel
            channel += 1
    if channel != N_COMMANDS:
        raise ValueError(f"{vehicle.source}: exactly two rotors must swivel (found {channel - 4})")
    return ActuatorTables(
        max_speed=r.max_speed_rad_s,
        tau_motor=r.motor_time_constant_s,
        swivel_max=math.radians(r.swivel_max_deg),
        swivel_rate=math.radians(r.swivel_rate_max_deg_s),
        tau_servo=r.swivel_time_constant_s,
        spin=spin,
        tilt=tilt,
        channel=channels,
    )


@kernel
def advance_rotors(rotor, command, par, h):
    """Advance rotor speed, azimuth and swivel (columns of ``rotor``, see flexible.R_*) over one step h."""
    tau = par.tau_motor
    decay = math.exp(-h / tau)
    for j in range(4):
        u = command[j]
        if not math.isfinite(u):
            u = 0.0
        target = par.max_speed * min(1.0, max(0.0, u))
        w0 = rotor[j, 0]
        w1 = target + (w0 - target) * decay
        turned = target * h + (w0 - target) * tau * (1.0 - decay)
        psi = rotor[j, 2] + par.spin[j] * turned
        rotor[j, 0] = w1
        rotor[j, 1] = (target - w1) / tau
        rotor[j, 2] = psi - 2.0 * math.pi * math.floor(psi / (2.0 * math.pi))
        ch = par.channel[j]
        if ch < 0:
            continue
        c = command[ch]
        if not math.isfinite(c):
            c = 0.0
        goal = par.tilt[j] * par.swivel_max * min(1.0, max(-1.0, c))
        beta, rate0 = rotor[j, 3], rotor[j, 4]
        limit = par.swivel_rate
        tau_s = par.tau_servo
        rate = (goal - beta) / tau_s
        if abs(rate) <= limit:
            beta = goal + (beta - goal) * math.exp(-h / tau_s)
        else:
            beta += math.copysign(limit, rate) * h
        rate1 = min(limit, max(-limit, (goal - beta) / tau_s))
        rotor[j, 3] = beta
        rotor[j, 4] = rate1
        rotor[j, 5] = (rate1 - rate0) / h
