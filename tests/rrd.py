"""Reading a real .rrd back (Rerun's own reader and CLI), for the tests of what a recording holds."""

from __future__ import annotations

import subprocess
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from xsf_sitl.recording.blueprint import TIMELINE
from xsf_sitl.recording.sinks import rerun_command


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*rerun_command(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


def read_rrd(path: Path) -> dict[str, list]:
    """Chunks of the recording (not the blueprint) in the file, by entity path."""
    chunks: dict[str, list] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # files without a footer (a server's --save) warn, and read the same
        for chunk in RrdReader(str(path)).stream().to_chunks():
            chunks.setdefault(chunk.entity_path, []).append(chunk)
    return chunks


def temporal_rows(chunks: list) -> int:
    return sum(c.num_rows for c in chunks if not c.is_static and TIMELINE in c.timeline_names)


def column(chunks: list, component: str) -> tuple[np.ndarray, list]:
    """(sim_time in s, values) of a component over the temporal chunks of one entity, in time order."""
    times, values = [], []
    for chunk in chunks:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times.append(batch.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9)
        values.extend(batch.column(component).to_pylist())
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], [values[i] for i in order]
