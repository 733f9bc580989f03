"""Upload a mission file to a MAVLink vehicle (see xsf_sitl/commands/upload.py):
``python tools/upload_mission.py MISSION_FILE [--connect URL] [--no-verify] [--start] [--timeout S] [--keep-home]``."""

import sys

from xsf_sitl.commands.upload import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
