"""A sweep's results: ``DIR/flights.parquet``, one row per flight (``flight.run_flight``), written whole after each
flight that ends (to a temporary file renamed over the old one, so a killed sweep loses only the flights in the
air), and the summary of each metric by axis value, flexible against rigid: a printed table and ``DIR/summary.png``.

pyarrow and matplotlib come with the ``sweep`` extra; this module imports pyarrow when it reads or writes a table.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .flight import REDONE

FLIGHTS_FILE = "flights.parquet"
SUMMARY_FILE = "summary.png"
DONE = "done"
GROUPED_APART = ("model", "seed")  # the summary's columns and what it averages over, never an axis of its rows


@dataclass(frozen=True)
class Metric:
    column: str
    label: str
    unit: str
    scale: float = 1.0  # shown in unit = column's SI value x scale


METRICS = (
    Metric("flight_time_s", "flight time", "s"),
    Metric("path_rms_m", "path error rms", "m"),
    Metric("path_max_m", "path error max", "m"),
    Metric("max_altitude_error_m", "altitude error max", "m"),
    Metric("max_arm_deflection_m", "arm tip deflection max", "mm", 1e3),
    Metric("max_blade_deflection_m", "blade tip deflection max", "mm", 1e3),
    Metric("vibe_max_m_s2", "vibration (VIBE) max", "m/s^2"),
    Metric("attitude_error_rms_deg", "attitude error rms", "deg"),
    Metric("wall_time_s", "wall time", "s"),
)


class FlightTable:
    """The rows of ``flights.parquet`` by flight key; ``resume`` reads those already there."""

    def __init__(self, path: str | os.PathLike[str], resume: bool = False) -> None:
        self.path = Path(path)
        self.rows: dict[str, dict[str, Any]] = {}
        if resume and self.path.exists():
            import pyarrow.parquet as pq

            try:
                rows = pq.read_table(self.path).to_pylist()
            except Exception as exc:  # pyarrow's own errors: not a parquet file, truncated, ...
                raise ValueError(f"{self.path}: cannot read it to resume: {exc}") from None
            for row in rows:
                if "key" not in row:
                    raise ValueError(f"{self.path}: not a sweep's flights (no key column): cannot resume")
                self.rows[row["key"]] = row

    def done(self) -> set[str]:
        """The keys of the flights that have a result (``--resume`` skips them)."""
        return {key for key, row in self.rows.items() if row.get("outcome") not in REDONE}

    def add(self, row: dict[str, Any]) -> None:
        self.rows[row["key"]] = row

    def write(self) -> None:
        """Write every row: columns in the order they first appear, a missing value null."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        names: dict[str, None] = {}
        for row in self.rows.values():
            names.update(dict.fromkeys(row))
        table = pa.table({name: [row.get(name) for row in self.rows.values()] for name in names})
        partial = self.path.with_name(self.path.name + ".partial")
        pq.write_table(table, partial)
        os.replace(partial, self.path)


@dataclass(frozen=True)
class Group:
    """The done flights of one axis value and one model, and how many flights it has."""

    values: dict[str, list[float]]  # metric column: its values (SI) over the done flights
    done: int
    flights: int

    def stats(self, metric: Metric) -> tuple[float, float, int] | None:
        """Mean and sample standard deviation (0 for one value) of the metric, scaled, and the count."""
        values = [v * metric.scale for v in self.values[metric.column]]
        if not values:
            return None
        mean = sum(values) / len(values)
        sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
        return mean, sd, len(values)


def grouping_axes(axes: dict[str, Sequence[Any]]) -> list[str | None]:
    """The axes the summary has rows for: those of more than one value but the model and the seed; None (all
    flights together) when there is none."""
    return [name for name, values in axes.items() if len(values) > 1 and name not in GROUPED_APART] or [None]


