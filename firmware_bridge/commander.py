"""Flight modes, arming, the mission executor, land detection and failsafes of the built-in firmware.

Modes use PX4's encoding so ground stations map them (HEARTBEAT custom_mode = main << 16 | sub << 24):
AUTO (4) with sub-modes TAKEOFF 2, LOITER 3 (hold), MISSION 4, RTL 5, LAND 6; POSCTL (3) is accepted as hold.

Behaviour (documented in README, "Built-in firmware"):
- Arming only on the ground with a valid position estimate; disarming only on the ground (or forced).
- Take-off climbs to the commanded altitude (NaN: MIS_TAKEOFF_ALT) above home and then holds (reached: the
  set-point there at rest, the vehicle within NAV_MC_ALT_RAD).
- Set-points: every position set-point in the air comes from the jerk-limited generator (``trajectory.py``, PX4's
  PositionSmoothing) on the leg from the previous waypoint to the current one, at the cruise speed (MPC_XY_CRUISE
  or DO_CHANGE_SPEED) and the climb and descent rates, with MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX and
  MPC_JERK_AUTO; its velocity and acceleration go to the controller as feed-forward; the yaw set-point turns at
  MPC_YAWRAUTO_MAX at most.
- Mission: items are flown in order.  A waypoint is reached (as PX4's) with the vehicle within NAV_ACC_RAD
  horizontally and NAV_MC_ALT_RAD vertically; where the vehicle stops (the next item is no waypoint elsewhere, or
  the turn is on the spot) also with the set-point at rest on it and a given yaw within MIS_YAW_ERR; a waypoint
  flown through (the next is a waypoint elsewhere) is passed at PX4's corner speed sqrt(MPC_ACC_HOR NAV_ACC_RAD
  tan(alpha / 2)) and left as soon as the vehicle or the set-point is within NAV_ACC_RAD, the generator turning
  onto the next leg.  NAV_LOITER_TIME waits param1 s; DO_CHANGE_SPEED sets the cruise speed; NAV_LAND lands and
  disarms; NAV_RETURN_TO_LAUNCH returns and lands.  The vehicle faces its direction of travel unless the item's
  param4 (yaw, deg) is given.
- Land: descend at MPC_LAND_SPEED over the current point. Land detector (as PX4's, on the vertical speed and the
  thrust, not on the estimated height or the horizontal speed, which estimation errors bias): once a descent was
  seen, ground contact is |v_down| < 0.25 m/s with the collective below 90 % of hover thrust for 0.3 s (below 1 m
  estimated height); in contact the vehicle is held level with the swivels centred and the thrust ramps down;
  landed after 1 s more of contact; then disarm.
- RTL: climb to at least 3 m above home, fly home, land.
- Failsafes: GPS lost for COM_POS_FS_DELAY (simulated time) while flying -> LAND; ground-station link lost (a
  station was heard, then none for COM_DL_LOSS_T of wall-clock time, the clock ground stations send heartbeats
  by) while flying -> NAV_DLL_ACT (2 RTL, 3 land, 0 nothing), not during a landing.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from xsf_sitl.wire.geodesy import Home, geodetic_to_ned, ned_to_geodetic
from xsf_sitl.wire.rotation import clip, dot3, norm3
from xsf_sitl.wire.mavlink import (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_MAIN_MODE_POSCTL,
                                   PX4_CUSTOM_SUB_MODE_AUTO_LAND, PX4_CUSTOM_SUB_MODE_AUTO_LOITER,
                                   PX4_CUSTOM_SUB_MODE_AUTO_MISSION, PX4_CUSTOM_SUB_MODE_AUTO_READY,
                                   PX4_CUSTOM_SUB_MODE_AUTO_RTL, PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF, mavlink,
                                   px4_custom_mode)

from .mission import MissionStore
from .params import Params
from .trajectory import Limits, PositionSmoothing, max_speed_from_distance, max_speed_in_waypoint

M = mavlink
RTL_MIN_ALT_M = 3.0
LIFTOFF_ALT_M = 0.3  # on the ground -> in the air above this estimated height
DESCENT_SEEN_M_S = 0.3  # a landing's descent has started once v_down exceeded this
CONTACT_SPEED_M_S = 0.25  # ground contact: |v_down| below this ...
CONTACT_THRUST_SHARE = 0.9  # ... with the collective below this share of hover thrust ...
CONTACT_TIME_S = 0.3  # ... for this long, below CONTACT_MAX_ALT_M estimated height
CONTACT_MAX_ALT_M = 1.0
LANDED_TIME_S = 1.0  # ground contact for this long more: landed


class FlightMode(Enum):
    """The built-in firmware's modes with their PX4 (main, sub) encoding."""

    HOLD = (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LOITER)
    TAKEOFF = (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF)
    MISSION = (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION)
    RTL = (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_RTL)
    LAND = (PX4_CUSTOM_MAIN_MODE_AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND)

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(*self.value)

    @property
    def label(self) -> str:
        return {"HOLD": "AUTO.LOITER", "TAKEOFF": "AUTO.TAKEOFF", "MISSION": "AUTO.MISSION",
                "RTL": "AUTO.RTL", "LAND": "AUTO.LAND"}[self.name]


