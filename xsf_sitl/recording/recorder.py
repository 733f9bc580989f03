"""Rerun recordings of a run: the XSF in 3D with its arms bending and blades flapping, and its state as time series.

    sim = Simulation(load_vehicle("vehicles/xsf.toml"))
    with Recorder(sim, "flight.rrd") as recorder:
        recorder.log_waypoints([(0.0, 0.0, -2.0), (5.0, 0.0, -2.0)])
        for _ in range(500):
            state = sim.step(motors, swivels, 0.004)
            recorder.log_state(state, actuators=[*motors, *swivels])

The recorder is a pure reader: it takes the vehicle, the coordinate layout and the mode-shape tables of the
:class:`~xsf_sitl.dynamics.simulation.Simulation` when it is built, and then only the :class:`~xsf_sitl.dynamics.simulation.State`
values it is given; it never steps or changes the simulation.  Everything goes on the ``sim_time`` timeline
(simulated seconds, not wall time), sent with ``send_columns`` in batches of ``batch_s`` simulated seconds (and on
:meth:`Recorder.flush` / :meth:`Recorder.close`): the scalars at every state, the 3D scene decimated to
``scene_rate_hz``.  The entity tree, units and frames are in ``docs/recording.md``.

The 3D scene is the kinematic chain of ``flexible.py`` (linear beams, exact tip-section rotation), with every
deflection and tip slope multiplied by the exaggeration factor k so that millimetres show:

    arm j, body axes:   root_j + C_j (x, k v(x), k w(x)),   v, w = sum_n phi_n(x) q_n (lateral, vertical)
    tip section:        t = (L, k v(L), k w(L)),   R_u = R_z(k v'(L)) R_y(-k w'(L))
    rotor point:        t + R_u R_x(beta_j) (m0 + R_z(psi_j + pi b) (r, k lag(r), k flap(r))),   m0 = (0, 0, -mast)

Sinks (any combination): an ``.rrd`` file, a native viewer spawned for the run, a running viewer reached by URL,
and a gRPC server with a headless web viewer, both bound to 127.0.0.1 only.  A file is complete (it has its footer
and passes ``rerun rrd verify``) once :meth:`Recorder.close` has run: at the end of a ``with`` block (also on an
exception or Ctrl-C), from a SIGTERM handler that closes or raises, or at interpreter exit (``atexit``).

The file is written without a footer while recording, and the footer is added when it is closed: Rerun's file sink
would keep one row of its footer's chunk manifest in memory per chunk until the end (about 1.1 kB per chunk here:
the 23 ``send_columns`` of a rigid run's batch make 331 000 chunks per simulated hour, +340-400 MB of resident
memory per hour; rerun-io/rerun#12623).  See :class:`RecordingSession`.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, NamedTuple, Sequence
from urllib.parse import quote

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..dynamics.simulation import Simulation, State
from ..dynamics.structure import ARM_DIRECTIONS, BLADE_DIRECTIONS, build_tables
from ..vehicle import GRAVITY_M_S2, Vehicle

if TYPE_CHECKING:
    from ..sitl.sensors import ImuSample

TIMELINE = "sim_time"
LOCALHOST = "127.0.0.1"
VIEWER_PORT = 9876  # the native viewer's usual port: a viewer already listening there is reused
SERVE_GRPC_PORT = 9877  # gRPC server of --serve-web (not 9876, so that it can run next to a native viewer)
SERVE_WEB_PORT = 9090  # HTTP port of the web viewer
START_TIMEOUT_S = 15.0  # for a spawned viewer or web viewer to start listening
POLL_S = 0.05
STOP_TIMEOUT_S = 5.0  # for a started web viewer to exit on SIGTERM before it is killed
FLUSH_TIMEOUT_S = 5.0  # a sink that cannot take the data by then (an unreachable viewer) is given up
_NO_FOOTER_WARNING = b"write_footer=false"  # Rerun's warning on opening a footerless file sink (the footer follows)
DISPLAY_FRACTION = 0.25  # default exaggeration: the hover arm-tip deflection is drawn at ~1/4 of the arm length
ROW_CAPACITY = 1024  # states buffered at most between two sends
# Simulated seconds per send.  Each send is one chunk per entity (about 30): with a live viewer, a quarter second of
# latency; to a file alone, 2 s, which costs 4 times less time per simulated second (measured: log_state 17 % ->
# 5 % of a flexible run at 11 x real time) and makes 8 times fewer chunks (a smaller file and a faster close).
LIVE_BATCH_S = 0.25
FILE_BATCH_S = 2.0
ACTUATOR_NAMES = ("motor1", "motor2", "motor3", "motor4", "swivel1", "swivel3")
_TIME_EPS_S = 1e-9
_DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
_ROTOR_COLORS = np.array([[230, 60, 50], [60, 170, 70], [50, 110, 230], [240, 160, 30]], dtype=np.uint8)

# columns of the per-state buffer; the modal coordinates follow from _MODAL on
_POS, _VEL, _QUAT, _SPEED, _THRUST, _SWIVEL, _AZIMUTH = (
    slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 14), slice(14, 18), slice(18, 22), slice(22, 26)
)
_ARM_TIP, _BLADE_TIP, _MODAL = 26, 34, 50
_XYZW = [7, 8, 9, 6]  # the quaternion's columns in Rerun's (x, y, z, w) order

_SCALARS = rr.Scalars.descriptor_scalars()

Series = tuple[str, list[str], Callable[[np.ndarray], np.ndarray]]  # entity under series/, names, rows -> values


class RecordingError(RuntimeError):
    """A sink cannot be opened (viewer or web viewer not starting, port taken) or the recorder is closed."""


class OverheadTiming(NamedTuple):
    """Wall seconds of the same run without and with a recorder (file sink): see :func:`recording_overhead`.

    ``recorder_s`` is the part of ``recorded_s`` spent inside the recorder (construction, ``log_state``, close),
    ``open_close_s`` the construction and close alone (a fixed cost: close adds the file's footer, about 0.1 s).
    """

    plain_s: float
    recorded_s: float
    recorder_s: float
    open_close_s: float

    @property
    def overhead_percent(self) -> float:
        """Slow-down of the recorded run against the plain one (includes the machine's run-to-run noise)."""
        return 100.0 * (self.recorded_s / self.plain_s - 1.0)

    @property
    def recorder_percent(self) -> float:
        """Time in the recorder against the rest of the same recorded run (insensitive to run-to-run noise)."""
        return 100.0 * self.recorder_s / (self.recorded_s - self.recorder_s)

    @property
    def logging_percent(self) -> float:
        """The same for ``log_state`` alone: the recorder's cost per simulated second, without the fixed cost."""
        return 100.0 * (self.recorder_s - self.open_close_s) / (self.recorded_s - self.recorder_s)


def default_exaggeration(vehicle: Vehicle) -> float:
    """Deflection scale factor that draws the hover arm-tip deflection at about a quarter of the arm length.

    The hover deflection is that of a cantilever (EI, length L, weight rho A g per length) under the net tip load
    M g / 4 - m_tip g: d = F L^3 / (3 EI) - rho A g L^4 / (8 EI) (11.5 mm for the paper's XSF).  The factor
    DISPLAY_FRACTION L / |d| is rounded to 1, 2 or 5 times a power of ten, and is at least 1: 5 for the paper's
    vehicle (58 mm drawn for 11.5 mm), 500 for the carbon-fibre one.
    """
    arm = vehicle.arm
    ei, length = arm.bending_stiffness_nm2, arm.length_m
    tip_load = GRAVITY_M_S2 * (vehicle.total_mass_kg / 4.0 - vehicle.mass_at_arm_tip_kg)
    deflection = abs(
        tip_load * length**3 / (3.0 * ei) - arm.mass_per_length_kg_m * GRAVITY_M_S2 * length**4 / (8.0 * ei)
    )
    if deflection == 0.0:
        return 1.0
    raw = DISPLAY_FRACTION * length / deflection
    if raw <= 1.0:
        return 1.0
    decade = 10.0 ** math.floor(math.log10(raw))
    return min((c * decade for c in (1.0, 2.0, 5.0, 10.0)), key=lambda c: abs(math.log(raw / c)))


class SceneGeometry:
    """The deflected arms and blades of a vehicle in body axes, rebuilt from modal coordinates.

    Built from the simulation's vehicle, layout and mode-shape tables (``sim.discretisation``): the arms are
    sampled at the root, the quadrature points and the tip, the blades at the rotor axis, the blade root, the
    quadrature points and the tip.  ``exaggeration`` multiplies every deflection and tip slope.
    """

    def __init__(self, sim: Simulation, exaggeration: float) -> None:
        vehicle, layout, disc = sim.vehicle, sim.layout, sim.discretisation
        tables, _, _ = build_tables(vehicle)
        self.frames = tables.arm_frame  # (4, 3, 3) columns: arm axes in body axes
        self.roots = tables.arm_root  # (4, 3)
        self.mast_m = vehicle.rotor.mast_height_m
        self.exaggeration = float(exaggeration)
        self.arm_modes, self.per_rotor = layout.arm_modes, layout.per_rotor
        self.blade_lag_modes, self.blade_modes = layout.blade_lag_modes, layout.blade_modes
        arm, blade = vehicle.arm, vehicle.blade
        if disc.arm_table is not None:
            t = disc.arm_table
            self.arm_x = np.concatenate([[0.0], t.x, [arm.length_m]])
            phi = np.column_stack([np.zeros(t.n_modes), t.phi, t.phi_tip])
            self.arm_phi, self.arm_dphi_tip = phi[: self.arm_modes], t.dphi_tip[: self.arm_modes]
        else:
            self.arm_x = np.array([0.0, arm.length_m])
            self.arm_phi, self.arm_dphi_tip = np.zeros((0, 2)), np.zeros(0)
        if disc.blade_table is not None:
            t = disc.blade_table
            span = np.concatenate([[0.0], t.x, [blade.length_m]])  # from the blade root
            self.blade_r = np.concatenate([[0.0], blade.hub_radius_m + span])  # from the rotor axis
            self.blade_phi = np.column_stack([np.zeros((t.n_modes, 2)), t.phi, t.phi_tip])[: self.blade_modes]
        else:
            self.blade_r = np.array([0.0, blade.hub_radius_m, blade.hub_radius_m + blade.length_m])
            self.blade_phi = np.zeros((0, 3))

    def strips(
        self, modal_coords: np.ndarray, azimuth_rad: np.ndarray, swivel_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Arm and blade polylines for F frames, body axes (m).

        ``modal_coords`` (F, n_flexible), ``azimuth_rad`` and ``swivel_rad`` (F, 4).  Returns the arms (F, 4, Na + 1,
        3), root to tip then up the mast to the rotor centre, and the blades (F, 8, Nb, 3) in the order 1a, 1b, 2a,
        ..., 4b, from the rotor centre through the blade root to the tip.
        """
        frames = modal_coords.shape[0]
        nam, nbl, nbm = self.arm_modes, self.blade_lag_modes, self.blade_modes
        q = self.exaggeration * modal_coords.reshape(frames, 4, self.per_rotor)
        lateral = q[..., :nam] @ self.arm_phi  # (F, 4, Na)
        vertical = q[..., nam : 2 * nam] @ self.arm_phi
        arm = np.stack([np.broadcast_to(self.arm_x, lateral.shape), lateral, vertical], axis=-1)
        tip = arm[..., -1, :]  # (F, 4, 3), arm axes
        section = _rot_z(q[..., :nam] @ self.arm_dphi_tip) @ _rot_y(-(q[..., nam : 2 * nam] @ self.arm_dphi_tip))
        carrier = section @ _rot_x(swivel_rad)  # rotor frame (before the azimuth) -> arm axes: R_u R_x(beta)
        centre = tip - self.mast_m * carrier[..., :, 2]
        start = 2 * nam + (nbl + nbm) * np.arange(2)
        lag = np.stack([q[..., s : s + nbl] @ self.blade_phi[:nbl] for s in start], axis=2)  # (F, 4, 2, Nb)
        flap = np.stack([q[..., s + nbl : s + nbl + nbm] @ self.blade_phi for s in start], axis=2)
        psi = azimuth_rad[..., None, None] + np.array([0.0, math.pi])[:, None]  # (F, 4, 2, 1)
        c, s = np.cos(psi), np.sin(psi)
        rotor = np.stack([c * self.blade_r - s * lag, s * self.blade_r + c * lag, flap - self.mast_m], axis=-1)
        blades = tip[:, :, None, None, :] + np.einsum("fjab,fjkpb->fjkpa", carrier, rotor)
        arms = np.concatenate([arm, centre[:, :, None, :]], axis=2)
        arms_body = np.einsum("jab,fjpb->fjpa", self.frames, arms) + self.roots[:, None, :]
        blades_body = np.einsum("jab,fjkpb->fjkpa", self.frames, blades) + self.roots[:, None, None, :]
        return arms_body, blades_body.reshape(frames, 8, -1, 3)


def _rot_x(angle: np.ndarray) -> np.ndarray:
    c, s, one, zero = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([one, zero, zero, zero, c, -s, zero, s, c], axis=-1).reshape(*angle.shape, 3, 3)


def _rot_y(angle: np.ndarray) -> np.ndarray:
    c, s, one, zero = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([c, zero, s, zero, one, zero, -s, zero, c], axis=-1).reshape(*angle.shape, 3, 3)


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s, one, zero = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([c, -s, zero, s, c, zero, zero, zero, one], axis=-1).reshape(*angle.shape, 3, 3)


class RecordingSession:
    """One Rerun recording stream and the sinks it sends to; a context manager (closes on exit).

    A :class:`Recorder` given sinks opens its own session.  Runs shown side by side in one recording share one
    session that outlives their recorders, which may then be built and closed one after the other: ``xsf-sitl
    compare`` flies the flexible and then the rigid model (the paper's Figs. 5-7) into one stream, each recorder
    with its ``prefix`` ("world/flexible", "world/rigid") and ``recording=session.recording``.

    Sinks (any combination, at least one): ``path`` an ``.rrd`` file; ``spawn`` a native viewer on
    127.0.0.1:``viewer_port``; ``connect`` a running viewer's gRPC URL; ``serve_web`` a gRPC server on
    127.0.0.1:``grpc_port`` and a web viewer on 127.0.0.1:``web_port`` (:attr:`web_url`).  ``prefixes``: the runs'
    entity paths, for the default blueprint (:func:`build_blueprint`); ``name``: the recording's name in the viewer.

    Memory: the file sink is opened with ``write_footer=False`` and :meth:`close` adds the footer afterwards
    (:func:`_add_footer`: ``rerun rrd filter`` in a child process streams the file into a copy with its footer,
    which replaces it), so that resident memory stays flat however long the run.  A sink that writes the footer
    itself keeps each chunk's manifest row (chunk id, byte span, and a start, end, row count and static flag for
    every index column: 25 static components, ``sim_time`` and 4 temporal components here) in memory until the file
    is closed (``RrdManifestBuilder`` in ``re_log_encoding``, rerun-io/rerun#12623).  Measured with
    ``tools/memory_check.py`` (rerun-sdk 0.41, rigid hover, 60 simulated minutes, 331 000 chunks, 790 MB of file):
    footer by the sink, RSS 306 -> 643 MB from minute 5 to 60; footer at close, 288 -> 294 MB, but closing takes
    23 s instead of under 1 s, with the child peaking at 640 MB (it holds the manifest while it rewrites the file).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        spawn: bool = False,
        connect: str | None = None,
        serve_web: bool = False,
        prefixes: Sequence[str] = ("world",),
        name: str | None = None,
        application_id: str = "xsf_sitl",
        viewer_port: int = VIEWER_PORT,
        grpc_port: int = SERVE_GRPC_PORT,
        web_port: int = SERVE_WEB_PORT,
    ) -> None:
        if not (path is not None or spawn or connect is not None or serve_web):
            raise ValueError("nothing to record to: give a path, spawn, connect or serve_web")
        self.web_url: str | None = None
        self._web_process: subprocess.Popen | None = None
        self._closed = False
        self._path = None if path is None else Path(path)
        self.recording = rr.RecordingStream(application_id)
        try:
            sinks = self._open_sinks(path, spawn, connect, serve_web, viewer_port, grpc_port, web_port)
            with _dropping_stderr_lines(_NO_FOOTER_WARNING):  # the footer is added by close()
                self.recording.set_sinks(*sinks, default_blueprint=build_blueprint(prefixes))
        except BaseException:
            self._stop_web_viewer()
            raise
        if name is not None:
            self.recording.send_recording_name(name)
        atexit.register(self.close)

    def _open_sinks(
        self,
        path: str | Path | None,
        spawn: bool,
        connect: str | None,
        serve_web: bool,
        viewer_port: int,
        grpc_port: int,
        web_port: int,
    ) -> list:
        sinks: list = []
        if path is not None:
            open(path, "wb").close()  # a plain OSError (missing directory, permission) rather than Rerun's
            sinks.append(rr.FileSink(str(path), write_footer=False))  # close() adds the footer: see the class
        if spawn:
            sinks.append(_grpc_sink(_start_viewer(viewer_port)))
        if connect is not None:
            sinks.append(_grpc_sink(connect))
        if serve_web:
            for port in (grpc_port, web_port):
                if _listening(port):
                    raise RecordingError(f"port {LOCALHOST}:{port} is already in use")
            server = rr.GrpcServerSink(bind_ip=LOCALHOST, port=grpc_port)
            sinks.append(server)
            self._web_process = _start_process(
                ["--serve-web", "--bind", LOCALHOST, "--web-viewer-port", str(web_port), server.uri],
                web_port,
                "the Rerun web viewer",
            )
            self.web_url = f"http://{LOCALHOST}:{web_port}/?url={quote(server.uri, safe='')}"
        return sinks

    def _stop_web_viewer(self) -> None:
        proc, self._web_process = self._web_process, None
        if proc is not None:
            _stop_process(proc)

    def close(self) -> None:
        """Flush (an unreachable viewer is given up with a warning; the file still gets its footer), disconnect
        the sinks, stop the web viewer this session started and add the file's footer: idempotent."""
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            warnings.warn(f"Rerun recording: {exc}", RuntimeWarning, stacklevel=2)
        finally:
            self.recording.disconnect()  # the file sink has written and closed the file when this returns
            self._stop_web_viewer()
            if self._path is not None:
                _add_footer(self._path)

    def __enter__(self) -> RecordingSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recorder:
    """Records states of one simulation to Rerun; a context manager (closes on exit).

    ``sim``: read once, at construction (vehicle, layout, mode shapes).  Sinks, any combination, at least one:
    ``path`` an ``.rrd`` file; ``spawn`` a native viewer on 127.0.0.1:``viewer_port`` (reused if one is already
    listening there); ``connect`` the gRPC URL of a running viewer or server (``rerun+http://HOST:PORT/proxy``);
    ``serve_web`` a gRPC server on 127.0.0.1:``grpc_port`` and a web viewer on 127.0.0.1:``web_port``
    (:attr:`web_url`); these open the recorder's own :class:`RecordingSession`, closed with it.  Or ``recording``:
    an open stream of another recorder or of a :class:`RecordingSession` (a side-by-side comparison, with another
    ``prefix``); its owner holds the sinks and must be closed last.

    ``scene_rate_hz``: rate of the 3D scene; ``exaggeration``: deflection scale of the 3D scene (default
    :func:`default_exaggeration`); ``prefix``: entity path of this run ("world"; e.g. "world/flexible" and
    "world/rigid" for two runs in one recording); ``batch_s``: simulated seconds of data per send, the latency of
    a live viewer (default: ``LIVE_BATCH_S`` with a viewer or a shared stream, ``FILE_BATCH_S`` to a file alone).
    """

    def __init__(
        self,
        sim: Simulation,
        path: str | Path | None = None,
        *,
        spawn: bool = False,
        connect: str | None = None,
        serve_web: bool = False,
        scene_rate_hz: float = 50.0,
        exaggeration: float | None = None,
        application_id: str = "xsf_sitl",
        prefix: str = "world",
        recording: rr.RecordingStream | None = None,
        batch_s: float | None = None,
        viewer_port: int = VIEWER_PORT,
        grpc_port: int = SERVE_GRPC_PORT,
        web_port: int = SERVE_WEB_PORT,
    ) -> None:
        if exaggeration is None:
            exaggeration = default_exaggeration(sim.vehicle)
        if batch_s is None:
            live = spawn or connect is not None or serve_web or recording is not None
            batch_s = LIVE_BATCH_S if live else FILE_BATCH_S
        for name, value in (("scene_rate_hz", scene_rate_hz), ("exaggeration", exaggeration), ("batch_s", batch_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        prefix = prefix.strip("/")
        if not prefix:
            raise ValueError("prefix must name an entity path, e.g. 'world'")
        if recording is not None and (path is not None or spawn or connect is not None or serve_web):
            raise ValueError("a recorder given a recording uses its sinks: pass no path, spawn, connect or serve_web")
        self.prefix = prefix
        self.exaggeration = float(exaggeration)
        self.scene_rate_hz = float(scene_rate_hz)
        self._geometry = SceneGeometry(sim, self.exaggeration)
        self._batch_s = float(batch_s)
        self._scene_period_s = 1.0 / self.scene_rate_hz
        self._next_scene_s = -math.inf
        self._last_time_s = 0.0
        self._trail_end: np.ndarray | None = None
        self._scene_rows: list[int] = []
        self._state = _Buffer(_MODAL + sim.layout.flexible_dofs)
        self._imu = _Buffer(6)
        self._actuators = _Buffer(len(ACTUATOR_NAMES))
        self._series = _state_series(sim)
        self._closed = False
        self._session: RecordingSession | None = None
        if recording is None:
            self._session = RecordingSession(
                path,
                spawn=spawn,
                connect=connect,
                serve_web=serve_web,
                prefixes=[prefix],
                name=f"{sim.vehicle.name} {sim.model}",
                application_id=application_id,
                viewer_port=viewer_port,
                grpc_port=grpc_port,
                web_port=web_port,
            )
            recording = self._session.recording
        self.recording = recording
        self.web_url = self._session.web_url if self._session is not None else None
        self._log_static(sim)
        atexit.register(self.close)

    # ------------------------------------------------------------------------------------------------ static
    def _log_static(self, sim: Simulation) -> None:
        rec, p, vehicle = self.recording, self.prefix, sim.vehicle
        rec.log(p.split("/")[0], rr.ViewCoordinates.FRD, static=True)  # world NED: x north, y east, z down
        rec.log(
            f"{p}/info",
            rr.AnyValues(
                vehicle=vehicle.name,
                model=sim.model,
                exaggeration=self.exaggeration,
                scene_rate_hz=self.scene_rate_hz,
            ),
            static=True,
        )
        rec.log(f"{p}/info", rr.TextDocument(_info_text(sim, self), media_type=rr.MediaType.MARKDOWN), static=True)
        body = vehicle.central_body
        rec.log(f"{p}/vehicle", rr.TransformAxes3D(0.1), static=True)
        rec.log(
            f"{p}/vehicle/body",
            rr.Cylinders3D(lengths=[body.height_m], radii=[body.radius_m], colors=[[150, 150, 160]]),
            static=True,
        )
        feet = np.array(vehicle.landing_gear.feet_m, dtype=float)
        tops = feet.copy()
        tops[:, 2] = 0.5 * body.height_m
        rec.log(
            f"{p}/vehicle/landing_gear",
            rr.LineStrips3D(np.stack([tops, feet], axis=1), radii=0.004, colors=[90, 90, 90]),
            static=True,
        )
        arm_radius = 0.5 * vehicle.arm.outer_diameter_m
        rec.log(
            f"{p}/vehicle/arms",
            rr.LineStrips3D.from_fields(
                radii=[arm_radius] * 4,
                colors=_ROTOR_COLORS,
                labels=[f"arm{j + 1}" for j in range(4)],
                show_labels=False,
            ),
            static=True,
        )
        rec.log(
            f"{p}/vehicle/blades",
            rr.LineStrips3D.from_fields(
                radii=[0.25 * vehicle.blade.chord_m] * 8,
                colors=np.repeat(_ROTOR_COLORS // 2 + 100, 2, axis=0),
                labels=[f"blade{j + 1}{tag}" for j in range(4) for tag in "ab"],
                show_labels=False,
            ),
            static=True,
        )
        rec.log(f"{p}/trail", rr.LineStrips3D.from_fields(radii=[0.005], colors=[[250, 200, 0]]), static=True)
        rec.log(
            f"{p}/waypoints",
            rr.Points3D.from_fields(radii=[0.06], colors=[[200, 0, 200]]),
            rr.LineStrips3D.from_fields(radii=[0.01], colors=[[200, 0, 200]]),
            static=True,
        )
        run = f"{p.rsplit('/', 1)[1]} " if "/" in p else ""  # "world/rigid": "rigid north", ... in shared plots
        named: list[tuple[str, Sequence[str]]] = [(name, names) for name, names, _ in self._series]
        named += [("imu/accel_m_s2", "xyz"), ("imu/gyro_rad_s", "xyz"), ("actuators", ACTUATOR_NAMES)]
        for name, names in named:
            rec.log(f"{p}/series/{name}", rr.SeriesLines(names=[run + n for n in names]), static=True)

    # ------------------------------------------------------------------------------------------------ logging
    def log_state(
        self, state: State, actuators: Sequence[float] | None = None, imu: ImuSample | None = None
    ) -> None:
        """Buffer one state (call it every exchange), with the actuator commands that follow it and its IMU sample.

        ``actuators``: the six commands of ``Simulation.step``, motors 1..4 (0..1) then the swivels of rotors 1 and
        3 (-1..1); ``imu``: a :class:`~xsf_sitl.sitl.sensors.ImuSample` (specific force and rate, body FRD).
        """
        if self._closed:
            raise RecordingError("log_state() on a closed Recorder")
        commands = None
        if actuators is not None:
            commands = np.asarray(actuators, dtype=float)
            if commands.shape != (len(ACTUATOR_NAMES),):
                raise ValueError(f"actuators must be the 6 values {ACTUATOR_NAMES}, got shape {commands.shape}")
        t = float(state.time_s)
        buffered = self._state
        if buffered.count and (buffered.full or t - buffered.times[0] >= self._batch_s - _TIME_EPS_S):
            self._emit()
        buffered.push(
            t,
            state.position_ned_m,
            state.velocity_ned_m_s,
            state.attitude_wxyz,
            state.rotor_speed_rad_s,
            state.rotor_thrust_n,
            state.swivel_rad,
            state.rotor_azimuth_rad,
            state.arm_tip_deflection_m.reshape(-1),
            state.blade_tip_deflection_m.reshape(-1),
            state.modal_coords,
        )
        if commands is not None:
            self._actuators.push(t, commands)
        if imu is not None:
            self._imu.push(t, imu.accel_frd_m_s2, imu.gyro_frd_rad_s)
        if t + _TIME_EPS_S >= self._next_scene_s:
            self._scene_rows.append(buffered.count - 1)
            following = self._next_scene_s + self._scene_period_s
            self._next_scene_s = following if following > t + _TIME_EPS_S else t + self._scene_period_s
        self._last_time_s = t

    def log_waypoints(self, ned_points: Sequence[Sequence[float]]) -> None:
        """The mission's waypoints (NED, m, from home) as points joined by a path, from the latest state's time on."""
        if self._closed:
            raise RecordingError("log_waypoints() on a closed Recorder")
        points = np.asarray(ned_points, dtype=float).reshape(-1, 3)
        labels = [f"wp{i + 1}" for i in range(len(points))]
        self.recording.send_columns(
            f"{self.prefix}/waypoints",
            indexes=[rr.TimeColumn(TIMELINE, duration=[self._last_time_s])],
            columns=[
                *rr.Points3D.columns(positions=points, labels=labels).partition([len(points)]),
                *rr.LineStrips3D.columns(strips=points[None]),
            ],
        )

    def flush(self) -> None:
        """Send everything buffered and wait (at most FLUSH_TIMEOUT_S) until the sinks have it."""
        if self._closed:
            return
        self._emit()
        self.recording.flush(timeout_sec=FLUSH_TIMEOUT_S)

    def close(self) -> None:
        """Send what is buffered, then (if this recorder opened its own session) close the sinks: idempotent.

        A sink that cannot be flushed (an unreachable viewer) is given up with a warning; the file sink still gets
        its footer.
        """
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self.close)
        try:
            self._emit()
        finally:
            if self._session is not None:
                self._session.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------------------------------------ sending
    def _emit(self) -> None:
        """Send the buffered rows as columns.

        The buffers are emptied before anything is sent, so a re-entrant call (``close`` from a signal handler that
        interrupted a send) sends nothing twice."""
        times, rows = self._state.take()
        scene, self._scene_rows = self._scene_rows, []
        imu_times, imu = self._imu.take()
        act_times, act = self._actuators.take()
        rec, p = self.recording, self.prefix
        if times.size:
            index = [rr.TimeColumn(TIMELINE, duration=times)]
            for name, _, values in self._series:
                rec.send_columns(f"{p}/series/{name}", indexes=index, columns=[_scalar_column(values(rows))])
        if scene:
            self._emit_scene(times[scene], rows[scene])
        if imu_times.size:
            index = [rr.TimeColumn(TIMELINE, duration=imu_times)]
            rec.send_columns(f"{p}/series/imu/accel_m_s2", indexes=index, columns=[_scalar_column(imu[:, :3])])
            rec.send_columns(f"{p}/series/imu/gyro_rad_s", indexes=index, columns=[_scalar_column(imu[:, 3:])])
        if act_times.size:
            index = [rr.TimeColumn(TIMELINE, duration=act_times)]
            rec.send_columns(f"{p}/series/actuators", indexes=index, columns=[_scalar_column(act)])

    def _emit_scene(self, times: np.ndarray, rows: np.ndarray) -> None:
        rec, p, n = self.recording, self.prefix, len(times)
        index = [rr.TimeColumn(TIMELINE, duration=times)]
        position = rows[:, _POS]
        rec.send_columns(
            f"{p}/vehicle",
            indexes=index,
            columns=rr.Transform3D.columns(translation=position, quaternion=rows[:, _XYZW]),
        )
        arms, blades = self._geometry.strips(rows[:, _MODAL:], rows[:, _AZIMUTH], rows[:, _SWIVEL])
        rec.send_columns(
            f"{p}/vehicle/arms",
            indexes=index,
            columns=rr.LineStrips3D.columns(strips=arms.reshape(4 * n, -1, 3)).partition(np.full(n, 4)),
        )
        rec.send_columns(
            f"{p}/vehicle/blades",
            indexes=index,
            columns=rr.LineStrips3D.columns(strips=blades.reshape(8 * n, -1, 3)).partition(np.full(n, 8)),
        )
        previous = np.concatenate([[position[0] if self._trail_end is None else self._trail_end], position[:-1]])
        self._trail_end = position[-1].copy()
        rec.send_columns(
            f"{p}/trail",
            indexes=index,
            columns=rr.LineStrips3D.columns(strips=np.stack([previous, position], axis=1)),
        )


class _Buffer:
    """Rows of floats with their times, filled one state at a time and taken out as a block."""

    def __init__(self, width: int) -> None:
        self.times = np.empty(ROW_CAPACITY)
        self.rows = np.empty((ROW_CAPACITY, width))
        self.count = 0

    @property
    def full(self) -> bool:
        return self.count == ROW_CAPACITY

    def push(self, t: float, *parts: np.ndarray) -> None:
        np.concatenate(parts, out=self.rows[self.count])
        self.times[self.count] = t
        self.count += 1

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        n, self.count = self.count, 0
        return self.times[:n].copy(), self.rows[:n].copy()


def _scalar_column(values: np.ndarray) -> rr.ComponentColumn:
    """Rows of ``values`` (n, k) as a Scalars column of n rows of k series: ``Scalars.columns`` without its
    per-call conversions, which cost more than the send itself."""
    n, k = values.shape
    batch = rr.components.ScalarBatch(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
    return rr.ComponentColumn(_SCALARS, batch, offsets=np.arange(0, n * k + 1, k, dtype=np.int32))


def _columns(columns: slice, scale: float = 1.0) -> Callable[[np.ndarray], np.ndarray]:
    """The buffered rows' ``columns``, times ``scale``."""
    return lambda rows: scale * rows[:, columns]


def _euler_deg(rows: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) in degrees of the quaternions in the rows, as ``rotation.euler_from_quat``."""
    w, x, y, z = rows[:, _QUAT].T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(np.column_stack([roll, pitch, yaw]))


def _state_series(sim: Simulation) -> list[Series]:
    """Every time series taken from the state: (entity under series/, series names, buffered rows -> values)."""
    rotors = [f"rotor{j + 1}" for j in range(4)]
    ned = ["north", "east", "down"]
    series: list[Series] = [
        ("position_m", ned, _columns(_POS)),
        ("velocity_m_s", ned, _columns(_VEL)),
        ("attitude_deg", ["roll", "pitch", "yaw"], _euler_deg),
        ("rotor_speed_rad_s", rotors, _columns(_SPEED)),
        ("rotor_thrust_n", rotors, _columns(_THRUST)),
        ("swivel_deg", rotors, _columns(_SWIVEL, 180.0 / math.pi)),
    ]
    for j in range(4):
        o = _ARM_TIP + 2 * j
        arm = f"arm{j + 1}"
        names = [f"{arm} lateral", f"{arm} vertical"]
        series.append((f"arm_tip_deflection_mm/{arm}", names, _columns(slice(o, o + 2), 1e3)))
    for j in range(4):
        for b, tag in enumerate("ab"):
            o = _BLADE_TIP + 4 * j + 2 * b
            blade = f"blade{j + 1}{tag}"
            names = [f"{blade} lag", f"{blade} flap"]
            series.append((f"blade_tip_deflection_mm/{blade}", names, _columns(slice(o, o + 2), 1e3)))
    for name, kind, first, modes in sim.flexible_bodies:
        directions = ARM_DIRECTIONS if kind == "arm" else BLADE_DIRECTIONS
        names = [f"{name} {d}{n + 1}" for d, count in zip(directions, modes) for n in range(count)]
        o = _MODAL + first - 6
        series.append((f"modal_coords_mm/{name}", names, _columns(slice(o, o + sum(modes)), 1e3)))
    return series


def _info_text(sim: Simulation, recorder: Recorder) -> str:
    return "\n".join(
        [
            f"# {sim.vehicle.name}, {sim.model} model",
            "",
            f"- 3D deflections (arms and blades) exaggerated **x{recorder.exaggeration:g}**;"
            " the time series are true values.",
            f"- 3D scene at {recorder.scene_rate_hz:g} Hz, time series at every exchange, timeline `{TIMELINE}`"
            " (simulated seconds).",
            "- World NED (x north, y east, z down) from home; vehicle frame FRD (x forward, y right, z down).",
            "- Arm deflections (lateral, vertical) in the arm's axes (z down); blade deflections (lag, flap).",
        ]
    )


# ---------------------------------------------------------------------------------------------- blueprint
def build_blueprint(prefixes: Sequence[str] = ("world",)) -> rrb.Blueprint:
    """3D view of the runs at ``prefixes`` (their trails shown from the start up to the time cursor) beside tabs of
    time-series plots.

    The 3D view's origin is the first path component of the first prefix (where the NED view coordinates are):
    runs shown together should share it, e.g. "world/flexible" and "world/rigid".
    """
    prefixes = [p.strip("/") for p in prefixes]
    trail_range = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )

    def plot(title: str, entity: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=title, origin="/", contents=[f"+ /{p}/series/{entity}/**" for p in prefixes])

    scene = rrb.Spatial3DView(
        name="XSF",
        origin=f"/{prefixes[0].split('/')[0]}",
        contents=[f"+ /{p}/**" for p in prefixes] + [f"- /{p}/series/**" for p in prefixes],
        overrides={f"/{p}/trail": trail_range for p in prefixes},
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            scene,
            rrb.Vertical(
                rrb.Tabs(
                    plot("Position NED [m]", "position_m"),
                    plot("Velocity NED [m/s]", "velocity_m_s"),
                    plot("Attitude [deg]", "attitude_deg"),
                ),
                rrb.Tabs(
                    plot("Rotor speed [rad/s]", "rotor_speed_rad_s"),
                    plot("Thrust [N]", "rotor_thrust_n"),
                    plot("Swivel [deg]", "swivel_deg"),
                ),
                rrb.Tabs(
                    plot("Arm tips [mm]", "arm_tip_deflection_mm"),
                    plot("Blade tips [mm]", "blade_tip_deflection_mm"),
                    plot("Modal coordinates [mm]", "modal_coords_mm"),
                ),
                rrb.Tabs(
                    plot("Actuators", "actuators"),
                    plot("IMU specific force [m/s^2]", "imu/accel_m_s2"),
                    plot("IMU rate [rad/s]", "imu/gyro_rad_s"),
                    rrb.TextDocumentView(name="Info", origin=f"/{prefixes[0]}/info"),
                ),
            ),
            column_shares=[3, 2],
        )
    )


# ---------------------------------------------------------------------------------------------- the file
def _add_footer(path: Path) -> None:
    """Give the complete but footerless ``.rrd`` at ``path`` its footer (the manifest of its chunks).

    ``rerun rrd filter`` (nothing filtered out) streams the file into a sibling file with the same messages and a
    footer, which then replaces it; resident memory of this process is not involved (the child's is, briefly: the
    manifest of the file's chunks).  On any failure the footerless file is kept as it is, with a warning: it holds
    all the data, and the viewer and ``RrdReader`` read it.  Only a regular file is rewritten (a symlink's target).
    """
    target = Path(os.path.realpath(path))
    try:
        if not stat.S_ISREG(target.stat().st_mode):
            return
    except OSError:
        return
    partial = target.with_name(f".{target.name}.{os.getpid()}.footer.rrd")
    try:
        result = subprocess.run(
            [*_rerun_command(), "rrd", "filter", str(target), "--output", str(partial)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env={**os.environ, "RERUN_APP_ONLY": "true"},
            check=False,
        )
        if result.returncode != 0 or not partial.is_file():
            message = result.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise OSError(f"rerun rrd filter exited with code {result.returncode}: {message[0]}")
        shutil.copymode(target, partial)
        os.replace(partial, target)
    except OSError as exc:
        warnings.warn(f"Rerun recording {path}: footer not written ({exc}); the file is complete without it",
                      RuntimeWarning, stacklevel=3)
    finally:
        partial.unlink(missing_ok=True)


@contextlib.contextmanager
def _dropping_stderr_lines(marker: bytes) -> Iterator[None]:
    """What is written to file descriptor 2 inside the block (Rust's log lines) is written back after it, but for
    the lines that contain ``marker``.  A plain block where descriptor 2 cannot be duplicated."""
    try:
        sys.stderr.flush()
        saved: int | None = os.dup(2)
    except (AttributeError, OSError, ValueError):
        saved = None
    if saved is None:
        yield
        return
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            yield
        finally:
            try:
                sys.stderr.flush()
            except (AttributeError, OSError, ValueError):
                pass
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            kept = [line for line in capture.read().splitlines(keepends=True) if marker not in line]
            if kept:
                os.write(2, b"".join(kept))


# ---------------------------------------------------------------------------------------------- processes
def _grpc_sink(url: str) -> rr.GrpcSink:
    try:
        return rr.GrpcSink(url)
    except RuntimeError as exc:  # a malformed URL
        raise ValueError(f"Rerun viewer URL {url!r}: {exc}") from None


def _listening(port: int) -> bool:
    try:
        with socket.create_connection((LOCALHOST, port), timeout=0.2):
            return True
    except OSError:
        return False


def _rerun_command() -> list[str]:
    exe = shutil.which("rerun")
    return [exe] if exe else [sys.executable, "-m", "rerun"]


def _start_process(args: list[str], port: int, what: str, hint: str = "") -> subprocess.Popen:
    """Start the Rerun CLI with ``args`` in its own session and wait until it listens on 127.0.0.1:``port``."""
    proc = subprocess.Popen(
        [*_rerun_command(), *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, "RERUN_APP_ONLY": "true"},
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while not _listening(port):
        code = proc.poll()
        if code is not None:
            raise RecordingError(f"{what} exited (code {code}) before listening on {LOCALHOST}:{port}{hint}")
        if time.monotonic() > deadline:
            _stop_process(proc)
            raise RecordingError(f"{what} did not listen on {LOCALHOST}:{port} within {START_TIMEOUT_S:g} s")
        time.sleep(POLL_S)
    return proc


def _start_viewer(port: int) -> str:
    """URL of a native viewer on 127.0.0.1:``port``, started (detached: it outlives the run) unless one is there.

    On Linux the viewer needs X11 or Wayland; without either it would open its port and then die, so it is not
    started at all.
    """
    if not _listening(port):
        if sys.platform.startswith("linux") and not any(map(os.environ.get, _DISPLAY_VARIABLES)):
            raise RecordingError(
                "the native Rerun viewer needs a display (DISPLAY or WAYLAND_DISPLAY is not set): "
                "record to a file, serve the web viewer, or connect to a viewer elsewhere"
            )
        _start_process(
            ["--port", str(port), "--bind", LOCALHOST, "--expect-data-soon"],
            port,
            "the Rerun viewer",
            hint=" (the native viewer needs a display: record to a file or serve the web viewer instead)",
        )
    return f"rerun+http://{LOCALHOST}:{port}/proxy"


def _stop_process(proc: subprocess.Popen) -> None:
    """Terminate a process started by ``_start_process`` and everything in its process group, and reap it.

    The ``rerun`` command may be a Python wrapper around the real binary: on POSIX the whole group is signalled and
    waited for (SIGKILL after STOP_TIMEOUT_S), so that its ports are closed when this returns.
    """
    if os.name != "posix":
        proc.terminate()
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return
    deadline = time.monotonic() + STOP_TIMEOUT_S
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        while time.monotonic() < deadline:
            proc.poll()  # reap the group leader, so that only live processes keep the group
            os.killpg(proc.pid, 0)  # ProcessLookupError once every process of the group has exited
            time.sleep(POLL_S)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


# ---------------------------------------------------------------------------------------------- overhead
def recording_overhead(
    vehicle: Vehicle,
    model: str = "flexible",
    duration_s: float = 2.0,
    exchange_s: float = 0.004,
    throttle: float = 0.6,
    repeats: int = 3,
) -> OverheadTiming:
    """Wall time of ``duration_s`` of an open-loop run (lift-off at ``throttle``), without and with a Recorder.

    The recorded run logs every ``exchange_s`` state with its actuator commands to an ``.rrd`` file in a temporary
    directory; its time includes building and closing the recorder.  Each run starts after one warm-up step; the
    two are alternated ``repeats`` times and the fastest of each kept (the least disturbed by other load).
    """
    motors, swivels = [throttle] * 4, [0.0, 0.0]
    steps = max(1, round(duration_s / exchange_s))

    def plain() -> float:
        sim = Simulation(vehicle, model)
        sim.step(motors, swivels, exchange_s)
        start = time.perf_counter()
        for _ in range(steps):
            sim.step(motors, swivels, exchange_s)
        return time.perf_counter() - start

    def recorded(directory: str) -> tuple[float, float, float]:
        sim = Simulation(vehicle, model)
        sim.step(motors, swivels, exchange_s)
        start = time.perf_counter()
        recorder = Recorder(sim, Path(directory) / "overhead.rrd")
        fixed = time.perf_counter() - start
        inside = fixed
        for _ in range(steps):
            state = sim.step(motors, swivels, exchange_s)
            before = time.perf_counter()
            recorder.log_state(state, actuators=motors + swivels)
            inside += time.perf_counter() - before
        before = time.perf_counter()
        recorder.close()
        end = time.perf_counter()
        return end - start, inside + end - before, fixed + end - before

    with tempfile.TemporaryDirectory() as directory:
        runs = [(plain(), recorded(directory)) for _ in range(max(1, repeats))]
    best = min((r for _, r in runs), key=lambda r: r[0])
    return OverheadTiming(plain_s=min(p for p, _ in runs), recorded_s=best[0], recorder_s=best[1],
                          open_close_s=best[2])
