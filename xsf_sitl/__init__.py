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
    is that path; a bare name is the shipped file of ``kind`` of that name, ``NAME`` plus the first of ``suffixes``
    that exists, or ``NAME`` itself when it already ends in one of them.

    An unknown bare name raises ``error`` listing the shipped names; so does a path to no file whose name is a
    shipped file (``missions/hover.plan`` outside a checkout), saying to give that name alone.
    """
    text = os.fspath(name_or_path)
    path = Path(text)
    folder = shipped_folder(kind)
    singular = kind.removesuffix("s")
    if any(s in text for s in (os.sep, os.altsep) if s) or path.exists():
        if not path.exists() and path.suffix in suffixes and (folder / path.name).is_file():
            raise error(f"{text}: no such file (for the shipped {singular}, give its name alone: {path.name})")
        return path
    candidates = [folder / text] if path.suffix in suffixes else [folder / (text + s) for s in suffixes]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    shipped = ", ".join(shipped_names(kind, suffixes))
    raise error(f"{text}: neither a file nor a shipped {singular} (shipped: {shipped})")