def group_of(rows: Sequence[dict[str, Any]], axis: str | None, value: Any, model: str) -> Group:
    chosen = [r for r in rows if r.get("model") == model and (axis is None or r.get(axis) == value)]
    done = [r for r in chosen if r.get("outcome") == DONE]
    return Group({m.column: [r[m.column] for r in done if r.get(m.column) is not None] for m in METRICS},
                 len(done), len(chosen))


def summary_table(rows: Sequence[dict[str, Any]], axes: dict[str, Sequence[Any]]) -> str:
    """Each metric by axis value (rows) and model (columns): mean +- sd over the done flights (seeds and the other
    axes), with done/flights."""
    models = list(axes["model"])
    failed = sum(r.get("outcome") != DONE for r in rows)
    table: list[list[str]] = []
    for axis in grouping_axes(axes):
        values = [None] if axis is None else list(axes[axis])
        table.append([])
        table.append([f"by {axis}" if axis else "all flights", *models])
        for metric in METRICS:
            table.append([f"{metric.label} [{metric.unit}]"])
            for value in values:
                cells = [f"  {'all' if axis is None else _value_text(value)}"]
                for model in models:
                    group = group_of(rows, axis, value, model)
                    stats = group.stats(metric)
                    cell = "-" if stats is None else f"{_number(stats[0])} ± {_number(stats[1])}"
                    cells.append(f"{cell} ({group.done}/{group.flights})")
                table.append(cells)
    widths = [max((len(r[i]) for r in table if len(r) > 1 and i < len(r)), default=0) for i in range(len(models) + 1)]
    lines = [f"{len(rows)} flights, {len(rows) - failed} done, {failed} not; each cell: mean ± sd over the done "
             f"flights (seeds and the other axes) (done/flights)"]
    for r in table:
        if len(r) <= 1:
            lines.append(r[0] if r else "")
        else:
            lines.append(f"{r[0]:<{widths[0]}}" + "".join(f"  {c:>{w}}" for c, w in zip(r[1:], widths[1:])))
    return "\n".join(lines)


def summary_figure(rows: Sequence[dict[str, Any]], axes: dict[str, Sequence[Any]], path: str | os.PathLike[str],
                   title: str = "") -> None:
    """DIR/summary.png: for each axis a 3 x 3 block, one panel per metric, mean +- sd against the axis value, one
    line per model.  Needs matplotlib."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    models = list(axes["model"])
    blocks = grouping_axes(axes)
    columns = 3
    block_rows = math.ceil(len(METRICS) / columns)
    fig = Figure(figsize=(4.2 * columns, 3.0 * block_rows * len(blocks)), layout="constrained")
    FigureCanvasAgg(fig)
    if title:
        fig.suptitle(title)
    panels = fig.subplots(block_rows * len(blocks), columns, squeeze=False)
    for b, axis in enumerate(blocks):
        values = [None] if axis is None else list(axes[axis])
        x = list(range(len(values)))
        for i, metric in enumerate(METRICS):
            ax = panels[b * block_rows + i // columns][i % columns]
            for k, model in enumerate(models):
                stats = [group_of(rows, axis, v, model).stats(metric) for v in values]
                shift = 0.08 * (k - (len(models) - 1) / 2)
                points = [(xi + shift, s[0], s[1]) for xi, s in zip(x, stats) if s is not None]
                if points:
                    xs, means, sds = zip(*points)
                    ax.errorbar(xs, means, yerr=sds, marker="o", capsize=3, label=model)
            ax.set_xlim(-0.5, len(values) - 0.5)
            ax.set_xticks(x, ["all" if axis is None else _value_text(v) for v in values])
            ax.set_title(f"{metric.label} [{metric.unit}]", fontsize=9)
            ax.set_xlabel(axis or "all flights", fontsize=8)
            ax.tick_params(labelsize=8)
            ax.grid(alpha=0.3)
        panels[b * block_rows][0].legend(fontsize=8)
    for b in range(len(blocks)):
        for i in range(len(METRICS), block_rows * columns):
            panels[b * block_rows + i // columns][i % columns].set_visible(False)
    fig.savefig(path, dpi=110)


def _number(v: float) -> str:
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def _value_text(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
