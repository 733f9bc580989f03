"""A test autopilot that behaves on the wire as PX4's simulator_mavlink does (firmware_bridge.hil_link), driven by
a policy: frame -> (controls, armed).  It records every frame it got."""

from __future__ import annotations

import threading
from typing import Callable, Sequence

from firmware_bridge.hil_link import HilLink, HilLinkClosed, SensorFrame

Policy = Callable[[SensorFrame], tuple[Sequence[float], bool]]


def disarmed(frame: SensorFrame) -> tuple[Sequence[float], bool]:
    return [0.0] * 16, False


class Px4LikeAutopilot(threading.Thread):
    """Connects (TCP) or binds (UDP; port 0: any), then answers each id-0 HIL_SENSOR with one HIL_ACTUATOR_CONTROLS.

    ``bound`` is set once its socket is bound (UDP: ``port`` is then the bound port) or connected (TCP).  Stops
    after ``max_frames`` frames, when the simulator goes away, or after ``silence_s`` without a frame.
    ``reply`` (frame index -> bool) lets a test skip answers to make the autopilot fall silent.
    """

    def __init__(self, transport: str, port: int, policy: Policy = disarmed, max_frames: int | None = None,
                 silence_s: float = 5.0, reply: Callable[[int], bool] | None = None) -> None:
        super().__init__(daemon=True)
        self.link = HilLink(transport, "127.0.0.1", port)
        self.policy = policy
        self.max_frames = max_frames
        self.silence_s = silence_s
        self.reply = reply
        self.frames: list[SensorFrame] = []
        self.error: Exception | None = None
        self.bound = threading.Event()
        self.connected = threading.Event()

    @property
    def port(self) -> int:
        return self.link.port

    def wait_bound(self, timeout_s: float = 20.0) -> int:
        """The port, once bound or connected (AssertionError if not within ``timeout_s``)."""
        assert self.bound.wait(timeout_s), f"the test autopilot did not bind within {timeout_s} s: {self.error}"
        return self.port

    def run(self) -> None:
        try:
            self.link.open(timeout_s=20.0)
            self.bound.set()
            self.link.handshake(timeout_s=20.0)
            self.connected.set()
            while self.max_frames is None or len(self.frames) < self.max_frames:
                frame = self.link.next_sensor_frame(self.silence_s)
                if frame is None:
                    break
                self.frames.append(frame)
                if self.reply is None or self.reply(len(self.frames) - 1):
                    controls, armed = self.policy(frame)
                    self.link.send_actuators(frame.time_usec, controls, armed)
        except HilLinkClosed:
            pass
        except Exception as exc:  # surfaced by the test
            self.error = exc
        finally:
            self.link.close()
