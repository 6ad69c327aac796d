"""A lossy MAVLink relay for the tests: the companion on one side (UDP), an autopilot on the other.

``Relay(upstream, loss)`` connects to the autopilot (a pymavlink connection string: ArduCopter's
TCP SERIAL0, or PX4's UDP onboard link), listens on a free loopback UDP port for the companion
(which connects with ``udpout:127.0.0.1:<port>`` and must send first), and forwards every
MAVLink message each way, dropping each with probability ``loss`` (seeded). Messages, not
bytes, are dropped, as on a radio link that loses packets. ``spare(msg)`` names messages never
dropped (a lock-step simulation's time grants and their ACKs: the test bench's clock, not
MAVLink traffic).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import socket
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink import mavutil


class Relay:
    """See the module docstring; ``start()``, ``port``, ``stop()``; counts in ``dropped``."""

    def __init__(
        self,
        upstream: str,
        loss: float,
        seed: int = 0,
        spare: Callable[[Any], bool] | None = None,
    ) -> None:
        self.loss = loss
        self.spare = spare
        self._parser = mavutil.mavlink.MAVLink(None)  # reads the companion's datagrams
        self.rng = np.random.default_rng(seed)
        self.up = mavutil.mavlink_connection(upstream, source_system=254, source_component=1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None
        self.dropped = {"up": 0, "down": 0}
        self.passed = {"up": 0, "down": 0}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._threads = [
            threading.Thread(target=self._downstream, daemon=True, name="relay-down"),
            threading.Thread(target=self._upstream, daemon=True, name="relay-up"),
        ]

    def _lost(self, way: str) -> bool:
        with self._lock:
            lost = self.rng.random() < self.loss
        (self.dropped if lost else self.passed)[way] += 1
        return lost

    def _downstream(self) -> None:
        """Autopilot -> companion."""
        while not self._stop.is_set():
            msg = self.up.recv_msg()
            if msg is None:
                self.up.select(0.02)
                continue
            if msg.get_type() == "BAD_DATA" or self.peer is None:
                continue
            if not self._spared(msg) and self._lost("down"):
                continue
            try:
                self.sock.sendto(bytes(msg.get_msgbuf()), self.peer)
            except OSError:
                pass

    def _upstream(self) -> None:
        """Companion -> autopilot."""
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.peer = addr
            if self._spared_datagram(data) or not self._lost("up"):
                self.up.write(data)

    def _spared(self, msg: Any) -> bool:
        return self.spare is not None and self.spare(msg)

    def _spared_datagram(self, data: bytes) -> bool:
        if self.spare is None:
            return False
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - not MAVLink: forwarded (or dropped) as it is
            return False
        return any(self.spare(m) for m in msgs)

    def start(self) -> Relay:
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.sock.close()
        self.up.close()
