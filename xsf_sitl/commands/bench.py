"""Benchmark of the dynamics core: simulated seconds per wall second, steps per second, microseconds per step.

``python tools/bench.py`` (or ``xsf-sitl bench``) prints a table; ``--json`` prints
``{"results": [{"model", "modes_per_body", "lag_modes", "default_vehicle", "dofs", "step_s", "realtime_factor",
"us_per_step", "steps_per_s", "assembly_us", "aero_us", "solve_us", "rest_us", ...}], "lockstep": [{"model", "transport",
"exchange_hz", "realtime_factor", "exchanges_per_s", "split_us"}], "recording": [{"model", "sim_seconds", "recorder_percent",
"logging_percent", "open_close_s", "overhead_percent"}], "peak_rss_mb": ...}``, with ``--busy`` also ``"busy": [{"model",
"transport", "pairs", "realtime_factor", "quiet_realtime_factor", "busy_over_quiet", "split_us",
"one_core_realtime_factor"}]`` (beside one CPU-bound process, each right after a quiet run of the same case, medians
of ``pairs`` such pairs; and quiet with the simulator and the autopilot on one core) and, when
``XSF_PX4_BUILD`` names a PX4 SITL build, ``"px4": [{"model", "flight", "sim_seconds", "wall_seconds", "realtime_factor", "exchanges",
"autopilot_ceiling_realtime_factor", "split_us"}]`` (rigid and flexible: ``bench_px4``).  ``split_us`` is a lockstep
exchange's wall time in microseconds: ``wall_us`` = ``dynamics_us`` + ``sensors_us`` + ``wire_us`` (MAVLink packing,
sending, parsing) + ``wait_us`` (for the autopilot) + ``rest_us``; the px4 row adds ``simulator_cpu_us``
(``sitl.endpoint.ExchangeTimes``) and ``autopilot_cpu_us``, PX4's CPU time per exchange, whose spread over the cores
bounds the real-time factor (``autopilot_ceiling_realtime_factor``).
Each case hovers in the air at 607 rad/s (its default step for that mode count) and is timed after a warm-up, in
chunks of 0.1 s of simulated time so the Python call overhead is amortised as in a long run.  The step is then
split (``step_split``): the assembly of M and f (with the tangent stiffness and damping; the forces are computed in
the same pass, so they are not timed apart, except the aerodynamics, ``aero_us``, part of the assembly), the block
solve of the iteration matrix, and the rest (predictor, Newmark update, rotor and servo models).  Numbers, not a test: run it on a quiet machine.
"""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np
from numba import njit

from ..dynamics.linalg import block_arrow_solve
from ..dynamics.simulation import Simulation
from ..vehicle import Vehicle, default_vehicle_path, load_vehicle
from ..wire.hil import EXCHANGE_PERIOD_S

CHUNK_S = 0.1
SPLIT_EVALUATIONS = 20000  # assemblies and solves timed per repeat of ``step_split``
SPLIT_KEYS = ("wall_us", "dynamics_us", "sensors_us", "wire_us", "wait_us", "rest_us")  # a lockstep exchange's split


@dataclass(frozen=True)
class BenchResult:
    model: str
    modes_per_body: int  # arm modes per direction and blade flap modes
    lag_modes: int  # blade lag modes
    default_vehicle: bool  # the vehicle file's own modes (the others: the same number in every direction)
    dofs: int
    step_s: float
    sim_seconds: float
    wall_seconds: float
    realtime_factor: float
    steps_per_s: float
    us_per_step: float
    assembly_us: float  # M, f, K_t, C_t at one state (the model's ``assemble_kernel``)
    aero_us: float  # of which the rotor and body aerodynamics (blade elements, inflow, ground effect, drag)
    solve_us: float  # the block-arrow Cholesky solve of the iteration matrix
    rest_us: float  # us_per_step less the two: predictor, residual, Newmark update, rotors and servos


@njit
def _time_assembly(n, assemble, tables, x, u, rotor, wind, aero, mass, rhs, kt, ct, work):
    for _ in range(n):
        assemble(x[0:3], x[3:7], u[0:3], u[3:6], x[7:], u[6:], rotor, wind, aero, tables, mass, rhs, kt, ct, work)
    return rhs[0]


