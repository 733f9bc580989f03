"""``xsf-sitl upload`` (``tools/upload_mission.py``): upload a mission file to any MAVLink vehicle with a
:class:`~xsf_sitl.wire.ground_station.GroundStation`, read it back to verify it, optionally arm and start it.

Exit 0 on success, 2 for file errors and vehicle rejections, 3 for timeouts.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..wire.ground_station import DEFAULT_CONNECTION, UploadError, UploadTimeout, upload_mission
from ..wire.mission_file import GLOBAL_FRAMES, MissionFileError, MissionItem, command_name, find_mission, load_mission


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def _item_line(item: MissionItem) -> str:
    params = ", ".join(f"{v:g}" for v in (item.param1, item.param2, item.param3, item.param4))
    position = f"{item.x:.7f} {item.y:.7f}" if item.frame in GLOBAL_FRAMES else f"{item.x:g} {item.y:g}"
    return f"  {item.seq:3d} {command_name(item.command):<28} frame {item.frame}  ({params})  {position} {item.z:g}"


def main(argv: Sequence[str] | None = None, prog: str = "upload_mission.py") -> int:
    """``upload_mission.py MISSION_FILE [--connect URL] [--no-verify] [--start] [--timeout S] [--keep-home]``."""
    parser = argparse.ArgumentParser(prog=prog, description="Upload a .waypoints or .plan mission to a MAVLink "
                                     "vehicle, read it back to verify it, and optionally arm and start it.")
    parser.add_argument("mission_file", metavar="MISSION_FILE", help="QGC WPL 110 .waypoints or QGroundControl .plan, "
                        "or the name of a shipped mission, e.g. urban_square")
    parser.add_argument("--connect", default=DEFAULT_CONNECTION, metavar="URL",
                        help="pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                             "tcpin:HOST:PORT (default %(default)s)")
    parser.add_argument("--no-verify", action="store_true", help="do not read the mission back")
    parser.add_argument("--start", action="store_true", help="arm and start the mission after the upload")
    parser.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                        help="seconds to wait for the vehicle's heartbeat (default %(default)s)")
    parser.add_argument("--keep-home", action="store_true",
                        help="send the home line as item 0 (MAVProxy's wp load) instead of skipping it (QGC, PX4)")
    args = parser.parse_args(argv)
    try:
        mission = load_mission(find_mission(args.mission_file))
        result = upload_mission(args.connect, mission, timeout_s=args.timeout, verify=not args.no_verify,
                                arm_and_start=args.start, skip_home=not args.keep_home)
    except UploadTimeout as exc:
        print(f"{prog}: timeout: {exc}", file=sys.stderr)
        return 3
    except (MissionFileError, UploadError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    done = [f"uploaded {len(result.items)} items from {mission.source}"
            f" ({'with' if args.keep_home else 'without'} the home line) to system {result.system_id}"
            f" component {result.component_id} ({result.autopilot})"]
    done += ["verified by read-back"] if result.verified else []
    done += ["armed and started"] if result.started else []
    print("; ".join(done))
    for item in result.items:
        print(_item_line(item))
    return 0
