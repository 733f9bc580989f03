"""``xsf-sitl sweep SPEC.toml``: the flights of a sweep spec (``sweep.spec``), each a Ray task running ``fly``'s
code path (``sweep.flight.run_flight``), on an embedded local Ray of ``--workers`` processes or on a Ray cluster
(``--address``); one row per flight in ``DIR/flights.parquet`` as each ends, then the summary table and
``DIR/summary.png`` (``sweep.results``).  README, "Sweeps".

Ray is imported here only when a sweep runs (the ``sweep`` extra).  The embedded Ray has no dashboard, keeps its
workers' output to itself and is shut down at the end; its own servers listen where Ray puts them (Ray 2.61 turns a
node address of 127.0.0.1 into the machine's address, ``services.resolve_ip_for_localhost``, so there is no
choosing it here), behind Ray's token authentication (on by default, ``RAY_AUTH_MODE``).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..sweep.flight import failed_row, run_flight
from ..sweep.results import FLIGHTS_FILE, SUMMARY_FILE, FlightTable, summary_figure, summary_table
from ..sweep.spec import Flight, SweepSpec
from .outcome import Outcome, exit_code

EXTRA_HINT = "pip install 'xsf-sitl[sweep]'"
OBJECT_STORE_BYTES = 100 * 2 ** 20  # the rows are small: the embedded Ray's shared memory kept small too
RECORDINGS = "recordings"  # DIR/recordings/FLIGHT_ID.rrd with --record
POLL_S = 0.5  # the driver's wait for the next flight to end, and the progress bar's refresh


def require_sweep_extra() -> None:
    """RuntimeError (one line, exit 2) naming the extra when Ray or pyarrow is missing."""
    try:
        import pyarrow  # noqa: F401
        import ray  # noqa: F401
    except ImportError as exc:
        raise RuntimeError(f"sweep needs Ray and pyarrow ({exc.name} is missing): {EXTRA_HINT}") from None


def check_address(address: str) -> str:
    """An --address value: auto (the cluster this machine belongs to) or ray://HOST:PORT (Ray Client)."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if address != "auto" and not (address.startswith("ray://") and host and port.isdigit()):
        raise ValueError(f"--address: expected auto or ray://HOST:PORT, got {address!r}")
    return address


@dataclass
class SweepRun:
    """What a sweep did: the rows of the spec's flights (old ones with ``--resume``), how many it flew now."""

    rows: list[dict[str, Any]]
    flown: int
    skipped: int
    interrupted: bool = False
    figure: Path | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def outcome(self) -> Outcome:
        """INTERRUPTED, else DONE if every flight is done, else MISSION_NOT_COMPLETED."""
        if self.interrupted:
            return Outcome.INTERRUPTED
        return Outcome.DONE if all(r.get("outcome") == "done" for r in self.rows) else Outcome.MISSION_NOT_COMPLETED


class SweepProgress:
    """One line on stderr, rewritten every POLL_S: a bar over the flights, how many failed, elapsed time, ETA
    (the rate of the flights ended in this run)."""

    WIDTH = 30

    def __init__(self, total: int, skipped: int, quiet: bool) -> None:
        self.total, self.skipped, self.quiet = total, skipped, quiet
        self.start = time.monotonic()
        self.ended = 0
        self.failed = 0

    def add(self, row: dict[str, Any]) -> None:
        self.ended += 1
        self.failed += row.get("outcome") != "done"

    def show(self) -> None:
        if self.quiet:
            return
        elapsed = time.monotonic() - self.start
        done = self.skipped + self.ended
        left = self.total - done
        eta = _clock(elapsed / self.ended * left) if self.ended else "--:--"
        filled = round(self.WIDTH * done / max(self.total, 1))
        sys.stderr.write(f"\r sweep [{'#' * filled}{'.' * (self.WIDTH - filled)}] {done}/{self.total} flights"
                         f" ({self.failed} not done)  {_clock(elapsed)} elapsed, ETA {eta} ")
        sys.stderr.flush()

    def close(self) -> None:
        if not self.quiet:
            self.show()
            sys.stderr.write("\n")