@njit
def _time_solve(n, s0, s, r0, r, nb, hub, leaf, leaf2, copy_only):
    """n solves of S x = r (S, r copied from s0, r0 each time, as the integrator refills them); ``copy_only``: the
    copies alone, to subtract."""
    ok = True
    m = s0.shape[0]
    for _ in range(n):
        for i in range(m):
            r[i] = r0[i]
            for k in range(m):
                s[i, k] = s0[i, k]
        if not copy_only:
            ok &= block_arrow_solve(s, r, nb, hub, leaf, leaf2)
    return ok


def hovering(vehicle: Vehicle, model: str) -> tuple[Simulation, list[float]]:
    """A simulation hovering 50 m up at the hover speed, and the hover motor command."""
    sim = Simulation(vehicle, model, on_ground=False)
    hover = vehicle.rotor.hover_speed_rad_s
    sim.set_state(position_ned_m=[0.0, 0.0, -50.0], rotor_speed_rad_s=[hover] * 4)
    return sim, [hover / vehicle.rotor.max_speed_rad_s] * 4


def step_split(sim: Simulation, repeats: int = 3) -> tuple[float, float, float]:
    """Microseconds of one assembly, of its aerodynamic part (the assembly less the same with the air density set
    to 0, which skips the blade elements) and of one block solve at ``sim``'s current state, each timed in a
    compiled loop (no Python call per evaluation); best of ``repeats``."""
    model, context = sim.system, sim.context
    work = model.workspace()
    mass, kt, ct, _ = work.matrices
    rhs = np.zeros(sim.layout.total)
    state = (context.x, context.u, context.rotor, context.wind_ned_m_s, context.aero.copy(), mass, rhs, kt, ct,
             work.scratch)
    args = (model.assemble_kernel, model.tables) + state
    still = (model.assemble_kernel, model.tables._replace(aero=model.tables.aero._replace(density=0.0))) + state
    _time_assembly(1, *args)
    _time_assembly(1, *still)
    h = sim.step_s
    s0 = mass + 0.5 * h * ct + 0.25 * h * h * kt  # the iteration matrix (Newmark gamma h, beta h^2)
    r0 = rhs.copy()
    s, r = np.empty_like(s0), np.empty_like(r0)
    sizes = model.blocks
    _time_solve(1, s0, s, r0, r, *sizes, False)
    count = SPLIT_EVALUATIONS
    assembly = solve = without_aero = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        _time_assembly(count, *args)
        assembly = min(assembly, (time.perf_counter() - start) / count)
        start = time.perf_counter()
        _time_assembly(count, *still)
        without_aero = min(without_aero, (time.perf_counter() - start) / count)
        start = time.perf_counter()
        _time_solve(count, s0, s, r0, r, *sizes, False)
        middle = time.perf_counter()
        _time_solve(count, s0, s, r0, r, *sizes, True)
        solve = min(solve, (2.0 * middle - start - time.perf_counter()) / count)
    return 1e6 * assembly, 1e6 * max(assembly - without_aero, 0.0), 1e6 * solve


def bench_dynamics(vehicle: Vehicle, model: str, sim_seconds: float, default: bool = False) -> BenchResult:
    """Time ``sim_seconds`` of hover of ``vehicle`` (``default``: it is the vehicle file as given), then split
    the step (``step_split``)."""
    sim, command = hovering(vehicle, model)
    swivels = [0.0] * len(vehicle.swivelling_rotors)
    sim.step(command, swivels, CHUNK_S)  # warm-up (and compilation, if the cache is cold)
    chunks = max(1, round(sim_seconds / CHUNK_S))
    start = time.perf_counter()
    for _ in range(chunks):
        sim.step(command, swivels, CHUNK_S)
    wall = time.perf_counter() - start
    steps = chunks * round(CHUNK_S / sim.step_s)
    simulated = chunks * CHUNK_S
    us_per_step = 1e6 * wall / steps
    assembly, aero, solve = step_split(sim)
    return BenchResult(
        model=model,
        modes_per_body=vehicle.arm.modes if model == "flexible" else 0,
        lag_modes=vehicle.blade.lag_modes if model == "flexible" else 0,
        default_vehicle=default,
        dofs=sim.layout.total,
        step_s=sim.step_s,
        sim_seconds=simulated,
        wall_seconds=wall,
        realtime_factor=simulated / wall,
        steps_per_s=steps / wall,
        us_per_step=us_per_step,
        assembly_us=assembly,
        aero_us=aero,
        solve_us=solve,
        rest_us=us_per_step - assembly - solve,
    )


