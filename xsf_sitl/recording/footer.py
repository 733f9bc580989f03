"""The footer of a recording file, added when the file is closed.

The file sink writes the ``.rrd`` without a footer while recording: a sink that writes the footer itself keeps
each chunk's manifest row (chunk id, byte span, and a start, end, row count and static flag for every index
column: 25 static components, ``sim_time`` and 4 temporal components here) in memory until the file is closed
(``RrdManifestBuilder`` in ``re_log_encoding``, rerun-io/rerun#12623): about 1.1 kB per chunk, 331 000 chunks and
340-400 MB per simulated hour of a rigid run.  :func:`add_footer` then streams the closed file through ``rerun rrd
filter`` in a child process into a copy with its footer, so the recording process's resident memory stays flat
however long the run (``tools/memory_check.py``; figures in ``docs/recording.md``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Iterator

from .sinks import RecordingError, rerun_command

NO_FOOTER_WARNING = b"write_footer=false"  # Rerun's warning on opening a footerless file sink (the footer follows)


def add_footer(path: Path) -> None:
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
            [*rerun_command(), "rrd", "filter", str(target), "--output", str(partial)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            check=False,
        )
        if result.returncode != 0 or not partial.is_file():
            message = result.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            raise OSError(f"rerun rrd filter exited with code {result.returncode}: {message[0]}")
        shutil.copymode(target, partial)
        os.replace(partial, target)
    except (OSError, RecordingError) as exc:
        warnings.warn(f"Rerun recording {path}: footer not written ({exc}); the file is complete without it",
                      RuntimeWarning, stacklevel=3)
    finally:
        partial.unlink(missing_ok=True)


@contextlib.contextmanager
def dropping_stderr_lines(marker: bytes) -> Iterator[None]:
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