def run_sweep(spec: SweepSpec, out: str | os.PathLike[str], address: str | None = None, workers: int | None = None,
              resume: bool = False, quiet: bool = False, record: bool = False,
              say: Callable[[str], None] = print) -> SweepRun:
    """Fly the spec's flights not yet in ``out/flights.parquet`` (all of them unless ``resume``), writing the table
    after each; then the summary figure.  ``address`` None: an embedded local Ray of ``workers`` processes (None:
    the machine's cores); else the Ray cluster there (``auto``, ``ray://HOST:PORT``)."""
    require_sweep_extra()
    out = Path(out)
    table_path = out / FLIGHTS_FILE
    if table_path.exists() and not resume:
        raise ValueError(f"{table_path} exists: --resume to go on with it, or another --out")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be 1 or more, got {workers}")
    if workers is not None and address is not None:
        raise ValueError("--workers is for the embedded Ray: a cluster (--address) has its own workers")
    out.mkdir(parents=True, exist_ok=True)
    table = FlightTable(table_path, resume)
    flights = spec.flights()
    done = table.done()
    todo = [f for f in flights if f.key not in done]
    record_dir = None
    if record:
        record_dir = out / RECORDINGS
        record_dir.mkdir(exist_ok=True)
    workers = workers or os.cpu_count() or 1
    where = f"Ray at {address}" if address else f"an embedded Ray of {workers} worker{'s' * (workers > 1)}"
    say(f"sweep {spec.source}: {len(flights)} flight{'s' * (len(flights) != 1)}, {len(flights) - len(todo)} done "
        f"already, {len(todo)} to fly on {where}; results in {table_path}")
    progress = SweepProgress(len(flights), len(flights) - len(todo), quiet)
    interrupted = False
    if todo:
        interrupted = _fly(todo, table, progress, address, workers, record_dir)
    keys = {f.key for f in flights}
    rows = [row for key, row in table.rows.items() if key in keys]
    run = SweepRun(rows, progress.ended, len(flights) - len(todo), interrupted)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        run.notes.append(f"no {SUMMARY_FILE}: it needs matplotlib ({EXTRA_HINT})")
    else:
        run.figure = out / SUMMARY_FILE
        summary_figure(rows, spec.axes(), run.figure, title=f"{spec.source.name}: {len(rows)} flights")
    return run


def _fly(todo: list[Flight], table: FlightTable, progress: SweepProgress, address: str | None, workers: int,
         record_dir: Path | None) -> bool:
    """Run the flights as Ray tasks, each row into the table as it ends; True if interrupted (Ctrl-C, SIGTERM)."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    quiet_ray: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.ERROR}
    if address is None:
        from ..dynamics.precompile import ensure_compiled

        ensure_compiled(sorted({f.model for f in todo}))  # once here, not in every worker at once
        ray.init(address="local", num_cpus=workers, include_dashboard=False, object_store_memory=OBJECT_STORE_BYTES,
                 **quiet_ray)
    else:
        try:
            ray.init(address=address, **quiet_ray)
        except Exception as exc:  # Ray's: ConnectionError, RuntimeError, ... (no cluster there, a missing package)
            raise RuntimeError(f"--address {address}: {str(exc).splitlines()[0]}") from None
    if threading.current_thread() is threading.main_thread():  # where Python's signal handlers run
        # Ray's driver takes SIGTERM for itself (a stack dump, exit 1): it ends the sweep as Ctrl-C does again
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        task = ray.remote(num_cpus=1, max_retries=1)(run_flight)
        folder = None if record_dir is None else str(record_dir.resolve())
        pending = {task.remote(flight, folder): flight for flight in todo}
        try:
            while pending:
                ended, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                for ref in ended:
                    flight = pending.pop(ref)
                    try:
                        row = ray.get(ref)
                    except Exception as exc:  # the task itself failed (its worker died): a row saying so
                        row = failed_row(flight, f"Ray task failed: {type(exc).__name__}: {exc}".splitlines()[0])
                    table.add(row)
                    table.write()
                    progress.add(row)
                progress.show()
        except KeyboardInterrupt:
            for ref in pending:  # each flight ends as fly does on Ctrl-C (its firmware stopped); not kept
                ray.cancel(ref)
            return True
        finally:
            progress.close()
        return False
    finally:
        ray.shutdown()


def _clock(seconds: float) -> str:
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def sweep_main(spec_path: str, out: str | None, address: str | None, workers: int | None, resume: bool,
               quiet: bool, record: bool) -> int:
    """The command: load the spec (a bad one: SpecError, exit 2), run it, print the table; the exit status."""
    from ..sweep.spec import find_spec, load_spec

    require_sweep_extra()
    spec = load_spec(find_spec(spec_path))
    if address is not None:
        check_address(address)
    signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM ends the sweep like Ctrl-C: rows kept
    out = out or f"sweep-{spec.source.stem}"
    run = run_sweep(spec, out, address, workers, resume, quiet, record)
    print(summary_table(run.rows, spec.axes()), flush=True)
    for note in run.notes:
        print(f"xsf-sitl: {note}", file=sys.stderr)
    print(f"{len(run.rows)} rows in {Path(out) / FLIGHTS_FILE} ({run.flown} flown now, "
          f"{run.skipped} kept)" + (f"; figure {run.figure}" if run.figure else ""), flush=True)
    if run.interrupted:
        print("xsf-sitl: interrupted: the flights in the air were not kept (--resume flies them)", file=sys.stderr)
    return exit_code(run.outcome)
