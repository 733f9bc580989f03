"""Benchmark of xsf-sitl (see xsf_sitl/commands/bench.py): ``python tools/bench.py [--json] [--quick]``."""

import sys

from xsf_sitl.commands.bench import main

if __name__ == "__main__":
    sys.exit(main())
