"""The default layout of a recording in the Rerun viewer: the 3D scene beside tabs of time-series plots."""

from __future__ import annotations

from typing import Sequence

import rerun.blueprint as rrb

TIMELINE = "sim_time"  # the recording's timeline: simulated seconds, not wall time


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

