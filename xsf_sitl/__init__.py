"""xsf-sitl: a MAVLink SITL of the flexible XSF quadrotor.

The files shipped with it are package data, read through :mod:`importlib.resources`: ``data/vehicles/*.toml``
(vehicle files) and ``data/missions/*.plan``, ``*.waypoints`` (mission files).  In a checkout the top-level
``vehicles/`` and ``missions/`` are symbolic links to these two folders, so ``missions/urban_square.plan`` and
the shipped mission are one file.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path


def shipped_folder(kind: str) -> Path:
    """The folder of the shipped files of one kind, ``"vehicles"`` or ``"missions"``, in this installation."""
    return Path(os.fspath(resources.files(__name__).joinpath("data", kind)))


def shipped_names(kind: str, suffixes: tuple[str, ...]) -> list[str]:
    """The names (file names without the suffix) of the shipped files of ``kind`` ending in one of ``suffixes``."""
    return sorted({p.stem for p in shipped_folder(kind).iterdir() if p.suffix in suffixes})


def find_shipped(name_or_path: str | os.PathLike[str], kind: str, suffixes: tuple[str, ...],
                 error: type[Exception]) -> Path:
    """The file a user means by ``name_or_path``: a path (it holds a folder separator, or names an existing file)
    is that path.  Otherwise a name ``NAME`` is the shipped file of ``kind`` ``NAME`` plus the first of ``suffixes``
    that exists, and a file name (``NAME`` ending in one of ``suffixes``) the shipped file of that name if there is
    one, else the path, for the loader to refuse.

    An unknown name raises ``error`` listing the shipped names; so does a path to no file whose file name is a
    shipped one (``missions/hover.plan`` outside a checkout), saying to give that name alone.
    """
    text = os.fspath(name_or_path)
    path = Path(text)
    folder = shipped_folder(kind)
    singular = kind.removesuffix("s")
    if any(s in text for s in (os.sep, os.altsep) if s) or path.exists():
        if not path.exists() and path.suffix in suffixes and (folder / path.name).is_file():
            raise error(f"{text}: no such file (for the shipped {singular}, give its name alone: {path.name})")
        return path
    if path.suffix in suffixes:  # a file name: the shipped file, else that (missing) file for the loader to refuse
        return folder / text if (folder / text).is_file() else path
    for candidate in (folder / (text + suffix) for suffix in suffixes):
        if candidate.is_file():
            return candidate
    shipped = ", ".join(shipped_names(kind, suffixes))
    raise error(f"{text}: neither a file nor a shipped {singular} (shipped: {shipped})")