def _echo_autopilot(transport: str, port: int, frames: int, bound) -> None:
    """A PX4-like autopilot in its own process: one HIL_ACTUATOR_CONTROLS (hover, armed) per HIL_SENSOR.

    UDP: it binds ``port`` (0: any) and sends the bound port through the pipe end ``bound``; TCP: it connects.
    Once bound or connected it ends quietly when the simulator goes away (closes, refuses, or never sends)."""
    from firmware_bridge.hil_link import HilLink, HilLinkClosed

    link = HilLink(transport, "127.0.0.1", port)
    link.open(60.0)
    bound.send(link.port)
    try:
        link.handshake(60.0)
        for _ in range(frames):
            frame = link.next_sensor_frame(30.0)
            if frame is None:
                break
            link.send_actuators(frame.time_usec, [0.552] * 4, True)
    except HilLinkClosed:
        pass
    finally:
        link.close()


def bench_lockstep(vehicle: Vehicle, model: str, transport: str, seconds: float,
                   exchange_hz: float = 1.0 / EXCHANGE_PERIOD_S, one_core: bool = False) -> dict:
    """Lockstep exchanges per second against a PX4-like autopilot process, over loopback TCP or UDP; ``one_core``:
    the simulator (this thread) and the autopilot both on one core, the lowest this thread may use."""
    import multiprocessing

    cores = os.sched_getaffinity(0)
    if one_core:  # set before the rig and the autopilot exist: the autopilot inherits it, and both waits see one core
        os.sched_setaffinity(0, {min(cores)})
    try:
        return _lockstep(vehicle, model, transport, seconds, exchange_hz, multiprocessing.get_context("spawn"))
    finally:
        if one_core:
            os.sched_setaffinity(0, cores)


