"""``python -m xsf_sitl``: the ``xsf-sitl`` command."""

from .commands.cli import main

raise SystemExit(main())