def _wrap(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@functools.lru_cache(maxsize=1024)
def _point_ned(latitude_deg: float, longitude_deg: float, home: Home) -> tuple[float, float, float]:
    """NED from ``home`` of a point at home's height (a mission item's position, asked for every cycle)."""
    north, east, down = geodetic_to_ned(latitude_deg, longitude_deg, home.altitude_m, home).tolist()
    return north, east, down


def mode_from_px4(main: int, sub: int) -> FlightMode | None:
    """The mode a DO_SET_MODE (custom main/sub) asks for; POSCTL and AUTO.READY are taken as hold."""
    if main == PX4_CUSTOM_MAIN_MODE_POSCTL:
        return FlightMode.HOLD
    if main == PX4_CUSTOM_MAIN_MODE_AUTO:
        for mode in FlightMode:
            if mode.value == (main, sub):
                return mode
        if sub == PX4_CUSTOM_SUB_MODE_AUTO_READY:
            return FlightMode.HOLD
    return None


@dataclass
class Estimate:
    """What the estimator knows (NED relative to home, FRD body)."""

    time_s: float
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    attitude_wxyz: np.ndarray
    rates_frd: np.ndarray
    position_valid: bool = True
    gps_ok: bool = True

    @property
    def yaw(self) -> float:
        w, x, y, z = self.attitude_wxyz
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass
class Setpoint:
    """What the controller should do: motors off, idle on the ground, or fly to a position."""

    kind: str  # "off", "idle", "position", "touchdown" (ground contact while landing)
    position_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))  # feed-forward
    acceleration_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))  # feed-forward
    target_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where the set-point generator is heading
    yaw_rad: float = 0.0
    descend: bool = False  # ignore z: descend at land speed


@dataclass
class VehicleStatus:
    """Snapshot for the ground-station endpoint."""

    time_s: float
    armed: bool
    mode: FlightMode
    landed_state: int
    position_ned: np.ndarray
    velocity_ned: np.ndarray
    attitude_wxyz: np.ndarray
    rates_frd: np.ndarray
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    relative_altitude_m: float
    home: Home
    gps_ok: bool
    mission_current: int
    mission_count: int
    mission_finished: bool
    position_valid: bool
    setpoint: Setpoint | None = None  # the last cycle's (POSITION_TARGET_LOCAL_NED)