def _lockstep(vehicle: Vehicle, model: str, transport: str, seconds: float, exchange_hz: float, context) -> dict:
    """``bench_lockstep`` on the cores this process may use now; ``context``: multiprocessing's, for the autopilot."""
    from ..sitl.endpoint import SitlConfig
    from ..sitl.rig import build_rig

    frames = int(seconds * exchange_hz)
    bound, bound_in = context.Pipe(duplex=False)
    sim, _ = hovering(vehicle, model)
    config = SitlConfig(transport=transport, port=0, speed=0.0, exchange_hz=exchange_hz, autopilot_timeout_s=2.0)
    marks: list[tuple[float, ...]] = []
    times = None

    def mark(state) -> None:
        marks.append((time.perf_counter(), times.dynamics_s, times.sensors_s, times.wire_s, times.wait_s))

    def start_pilot(port: int) -> tuple[multiprocessing.process.BaseProcess, int]:
        """The autopilot process, once it has bound (UDP) or connected (TCP): its port."""
        pilot = context.Process(target=_echo_autopilot, args=(transport, port, frames, bound_in))
        pilot.start()
        deadline = time.monotonic() + 60.0
        while not bound.poll(0.1):
            if not pilot.is_alive() or time.monotonic() > deadline:
                pilot.terminate()
                raise RuntimeError(f"the benchmark's autopilot did not {'bind' if port == 0 else 'connect'} "
                                   f"(exit code {pilot.exitcode})")
        return pilot, bound.recv()

    if transport == "udp":  # the autopilot binds, the simulator sends to it
        pilot, config.port = start_pilot(0)
        rig = build_rig(vehicle, model, config, sim=sim, log=lambda line: None, observers=(mark,))
    else:  # the simulator listens, the autopilot connects (into the listen backlog: accepted once it runs)
        rig = build_rig(vehicle, model, config, sim=sim, log=lambda line: None, observers=(mark,))
        pilot, _ = start_pilot(rig.port)
    times = rig.endpoint.stats.times
    rig.run()
    pilot.join(30.0)
    # exchanges per second over the middle of the run: not the autopilot's start-up nor the final time-out
    middle = marks[len(marks) // 5: -max(1, len(marks) // 10)]
    rate = (len(middle) - 1) / max(middle[-1][0] - middle[0][0], 1e-9) if len(middle) > 2 else 0.0
    return {"model": model, "transport": transport, "exchange_hz": exchange_hz,
            "exchanges_per_s": rate, "realtime_factor": rate / exchange_hz, "split_us": _split(middle)}


def _split(marks: Sequence[tuple[float, ...]]) -> dict[str, float]:
    """Microseconds per exchange between the first and last of ``marks`` (wall, dynamics, sensors, wire, wait;
    cumulative seconds): each part, and ``rest_us`` (observers, pacing, the loop itself)."""
    if len(marks) < 2:
        return dict.fromkeys(SPLIT_KEYS, 0.0)
    n = len(marks) - 1
    parts = [1e6 * (b - a) / n for a, b in zip(marks[0], marks[-1])]
    split = dict(zip(("wall_us", "dynamics_us", "sensors_us", "wire_us", "wait_us"), parts))
    split["rest_us"] = split["wall_us"] - sum(parts[1:])
    return split


BUSY_PAIRS = 3  # quiet and busy runs alternated this many times per case: single runs on a shared host vary by +-30 %


def bench_busy(vehicle: Vehicle, model: str, transport: str, seconds: float, pairs: int = BUSY_PAIRS) -> dict:
    """The lockstep of ``bench_lockstep`` beside one CPU-bound process (``python -c "while True: pass"``, pinned
    nowhere), each busy run right after a quiet run of the same case, ``pairs`` times: the medians of the busy and
    quiet real-time factors and of the pairs' ratios, the split of the middle busy run, and one more quiet run with
    the simulator and the autopilot on one core (``one_core_realtime_factor``): beside the CPU-bound process the two
    end up sharing a core, so that run shows what a busy machine leaves them."""
    import subprocess

    quiet, busy = [], []
    for _ in range(pairs):
        quiet.append(bench_lockstep(vehicle, model, transport, seconds))
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            busy.append(bench_lockstep(vehicle, model, transport, seconds))
        finally:
            hog.kill()
            hog.wait()
    busy_x = [row["realtime_factor"] for row in busy]
    quiet_x = [row["realtime_factor"] for row in quiet]
    typical = sorted(busy, key=lambda row: row["realtime_factor"])[pairs // 2]
    return {"model": model, "transport": transport, "pairs": pairs, "realtime_factor": statistics.median(busy_x),
            "quiet_realtime_factor": statistics.median(quiet_x),
            "busy_over_quiet": statistics.median(b / max(q, 1e-12) for q, b in zip(quiet_x, busy_x)),
            "split_us": typical["split_us"],
            "one_core_realtime_factor": bench_lockstep(vehicle, model, transport, seconds, one_core=True)[
                "realtime_factor"]}


PX4_INSTANCE = 7  # the px4 row's PX4 instance: simulator TCP 4560 + 7, MAVLink API link UDP 14540 + 7
PX4_TAKEOFF_M, PX4_HOLD_S = 3.0, 10.0


def _px4_ground_station(instance: int, takeoff_m: float, hold_s: float, report) -> None:
    """The px4 row's ground station, in its own process as a user's would be: over PX4's API link (UDP 14540 +
    ``instance``) arm once the pre-arm checks pass, take off, hold ``hold_s`` of PX4's (lockstep, simulated) time
    once PX4's local position is ``takeoff_m`` - 0.3 m above where it armed, land; end at the disarm.  Of the
    frames PX4 streams only HEARTBEAT, SYS_STATUS and LOCAL_POSITION_NED are decoded (the others are skipped by
    their MAVLink 2 header).  Sends the last phase reached through the pipe end ``report``."""
    import socket

    from ..wire.mavlink import mavlink, parse_datagram

    wanted = {mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS,
              mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
    mav = mavlink.MAVLink(None, 255, 190)
    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", 14540 + instance))
    api.settimeout(0.2)
    phase, peer, armed, prearm, rest, hold_from, due = "boot", None, False, False, None, None, 0.0
    height, boot_s = 0.0, 0.0
    try:
        while phase != "done":
            try:
                data, peer = api.recvfrom(65536)
            except socket.timeout:
                data = b""
            at = 0
            while at + 12 <= len(data) and data[at] == 0xFD:  # MAVLink 2 frames, one after another
                size = 12 + data[at + 1] + (13 if data[at + 2] & 1 else 0)
                frame = data[at:at + size]
                at += size
                msgid = frame[7] | frame[8] << 8 | frame[9] << 16
                if frame[5] != instance + 1 or frame[6] != 1 or msgid not in wanted:
                    continue
                for msg in parse_datagram(mav, frame):
                    kind = msg.get_type()
                    if kind == "HEARTBEAT":
                        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    elif kind == "SYS_STATUS":
                        prearm = bool(msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK)
                    elif kind == "LOCAL_POSITION_NED":
                        height, boot_s = -msg.z, 1e-3 * msg.time_boot_ms
            if peer is None:
                continue
            command, nan = None, math.nan
            if phase == "boot" and prearm:
                rest, phase = height, "arm"
            elif phase == "arm":
                command = (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0)
                if armed:
                    phase = "takeoff"
            elif phase == "takeoff":
                command = (mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
                if height - rest > takeoff_m - 0.3:
                    hold_from, phase = boot_s, "hold"
            elif phase == "hold" and boot_s - hold_from >= hold_s:
                phase = "land"
            elif phase == "land":
                command = (mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, nan, nan, nan, nan)
                if not armed:
                    phase = "done"
            now = time.monotonic()
            if now >= due:  # a GCS heartbeat and the pending command once a second (wall clock)
                api.sendto(mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav),
                           peer)
                if command is not None:
                    api.sendto(mav.command_long_encode(instance + 1, 1, command[0], 0, *command[1:]).pack(mav), peer)
                due = now + 1.0
        report.send(phase)
    except Exception as exc:  # reported by the row
        report.send(f"error in {phase}: {exc!r}")
    finally:
        api.close()


def bench_px4(build: str, vehicle: Vehicle, model: str, timeout_s: float = 600.0) -> dict:
    """A real PX4 SITL (``build``: PX4-Autopilot/build/px4_sitl_default) in lockstep, ``serve --speed 0`` as the
    README's "Fly it with PX4 SITL" runs it, flown by a ground station in its own process
    (``_px4_ground_station``): from PX4's start, arm, take off to MIS_TAKEOFF_ALT 3 m, hold 10 s of simulated time,
    land, to PX4's disarm.  The real-time factor of that whole run, the exchange's split, and PX4's CPU time per
    exchange from the first exchange to the last (``autopilot_cpu_us``, all of PX4's threads)."""
    import multiprocessing
    import subprocess
    import tempfile
    import threading

    from firmware_bridge.px4.params import px4_parameters
    from ..sitl.endpoint import SitlConfig
    from ..sitl.rig import build_rig

    config = SitlConfig(transport="tcp", instance=PX4_INSTANCE, speed=0.0, autopilot_timeout_s=120.0)
    autopilot: dict = {"pid": None, "cpu_s": None}

    def first_exchange(state) -> None:
        if autopilot["cpu_s"] is None and autopilot["pid"] is not None:
            autopilot["cpu_s"] = _process_cpu_s(autopilot["pid"])

    rig = build_rig(vehicle, model, config, log=lambda line: None, observers=(first_exchange,))
    env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
    env.update({f"PX4_PARAM_{name}": str(value) for name, value in px4_parameters(vehicle)})
    env.update(PX4_SIM_MODEL="none_iris", PX4_PARAM_MIS_TAKEOFF_ALT=str(PX4_TAKEOFF_M))
    context = multiprocessing.get_context("spawn")
    report, report_in = context.Pipe(duplex=False)
    station = context.Process(target=_px4_ground_station, args=(PX4_INSTANCE, PX4_TAKEOFF_M, PX4_HOLD_S, report_in))
    station.start()

    def stop_when_landed() -> None:
        station.join(timeout_s)
        rig.endpoint.stop()

    with tempfile.TemporaryDirectory(prefix="xsf-bench-px4-") as work:
        px4 = subprocess.Popen([f"{build}/bin/px4", "-d", "-i", str(PX4_INSTANCE), "-w", f"{work}/rootfs",
                                f"{build}/etc"], cwd=work, env=env, stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        autopilot["pid"] = px4.pid
        stopper = threading.Thread(target=stop_when_landed, daemon=True)
        stopper.start()
        try:
            summary = rig.run()
        finally:
            reached = report.recv() if report.poll(5.0 if station.is_alive() else 0.0) else "no report"
            station.terminate()
            station.join()
            autopilot_cpu_s = _process_cpu_s(px4.pid) - (autopilot["cpu_s"] or 0.0)
            px4.terminate()
            try:
                px4.wait(10.0)
            except subprocess.TimeoutExpired:
                os.killpg(px4.pid, 9)
                px4.wait()
    times, n = rig.endpoint.stats.times, summary.exchanges
    split = times.per_exchange_us(n)
    autopilot_us = 1e6 * autopilot_cpu_s / max(n, 1)
    cores = len(os.sched_getaffinity(0))
    return {"model": model, "flight": reached,
            "sim_seconds": summary.sim_time_s, "wall_seconds": summary.wall_time_s,
            "realtime_factor": summary.realtime_factor, "exchanges": n,
            # PX4's own CPU time bounds the run whatever the simulator costs: spread perfectly over the cores
            # (lockstep serialises most of it, so the true bound is lower)
            "autopilot_ceiling_realtime_factor": 1e6 * cores / (config.exchange_hz * autopilot_us),
            "split_us": {key: split[key] for key in SPLIT_KEYS[:-1]}
            | {"rest_us": split["wall_us"] - sum(split[key] for key in SPLIT_KEYS[1:-1]),
               "simulator_cpu_us": split["cpu_us"], "autopilot_cpu_us": autopilot_us}}


def _process_cpu_s(pid: int) -> float:
    """CPU time (user + system, all threads) a running process has used, from ``/proc/<pid>/stat``; NaN where
    there is no /proc."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_recording(vehicle: Vehicle, model: str, sim_seconds: float, repeats: int) -> dict:
    """What recording to a Rerun file costs (``recording.recording_overhead``): the recorder's own time against the
    rest of the run (issue budget: under 20 %), the same without its fixed open and close (``logging_percent``),
    that fixed time, and the whole-run slow-down (includes the machine's noise)."""
    from ..recording.overhead import recording_overhead

    timing = recording_overhead(vehicle, model, duration_s=sim_seconds, repeats=repeats)
    return {"model": model, "sim_seconds": sim_seconds, "recorder_percent": timing.recorder_percent,
            "logging_percent": timing.logging_percent, "open_close_s": timing.open_close_s,
            "overhead_percent": timing.overhead_percent}


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(quick: bool = False, vehicle_path: str | None = None, busy: bool = False) -> dict:
    vehicle = load_vehicle(vehicle_path or default_vehicle_path())
    seconds = 0.5 if quick else 3.0
    results = [bench_dynamics(vehicle, "rigid", seconds * 10, default=True),
               bench_dynamics(vehicle, "flexible", seconds, default=True)]
    for modes in (1, 2, 3, 4):
        results.append(bench_dynamics(vehicle.with_modes(modes), "flexible", seconds))
    # lockstep runs of a few wall seconds each: shorter ones vary by +-30 % on this machine (scheduling)
    lockstep_s = {"rigid": 2.0 if quick else 24.0, "flexible": 0.5 if quick else 8.0}
    lockstep = [bench_lockstep(vehicle, model, transport, lockstep_s[model])
                for model in ("rigid", "flexible") for transport in ("udp", "tcp")]
    recording = [bench_recording(vehicle, "flexible", 1.0 if quick else 5.0, 1 if quick else 3)]
    extra = {}
    build = os.environ.get("XSF_PX4_BUILD", "")
    if build and os.path.isfile(os.path.join(build, "bin", "px4")):
        extra["px4"] = [bench_px4(build, vehicle, model) for model in ("rigid", "flexible")]
    if busy:  # each busy run right after a quiet one of the same case, so both see the same machine
        extra["busy"] = [bench_busy(vehicle, model, transport, lockstep_s[model], 1 if quick else BUSY_PAIRS)
                         for model in ("rigid", "flexible") for transport in ("udp", "tcp")]
    return extra | {
        "machine": f"{platform.processor() or platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}",
        "vehicle": vehicle.name,
        "results": [asdict(r) for r in results],
        "lockstep": lockstep,
        "recording": recording,
        "peak_rss_mb": peak_rss_mb(),
    }


def table(report: dict) -> str:
    lines = [
        f"vehicle {report['vehicle']}; {report['machine']}",
        f"{'model':<11}{'modes':>6}{'DOF':>5}{'step [us]':>11}{'us/step':>9}{'steps/s':>9}{'x real time':>13}"
        f"  {'assembly':>9}{'(aero)':>7}{'solve':>7}{'rest':>7}  [us]",
    ]
    for r in report["results"]:
        modes = f"{r['modes_per_body']}/{r['lag_modes']}" if r["model"] == "flexible" else "-"
        lines.append(
            f"{r['model'] + (' *' if r['default_vehicle'] else ''):<11}{modes:>6}{r['dofs']:>5}"
            f"{1e6 * r['step_s']:>11.2f}{r['us_per_step']:>9.2f}{r['steps_per_s']:>9.0f}{r['realtime_factor']:>13.2f}"
            f"  {r['assembly_us']:>9.2f}{r['aero_us']:>7.2f}{r['solve_us']:>7.2f}{r['rest_us']:>7.2f}"
        )
    lines.append("* the vehicle file as given; modes: arm per direction and blade flap / blade lag")
    lines.append("lockstep with a PX4-like autopilot process (loopback), the vehicle file as given:")
    for r in report["lockstep"]:
        lines.append(f"  {r['model']:<9}{r['transport']:>4} {r['exchange_hz']:.0f} Hz: {r['exchanges_per_s']:8.0f} "
                     f"exchanges/s = {r['realtime_factor']:6.2f} x real time; {_split_text(r['split_us'])}")
    for r in report["recording"]:
        lines.append(f"recording to a .rrd file, {r['model']} ({r['sim_seconds']:g} s simulated): recorder "
                     f"{r['recorder_percent']:.1f} % of the run ({r['logging_percent']:.1f} % logging, "
                     f"{r['open_close_s']:.2f} s to open and close), whole run {r['overhead_percent']:+.1f} %")
    for r in report.get("px4", []):
        split = r["split_us"]
        lines.append(f"real PX4 SITL in lockstep, {r['model']}: start to disarm ({r['flight']}) {r['sim_seconds']:.1f} s "
                     f"simulated in {r['wall_seconds']:.1f} s = {r['realtime_factor']:.2f} x real time; "
                     f"{_split_text(split)}; simulator CPU {split['simulator_cpu_us']:.0f} of {split['wall_us']:.0f}; "
                     f"PX4 CPU {split['autopilot_cpu_us']:.0f} (all its threads): with a simulator that cost nothing "
                     f"at most {r['autopilot_ceiling_realtime_factor']:.1f} x on this machine's cores")
    for r in report.get("busy", []):
        lines.append(f"  beside one CPU-bound process: {r['model']:<9}{r['transport']:>4} {r['realtime_factor']:6.2f} "
                     f"x real time = {100 * r['busy_over_quiet']:.0f} % of quiet ({r['quiet_realtime_factor']:.2f} x); "
                     f"medians of {r['pairs']} pairs; {_split_text(r['split_us'])}; "
                     f"both on one core, no other process: {r['one_core_realtime_factor']:.2f} x")
    lines.append(f"peak RSS {report['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)


def _split_text(split: dict[str, float]) -> str:
    return (f"us per exchange: dynamics {split['dynamics_us']:.0f}, sensors {split['sensors_us']:.0f}, "
            f"wire {split['wire_us']:.0f}, waiting for the autopilot {split['wait_us']:.0f}, rest {split['rest_us']:.0f}")


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="xsf-sitl bench", description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="short runs (under a minute)")
    p.add_argument("--vehicle")
    p.add_argument("--busy", action="store_true",
                   help="also the lockstep beside one CPU-bound process (each after a quiet run of the same case)")
    args = p.parse_args(argv)
    report = run(args.quick, args.vehicle, args.busy)
    print(json.dumps(report, indent=2) if args.json else table(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
