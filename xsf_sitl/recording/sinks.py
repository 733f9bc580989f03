"""Where a recording goes: an ``.rrd`` file, a native viewer spawned for the run, a running viewer reached by URL,
or a gRPC server with a headless web viewer; the servers bind 127.0.0.1 only.

The viewers and the file tools are the Rerun CLI of the rerun-sdk this interpreter imports
(:func:`rerun_command`), run as child processes: found beside the package, it works from a virtual environment that
is not activated (``venv/bin/xsf-sitl``, pipx, systemd, CI), where ``rerun`` is not on PATH.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import time
from pathlib import Path
from typing import NamedTuple
from urllib.parse import quote

import rerun as rr

LOCALHOST = "127.0.0.1"
VIEWER_PORT = 9876  # the native viewer's usual port: a viewer already listening there is reused
SERVE_GRPC_PORT = 9877  # gRPC server of --serve-web (not 9876, so that it can run next to a native viewer)
SERVE_WEB_PORT = 9090  # HTTP port of the web viewer
START_TIMEOUT_S = 15.0  # for a spawned viewer or web viewer to start listening
POLL_S = 0.05
STOP_TIMEOUT_S = 5.0  # for a started web viewer to exit on SIGTERM before it is killed
CLI_PATH_VARIABLE = "RERUN_CLI_PATH"  # the rerun_cli package's own override of its binary
_DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")


class RecordingError(RuntimeError):
    """A sink cannot be opened (viewer or web viewer not starting, port taken, no Rerun CLI) or the recorder is
    closed."""


class Sinks(NamedTuple):
    """The opened sinks of a recording stream, and the web viewer process started for them (None if none)."""

    sinks: list
    web_process: subprocess.Popen | None
    web_url: str | None


def rerun_command() -> list[str]:
    """The command of the Rerun CLI (``rerun``: viewer, ``rrd`` tools) that belongs to the imported rerun-sdk.

    In order: the binary named by ``RERUN_CLI_PATH``; the binary the rerun-sdk wheel ships in its ``rerun_cli``
    package (the same version as the SDK writing the file, found from the interpreter's own ``sys.path``, so also
    from an environment that is not activated); the ``rerun`` script in this interpreter's scripts directory
    (``sysconfig.get_path("scripts")``); ``rerun`` on PATH.  Not ``python -m rerun``: with ``RERUN_APP_ONLY`` it
    fails to import on rerun-sdk 0.41 (``_dec_active_tracing_sessions``).  RecordingError if none exists.
    """
    suffix = ".exe" if sys.platform.startswith("win") else ""
    candidates: list[Path] = []
    if os.environ.get(CLI_PATH_VARIABLE):
        candidates.append(Path(os.environ[CLI_PATH_VARIABLE]))
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        package = Path(spec.origin).parent
        candidates += [package / "Rerun.app" / "Contents" / "MacOS" / "Rerun", package / f"rerun{suffix}"]
    candidates.append(Path(sysconfig.get_path("scripts")) / f"rerun{suffix}")
    on_path = shutil.which("rerun")
    if on_path is not None:
        candidates.append(Path(on_path))
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    raise RecordingError(
        "the Rerun CLI was not found (neither the rerun_cli package of rerun-sdk, nor rerun beside "
        f"{sys.executable} or on PATH): reinstall rerun-sdk, or set {CLI_PATH_VARIABLE}"
    )


def open_sinks(
    path: str | Path | None,
    spawn: bool,
    connect: str | None,
    serve_web: bool,
    viewer_port: int = VIEWER_PORT,
    grpc_port: int = SERVE_GRPC_PORT,
    web_port: int = SERVE_WEB_PORT,
) -> Sinks:
    """Open the sinks asked for: the ``.rrd`` file at ``path`` (without its footer: see ``footer.py``), a native
    viewer on 127.0.0.1:``viewer_port`` (``spawn``), the viewer at URL ``connect``, a gRPC server on
    127.0.0.1:``grpc_port`` with a web viewer on 127.0.0.1:``web_port`` (``serve_web``)."""
    sinks: list = []
    web_process: subprocess.Popen | None = None
    web_url: str | None = None
    if path is not None:
        open(path, "wb").close()  # a plain OSError (missing directory, permission) rather than Rerun's
        sinks.append(rr.FileSink(str(path), write_footer=False))
    if spawn:
        sinks.append(grpc_sink(start_viewer(viewer_port)))
    if connect is not None:
        sinks.append(grpc_sink(connect))
    if serve_web:
        for port in (grpc_port, web_port):
            if listening(port):
                raise RecordingError(f"port {LOCALHOST}:{port} is already in use")
        server = rr.GrpcServerSink(bind_ip=LOCALHOST, port=grpc_port)
        sinks.append(server)
        web_process = start_process(
            ["--serve-web", "--bind", LOCALHOST, "--web-viewer-port", str(web_port), server.uri],
            web_port,
            "the Rerun web viewer",
        )
        web_url = f"http://{LOCALHOST}:{web_port}/?url={quote(server.uri, safe='')}"
    return Sinks(sinks, web_process, web_url)


def grpc_sink(url: str) -> rr.GrpcSink:
    try:
        return rr.GrpcSink(url)
    except RuntimeError as exc:  # a malformed URL
        raise ValueError(f"Rerun viewer URL {url!r}: {exc}") from None


def listening(port: int) -> bool:
    try:
        with socket.create_connection((LOCALHOST, port), timeout=0.2):
            return True
    except OSError:
        return False


def start_process(args: list[str], port: int, what: str, hint: str = "") -> subprocess.Popen:
    """Start the Rerun CLI with ``args`` in its own session and wait until it listens on 127.0.0.1:``port``."""
    proc = subprocess.Popen(
        [*rerun_command(), *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while not listening(port):
        code = proc.poll()
        if code is not None:
            raise RecordingError(f"{what} exited (code {code}) before listening on {LOCALHOST}:{port}{hint}")
        if time.monotonic() > deadline:
            stop_process(proc)
            raise RecordingError(f"{what} did not listen on {LOCALHOST}:{port} within {START_TIMEOUT_S:g} s")
        time.sleep(POLL_S)
    return proc


def start_viewer(port: int) -> str:
    """URL of a native viewer on 127.0.0.1:``port``, started (detached: it outlives the run) unless one is there.

    On Linux the viewer needs X11 or Wayland; without either it would open its port and then die, so it is not
    started at all.
    """
    if not listening(port):
        if sys.platform.startswith("linux") and not any(map(os.environ.get, _DISPLAY_VARIABLES)):
            raise RecordingError(
                "the native Rerun viewer needs a display (DISPLAY or WAYLAND_DISPLAY is not set): "
                "record to a file, serve the web viewer, or connect to a viewer elsewhere"
            )
        start_process(
            ["--port", str(port), "--bind", LOCALHOST, "--expect-data-soon"],
            port,
            "the Rerun viewer",
            hint=" (the native viewer needs a display: record to a file or serve the web viewer instead)",
        )
    return f"rerun+http://{LOCALHOST}:{port}/proxy"


def stop_process(proc: subprocess.Popen) -> None:
    """Terminate a process started by :func:`start_process` and everything in its process group, and reap it.

    The ``rerun`` command may be a Python wrapper around the real binary: on POSIX the whole group is signalled and
    waited for (SIGKILL after STOP_TIMEOUT_S), so that its ports are closed when this returns.
    """
    if os.name != "posix":
        proc.terminate()
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return
    deadline = time.monotonic() + STOP_TIMEOUT_S
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        while time.monotonic() < deadline:
            proc.poll()  # reap the group leader, so that only live processes keep the group
            os.killpg(proc.pid, 0)  # ProcessLookupError once every process of the group has exited
            time.sleep(POLL_S)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()

