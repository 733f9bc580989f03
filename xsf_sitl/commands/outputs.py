"""Output files of a command, checked before it flies or simulates: a run is never lost to a missing folder."""

from __future__ import annotations

import os
from pathlib import Path


def check_output_paths(*paths: str | Path | None) -> None:
    """Raise ``ValueError`` naming the first of ``paths`` that cannot be written (``None``: no such output).

    A path can be written when its folder exists and this user may write into it, and it is not itself a folder;
    nothing is created.
    """
    for path in paths:
        if path is None:
            continue
        path = Path(path)
        folder = path.parent
        if path.is_dir():
            raise ValueError(f"{path}: is a folder, not a file")
        if not folder.is_dir():
            raise ValueError(f"{path}: folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
            raise ValueError(f"{path}: cannot write here (permission denied)")