class Commander:
    """Arming, modes and the mission executor; ``update`` turns the estimate into a setpoint each cycle."""

    def __init__(self, params: Params, home: Home) -> None:
        self.params = params
        self.home = home
        self.mission = MissionStore()
        self.armed = False
        self.mode = FlightMode.HOLD
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.events: list[tuple[str, object]] = []
        self._estimate: Estimate | None = None
        self._hold_point = np.zeros(3)
        self._hold_yaw = 0.0
        self._takeoff_alt = 0.0
        self._cruise = params["MPC_XY_CRUISE"]
        self._contact_since: float | None = None
        self._descent_seen = False
        self.ground_contact = False
        self._touchdown_yaw = 0.0
        self._gps_lost_since: float | None = None
        self._gcs_seen: float | None = None
        self._mission_revision = -1
        self._mission_finished = False
        self._finished_revision = -1  # mission revision the finished flag belongs to (a new upload clears it)
        self._leg_start = np.zeros(3)
        self._loiter_until: float | None = None
        self._rtl_phase = ""
        self._setpoint: Setpoint | None = None
        self._trajectory = PositionSmoothing()
        self._yaw_sp = 0.0
        self._setpoint_time = 0.0

    # ------------------------------------------------------------------------------------------- helpers
    def _say(self, severity: int, text: str) -> None:
        self.events.append(("statustext", (severity, text)))

    def _deny(self, text: str) -> int:
        """Refuse a command and say why (a STATUSTEXT, at most 50 characters, as PX4 answers a denied command)."""
        self._say(M.MAV_SEVERITY_WARNING, text)
        return M.MAV_RESULT_DENIED

    def pop_events(self) -> list[tuple[str, object]]:
        """Events since the last call: ("statustext", (severity, text)), ("item_reached", seq), ("mode", mode)."""
        out, self.events = self.events, []
        return out

    def _set_mode(self, mode: FlightMode) -> None:
        if mode != self.mode:
            self.mode = mode
            self.events.append(("mode", mode))
            self._say(M.MAV_SEVERITY_INFO, f"mode {mode.label}")

    @property
    def _position(self) -> np.ndarray:
        return self._estimate.position_ned if self._estimate is not None else np.zeros(3)

    def _hold_here(self) -> None:
        self._hold_point = self._position.copy()
        self._hold_yaw = self._estimate.yaw if self._estimate is not None else 0.0

    def _airborne(self) -> bool:
        return self.armed and self.landed_state in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_TAKEOFF,
                                                    M.MAV_LANDED_STATE_LANDING)

    def item_ned(self, item) -> np.ndarray:
        """A mission item's position, NED from home (lat/lon 0 or NaN on take-off/land: here)."""
        if not math.isfinite(item.x) or not math.isfinite(item.y) or (item.x == 0.0 and item.y == 0.0):
            ned = self._position.copy()
        else:
            ned = np.array(_point_ned(item.x, item.y, self.home))
        ned[2] = -item.z if math.isfinite(item.z) else self._position[2]
        return ned

    # ------------------------------------------------------------------------------------------- commands
    def arm(self, arm: bool, force: bool = False) -> int:
        if arm:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            if self._estimate is None or not self._estimate.position_valid:
                self._say(M.MAV_SEVERITY_CRITICAL, "arming denied: no position estimate")
                return M.MAV_RESULT_DENIED
            if self.landed_state != M.MAV_LANDED_STATE_ON_GROUND and not force:
                return self._deny("arming denied: not on the ground")
            self.armed = True
            self._hold_here()
            if self.mode not in (FlightMode.MISSION, FlightMode.TAKEOFF):
                self._set_mode(FlightMode.HOLD)
            self._say(M.MAV_SEVERITY_INFO, "armed")
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if self.landed_state != M.MAV_LANDED_STATE_ON_GROUND and not force:
            return self._deny("disarming denied: in the air")
        self._disarm("disarmed")
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self._say(M.MAV_SEVERITY_INFO, why)

    def takeoff(self, altitude_m: float | None = None) -> int:
        """Climb to ``altitude_m`` above home (None or NaN: MIS_TAKEOFF_ALT) and hold there."""
        if not self.armed:
            return self._deny("takeoff denied: not armed")
        if altitude_m is None or not math.isfinite(altitude_m):
            altitude_m = self.params["MIS_TAKEOFF_ALT"]
        if altitude_m <= 0.0:
            return self._deny(f"takeoff denied: {altitude_m:.1f} m, not above home")
        self._takeoff_alt = altitude_m
        self._hold_here()
        self._set_mode(FlightMode.TAKEOFF)
        return M.MAV_RESULT_ACCEPTED

    def land(self) -> int:
        if not self.armed:
            return self._deny("land denied: not armed")
        self._hold_here()
        self._set_mode(FlightMode.LAND)
        return M.MAV_RESULT_ACCEPTED

    def return_to_launch(self) -> int:
        if not self.armed:
            return self._deny("return denied: not armed")
        self._rtl_phase = "climb"
        self._hold_here()
        self._set_mode(FlightMode.RTL)
        return M.MAV_RESULT_ACCEPTED

    def set_mode(self, mode: FlightMode) -> int:
        if mode == FlightMode.MISSION:
            return self.start_mission()
        if mode == FlightMode.TAKEOFF:
            return self.takeoff(None)
        if mode == FlightMode.LAND:
            return self.land()
        if mode == FlightMode.RTL:
            return self.return_to_launch()
        self._hold_here()
        self._set_mode(mode)
        return M.MAV_RESULT_ACCEPTED

    def start_mission(self) -> int:
        if not self.mission.items:
            return self._deny("mission denied: no mission")
        self._mission_revision = -1  # restart the executor on the current item
        self._mission_finished = False
        self._set_mode(FlightMode.MISSION)
        return M.MAV_RESULT_ACCEPTED

    def change_speed(self, speed_m_s: float) -> int:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0.0:
            return self._deny(f"speed change denied: {speed_m_s:g} m/s not > 0")
        self._cruise = min(speed_m_s, 10.0)
        return M.MAV_RESULT_ACCEPTED

    def gcs_heartbeat(self) -> None:
        """A ground station's heartbeat arrived.  Link loss is judged on the wall clock: ground stations send
        heartbeats by it (1 Hz), whatever the simulation's speed."""
        self._gcs_seen = time.monotonic()

    # ------------------------------------------------------------------------------------------- status
    def status(self) -> VehicleStatus:
        est = self._estimate
        pos = est.position_ned if est is not None else np.zeros(3)
        lat, lon, alt = ned_to_geodetic(pos, self.home)
        return VehicleStatus(
            time_s=est.time_s if est is not None else 0.0,
            armed=self.armed,
            mode=self.mode,
            landed_state=self.landed_state,
            position_ned=pos.copy(),
            velocity_ned=(est.velocity_ned if est is not None else np.zeros(3)).copy(),
            attitude_wxyz=(est.attitude_wxyz if est is not None else np.array([1.0, 0, 0, 0])).copy(),
            rates_frd=(est.rates_frd if est is not None else np.zeros(3)).copy(),
            latitude_deg=lat,
            longitude_deg=lon,
            altitude_amsl_m=alt,
            relative_altitude_m=-float(pos[2]),
            home=self.home,
            gps_ok=bool(est.gps_ok) if est is not None else False,
            mission_current=self.mission.current,
            mission_count=len(self.mission.items),
            mission_finished=self._mission_finished and self._finished_revision == self.mission.revision,
            position_valid=bool(est.position_valid) if est is not None else False,
            setpoint=self._setpoint,
        )

    # ------------------------------------------------------------------------------------------- cycle
    def update(self, est: Estimate, thrust_share: float = 1.0) -> Setpoint:
        """One control cycle: land detection, failsafes, mode logic -> setpoint.  ``thrust_share``: the last
        collective thrust command over hover thrust (the land detector's low-thrust test)."""
        self._setpoint = self._cycle(est, thrust_share)
        return self._setpoint

    def _cycle(self, est: Estimate, thrust_share: float) -> Setpoint:
        self._estimate = est
        now = est.time_s
        self._detect_landing(est, thrust_share)
        self._failsafes(est)
        if not self.armed:
            return Setpoint("off")
        if self.mode == FlightMode.TAKEOFF:
            return self._takeoff_setpoint(est)
        if self.mode == FlightMode.MISSION:
            return self._mission_setpoint(est, now)
        if self.mode == FlightMode.LAND:
            return self._land_setpoint(est)
        if self.mode == FlightMode.RTL:
            return self._rtl_setpoint(est)
        if self.landed_state == M.MAV_LANDED_STATE_ON_GROUND:
            return Setpoint("idle")
        return self._smooth(est, self._hold_point, self._hold_point)

    def _detect_landing(self, est: Estimate, thrust_share: float) -> None:
        """Landed state; ground contact and landing (module docstring, "Land")."""
        altitude = -float(est.position_ned[2])
        v_down = float(est.velocity_ned[2])
        descending = self.armed and (self.mode in (FlightMode.LAND, FlightMode.RTL) or self._landing_in_mission())
        if not descending:
            self._contact_since, self._descent_seen, self.ground_contact = None, False, False
            if not self.armed:
                self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            elif self.landed_state == M.MAV_LANDED_STATE_ON_GROUND and altitude > LIFTOFF_ALT_M:
                self.landed_state = M.MAV_LANDED_STATE_IN_AIR
            elif self.landed_state == M.MAV_LANDED_STATE_TAKEOFF and altitude > 0.5 * self._takeoff_alt:
                self.landed_state = M.MAV_LANDED_STATE_IN_AIR
            return
        if self.landed_state == M.MAV_LANDED_STATE_IN_AIR:
            self.landed_state = M.MAV_LANDED_STATE_LANDING
        self._descent_seen |= v_down > DESCENT_SEEN_M_S
        contact = ((self._descent_seen or self.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
                   and abs(v_down) < CONTACT_SPEED_M_S
                   and thrust_share < CONTACT_THRUST_SHARE and altitude < CONTACT_MAX_ALT_M)
        if not contact:
            self._contact_since, self.ground_contact = None, False
            return
        self._contact_since = self._contact_since if self._contact_since is not None else est.time_s
        in_contact = est.time_s - self._contact_since
        if not self.ground_contact and in_contact >= CONTACT_TIME_S:
            self.ground_contact = True
            self._touchdown_yaw = est.yaw
        if in_contact >= CONTACT_TIME_S + LANDED_TIME_S:
            self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            if self.mode == FlightMode.MISSION:
                if self._landing_in_mission():  # a LAND item is reached on the ground (PX4's mission mode)
                    self.events.append(("item_reached", self.mission.current))
                self._finish_mission()
            self._set_mode(FlightMode.HOLD)
            self._disarm("landed: disarmed")
            self._contact_since, self._descent_seen, self.ground_contact = None, False, False

    def _landing_in_mission(self) -> bool:
        items = self.mission.items
        return (self.mode == FlightMode.MISSION and 0 <= self.mission.current < len(items)
                and items[self.mission.current].command == M.MAV_CMD_NAV_LAND)

    def _failsafes(self, est: Estimate) -> None:
        if not self._airborne():
            self._gps_lost_since = None
            return
        now = est.time_s
        if not est.gps_ok:
            self._gps_lost_since = self._gps_lost_since if self._gps_lost_since is not None else now
            if now - self._gps_lost_since > self.params["COM_POS_FS_DELAY"] and self.mode != FlightMode.LAND:
                self._say(M.MAV_SEVERITY_CRITICAL, "GPS lost: landing")
                self.land()
        else:
            self._gps_lost_since = None
        if self._gcs_seen is not None and time.monotonic() - self._gcs_seen > self.params["COM_DL_LOSS_T"]:
            action = int(self.params["NAV_DLL_ACT"])
            if action and self.mode not in (FlightMode.LAND, FlightMode.RTL) and not self._landing_in_mission():
                self._say(M.MAV_SEVERITY_CRITICAL,
                          "ground-station link lost: " + ("returning" if action == 2 else "landing"))
                self.return_to_launch() if action == 2 else self.land()
            self._gcs_seen = None  # act once per loss

    # ------------------------------------------------------------------------------------------- setpoints
    def _takeoff_setpoint(self, est: Estimate) -> Setpoint:
        if self.landed_state == M.MAV_LANDED_STATE_ON_GROUND:
            self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
        target = self._hold_point.copy()
        target[2] = -self._takeoff_alt
        if self._trajectory.arrived(target) and self._altitude_reached(est, target):
            self.landed_state = M.MAV_LANDED_STATE_IN_AIR
            self._hold_point = target
            self._set_mode(FlightMode.HOLD)
        return self._smooth(est, self._hold_point, target)

    def _land_setpoint(self, est: Estimate) -> Setpoint:
        """Descend over the hold point; above 1 m, only once settled over it (no landing while still swinging);
        on ground contact, touch down (level, swivels centred, thrust ramping down)."""
        if self.ground_contact:
            return Setpoint("touchdown", yaw_rad=self._touchdown_yaw)
        offset = float(np.linalg.norm(est.position_ned[:2] - self._hold_point[:2]))
        settled = offset < 0.5 and float(np.linalg.norm(est.velocity_ned[:2])) < 0.4
        descend = settled or -float(est.position_ned[2]) < 1.0 or self.landed_state == M.MAV_LANDED_STATE_LANDING and offset < 1.0
        above = self._hold_point.copy()
        above[2] = self._trajectory.position[2] if self._setpoint is not None else above[2]
        if not descend:
            return self._smooth(est, above, above)
        rate = self.params["MPC_LAND_SPEED"] if -est.position_ned[2] < 1.5 else self.params["MPC_Z_VEL_MAX_DN"]
        return self._smooth(est, above, above, descent_m_s=rate)

    def _rtl_setpoint(self, est: Estimate) -> Setpoint:
        pos = est.position_ned
        cruise_alt = max(RTL_MIN_ALT_M, -float(pos[2]))
        if self._rtl_phase == "climb":
            climb = np.array([self._hold_point[0], self._hold_point[1], -cruise_alt])
            if -pos[2] < RTL_MIN_ALT_M - 0.2 or not self._trajectory.arrived(climb):
                return self._smooth(est, self._hold_point, climb)
            self._rtl_phase = "return"
            self._leg_start = climb
        if self._rtl_phase == "return":
            home = np.array([0.0, 0.0, self._leg_start[2]])
            if self._trajectory.arrived(home) and np.linalg.norm(pos[:2]) < self.params["NAV_ACC_RAD"]:
                self._rtl_phase = "land"
                self._hold_point = home
            else:
                return self._follow_leg(est, self._leg_start, home, None)
        return self._land_setpoint(est)

    def _follow_leg(self, est: Estimate, start: np.ndarray, end: np.ndarray, yaw_deg: float | None,
                    final_speed: float = 0.0) -> Setpoint:
        """The leg start -> end through the set-point generator, ``final_speed`` at the end; the vehicle faces
        along the leg, or the given yaw."""
        leg = end - start
        if yaw_deg is not None and math.isfinite(yaw_deg):
            self._hold_yaw = math.radians(yaw_deg)
        elif math.hypot(leg[0], leg[1]) > 1.0:
            self._hold_yaw = math.atan2(leg[1], leg[0])
        return self._smooth(est, start, end, final_speed)

    def _limits(self) -> Limits:
        p = self.params
        return Limits(cruise_m_s=self._cruise, up_m_s=p["MPC_Z_VEL_MAX_UP"], down_m_s=p["MPC_Z_VEL_MAX_DN"],
                      acc_hor_m_s2=p["MPC_ACC_HOR"], acc_up_m_s2=p["MPC_ACC_UP_MAX"],
                      acc_down_m_s2=p["MPC_ACC_DOWN_MAX"], jerk_m_s3=p["MPC_JERK_AUTO"],
                      cross_track_gain=p["MPC_XY_TRAJ_P"], max_error_m=p["MPC_XY_ERR_MAX"])

    def _smooth(self, est: Estimate, start: np.ndarray, target: np.ndarray, final_speed: float = 0.0,
                descent_m_s: float | None = None) -> Setpoint:
        """A position set-point from the generator (``trajectory``) on its way from ``start`` to ``target``, with
        its velocity and acceleration as feed-forward and the yaw set-point turned towards ``_hold_yaw`` at most
        at MPC_YAWRAUTO_MAX.  The generator starts from the vehicle's state when the last set-point was not a
        position (on the ground, or at the first cycle)."""
        traj = self._trajectory
        last = self._setpoint
        if last is None or last.kind != "position":
            traj.reset(est.position_ned, est.velocity_ned if self._airborne() else None)
            self._yaw_sp = est.yaw
            dt = 0.0
        else:
            dt = min(max(est.time_s - self._setpoint_time, 0.0), 0.05)
        self._setpoint_time = est.time_s
        traj.update(dt, start, target, final_speed, self._limits(), est.position_ned, descent_m_s)
        step = math.radians(self.params["MPC_YAWRAUTO_MAX"]) * dt
        self._yaw_sp += clip(_wrap(self._hold_yaw - self._yaw_sp), -step, step)
        self._yaw_sp = _wrap(self._yaw_sp)
        return Setpoint("position", traj.position.copy(), traj.velocity.copy(), traj.acceleration.copy(),
                        target.copy(), yaw_rad=self._yaw_sp, descend=descent_m_s is not None)

    def _altitude_reached(self, est: Estimate, target: np.ndarray) -> bool:
        return abs(float(est.position_ned[2] - target[2])) < self.params["NAV_MC_ALT_RAD"]

    def _waypoint_reached(self, est: Estimate, target: np.ndarray, final_speed: float, yaw_deg: float | None) -> bool:
        """PX4's acceptance: the vehicle within NAV_ACC_RAD horizontally and NAV_MC_ALT_RAD vertically; at a stop,
        also the set-point at rest there and a given yaw reached within MIS_YAW_ERR; flown through, also once the
        set-point alone is within NAV_ACC_RAD (it turns onto the next leg then)."""
        radius = self.params["NAV_ACC_RAD"]
        x, y, _ = est.position_ned.tolist()
        tx, ty, tz = target.tolist()
        near = math.hypot(x - tx, y - ty) < radius and self._altitude_reached(est, target)
        if final_speed > 0.0:
            sx, sy, sz = self._trajectory.position.tolist()
            return near or norm3((sx - tx, sy - ty, sz - tz)) < radius
        if not (near and self._trajectory.arrived(target)):
            return False
        if yaw_deg is None or not math.isfinite(yaw_deg):
            return True
        return abs(_wrap(est.yaw - math.radians(yaw_deg))) < math.radians(self.params["MIS_YAW_ERR"])

    def _speed_through(self, start: np.ndarray, target: np.ndarray) -> float:
        """Speed at the current waypoint: zero unless the next item is a waypoint elsewhere and this one is a plain
        waypoint reached by a leg longer than NAV_ACC_RAD; then PX4's corner speed, no more than the cruise
        speed and than what still stops within the next leg."""
        store = self.mission
        items = store.items
        if items[store.current].command != M.MAV_CMD_NAV_WAYPOINT:
            return 0.0
        nxt = store.current + 1
        while nxt < len(items) and items[nxt].command == M.MAV_CMD_DO_CHANGE_SPEED:
            nxt += 1
        if nxt >= len(items) or items[nxt].command != M.MAV_CMD_NAV_WAYPOINT:
            return 0.0
        after = self.item_ned(items[nxt]).tolist()
        radius = self.params["NAV_ACC_RAD"]
        start_, target_ = start.tolist(), target.tolist()
        back = (start_[0] - target_[0], start_[1] - target_[1], start_[2] - target_[2])
        ahead = (after[0] - target_[0], after[1] - target_[1], after[2] - target_[2])
        if norm3(back) < radius or norm3(ahead) < radius:
            return 0.0
        angle = math.acos(clip(dot3(back, ahead) / (norm3(back) * norm3(ahead)), -1.0, 1.0))
        accel = self.params["MPC_ACC_HOR"]
        return min(self._cruise, max_speed_in_waypoint(angle, accel, radius),
                   max_speed_from_distance(self.params["MPC_JERK_AUTO"], accel, norm3(ahead), 0.0))

    def _mission_setpoint(self, est: Estimate, now: float) -> Setpoint:
        store = self.mission
        if self._mission_revision != store.revision:
            self._mission_revision = store.revision
            self._leg_start = est.position_ned.copy()
            self._loiter_until = None
        while not self._mission_finished and 0 <= store.current < len(store.items):
            item = store.items[store.current]
            if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 > 0:
                    self._cruise = min(float(item.param2), 10.0)
                self._advance(est)
                continue
            if item.command == M.MAV_CMD_NAV_TAKEOFF:
                if self.landed_state == M.MAV_LANDED_STATE_ON_GROUND:
                    self.landed_state = M.MAV_LANDED_STATE_TAKEOFF
                    self._takeoff_alt = item.z
                target = self._leg_start.copy()
                target[2] = -item.z
                if self._trajectory.arrived(target) and self._altitude_reached(est, target):
                    self.landed_state = M.MAV_LANDED_STATE_IN_AIR
                    self._advance(est, target)
                    continue
                return self._smooth(est, self._leg_start, target)
            if item.command == M.MAV_CMD_NAV_LAND:
                target = self.item_ned(item)
                target[2] = self._leg_start[2]
                if self.landed_state != M.MAV_LANDED_STATE_LANDING and not self._waypoint_reached(est, target, 0.0, None):
                    return self._follow_leg(est, self._leg_start, target, None)
                if self.landed_state == M.MAV_LANDED_STATE_IN_AIR:
                    self.landed_state = M.MAV_LANDED_STATE_LANDING
                self._hold_point = target
                return self._land_setpoint(est)
            if item.command == M.MAV_CMD_NAV_DELAY:
                if self._loiter_until is None:
                    self._loiter_until = now + item.param1
                    self._hold_here()
                if now < self._loiter_until:
                    return self._smooth(est, self._hold_point, self._hold_point)
                self._loiter_until = None
                self._advance(est)
                continue
            if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                return self._rtl_setpoint(est) if self._rtl_phase else self._start_rtl_in_mission(est)
            target = self.item_ned(item)  # NAV_WAYPOINT, NAV_LOITER_TIME
            yaw = item.param4 if item.command == M.MAV_CMD_NAV_WAYPOINT else None
            final_speed = self._speed_through(self._leg_start, target)
            if self._loiter_until is not None or self._waypoint_reached(est, target, final_speed, yaw):
                if item.command == M.MAV_CMD_NAV_LOITER_TIME:
                    if self._loiter_until is None:
                        self._loiter_until = now + max(0.0, item.param1)
                    if now < self._loiter_until:
                        return self._smooth(est, target, target)
                    self._loiter_until = None
                self._advance(est, target)
                continue
            return self._follow_leg(est, self._leg_start, target, yaw, final_speed)
        self._finish_mission()
        self._hold_here()
        self._set_mode(FlightMode.HOLD)
        return self._smooth(est, self._hold_point, self._hold_point)

    def _finish_mission(self) -> None:
        self._mission_finished = True
        self._finished_revision = self.mission.revision

    def _start_rtl_in_mission(self, est: Estimate) -> Setpoint:
        self._rtl_phase = "climb"
        self._hold_here()
        return self._rtl_setpoint(est)

    def _advance(self, est: Estimate, reached: np.ndarray | None = None) -> None:
        """On to the next item; the next leg starts at the waypoint ``reached`` (None: an item without a position,
        the leg start stays)."""
        self.events.append(("item_reached", self.mission.current))
        self.mission.current += 1
        self._mission_revision = self.mission.revision
        if reached is not None:
            self._leg_start = reached.copy()
        self._rtl_phase = ""
        if self.mission.current >= len(self.mission.items):
            self.mission.current = len(self.mission.items) - 1
            self._finish_mission()
            self._hold_here()
            self._set_mode(FlightMode.HOLD)
