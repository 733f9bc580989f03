"""Screenshot of a recording in Rerun's web viewer, made in headless Chromium (the README's picture of the close-up).

    python tools/screenshot_recording.py FLIGHT.rrd docs/recording-close-up.png [--wait 40] [--size 1600x900]
        [--clip X,Y,W,H] [--colors 256]

The recording is served by the Rerun CLI of the installed SDK (``rerun --serve-web``, 127.0.0.1 only, free ports),
opened in Chromium (Debian's ``chromium``; WebGL through SwiftShader, no GPU needed), and after ``--wait`` seconds
the page (or the ``--clip`` rectangle of it, in CSS pixels) is saved as a PNG, reduced to ``--colors`` colours
with Pillow if it is installed (a smaller file).  Chromium is driven over its DevTools pipe
(``--remote-debugging-pipe``: JSON messages on file descriptors 3 and 4), so nothing but the standard library is
needed.  The viewer opens the recording with its default blueprint: the time panel loops the selected span
(spin-up to take-off) at a quarter speed, so the instant shown depends on ``--wait``.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from xsf_sitl.recording.blueprint import TIMELINE  # noqa: E402
from xsf_sitl.recording.sinks import rerun_command  # noqa: E402

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",  # run as root in a container
    "--use-gl=angle",
    "--use-angle=swiftshader",  # WebGL on the CPU
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
    "--no-first-run",
    "--remote-debugging-pipe",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """The Chrome DevTools protocol over the pipe of ``--remote-debugging-pipe`` (NUL-terminated JSON messages)."""

    def __init__(self, browser: str, size: tuple[int, int]) -> None:
        to_browser_r, self._out = os.pipe()
        self._in, from_browser_w = os.pipe()

        def plumb() -> None:  # in the child: fd 3 it reads, fd 4 it writes (through copies: either may be 3 or 4)
            read, write = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(read, 3)
            os.dup2(write, 4)

        self.process = subprocess.Popen(
            [browser, *CHROMIUM_FLAGS, f"--window-size={size[0]},{size[1]}", "about:blank"],
            pass_fds=(3, 4), preexec_fn=plumb,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._next_id, self._buffer = 0, b""

    def call(self, method: str, session: str | None = None, **params: object) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if session is not None:
            message["sessionId"] = session
        os.write(self._out, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buffer:
                chunk = os.read(self._in, 1 << 20)
                if not chunk:
                    raise RuntimeError("Chromium closed its DevTools pipe")
                self._buffer += chunk
            raw, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def close(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()


def screenshot(rrd: Path, png: Path, wait_s: float, size: tuple[int, int], clip: tuple[int, ...] | None,
               colors: int, when: str | None = None) -> None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        raise SystemExit("no chromium on PATH: apt-get install -y chromium")
    web_port, grpc_port = free_port(), free_port()
    server = subprocess.Popen(
        [*rerun_command(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
         "--port", str(grpc_port), str(rrd)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )
    chrome = None
    try:
        deadline = time.monotonic() + 60.0
        while True:  # until the web viewer answers
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2).close()
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise SystemExit("the Rerun web viewer did not start")
                time.sleep(0.2)
        fragment = f"#when={TIMELINE}@{when}" if when else ""
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy{fragment}", safe="")
        chrome = DevTools(browser, size)
        target = chrome.call("Target.createTarget", url="about:blank")["targetId"]
        session = chrome.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        chrome.call("Emulation.setDeviceMetricsOverride", session, width=size[0], height=size[1],
                    deviceScaleFactor=1, mobile=False)
        chrome.call("Page.navigate", session, url=f"http://127.0.0.1:{web_port}/?url={source}")
        time.sleep(wait_s)  # the viewer's wasm compiles, the file streams in and the first frames render
        params: dict = {"format": "png"}
        if clip is not None:
            params["clip"] = dict(zip(("x", "y", "width", "height"), clip), scale=1)
        data = base64.b64decode(chrome.call("Page.captureScreenshot", session, **params)["data"])
    finally:
        if chrome is not None:
            chrome.close()
        server.terminate()
        server.wait(10)
    try:
        from PIL import Image

        buffer = io.BytesIO()
        Image.open(io.BytesIO(data)).convert("RGB").quantize(colors).save(buffer, format="PNG", optimize=True)
        data = buffer.getvalue()
    except ImportError:
        pass
    png.write_bytes(data)
    print(f"{png}: {len(data) / 1024:.0f} kB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--wait", type=float, default=40.0, help="seconds between opening and the screenshot")
    parser.add_argument("--size", default="1600x900", help="window size, WIDTHxHEIGHT (CSS pixels)")
    parser.add_argument("--clip", help="X,Y,W,H: save only this rectangle of the page")
    parser.add_argument("--colors", type=int, default=256, help="palette size of the saved PNG (Pillow)")
    parser.add_argument("--when", help="open with the time cursor there, e.g. 5.04s (the viewer URL's #when=)")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    clip = tuple(int(v) for v in args.clip.split(",")) if args.clip else None
    screenshot(args.rrd, args.png, args.wait, (width, height), clip, args.colors, args.when)


if __name__ == "__main__":
    main()
