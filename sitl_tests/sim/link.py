"""The sim's MAVLink link: one listening UDP or TCP endpoint serving several clients at once.

``udpin:127.0.0.1:PORT`` learns each client's address from its first datagram (a client using
``udpout:`` must send first, normally a HEARTBEAT); ``tcpin:127.0.0.1:PORT`` accepts any number
of connections. Telemetry is broadcast to every known client; replies go to the client that asked.
Like an autopilot's MAVLink routing, a message from one client that is not addressed to the sim
(target_system other than ours, or broadcast) is forwarded to the other clients.

Malformed input (bad CRC, unknown message id, garbage) is counted in ``bad_messages`` and dropped.
Faults (``faults.FaultChannel``) act per MAVLink message, on the wall clock, in both directions.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before any pymavlink import: speak MAVLink 2

import logging
import selectors
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim.faults import FaultChannel
from sitl_tests.sim.lockstep import LOCKSTEP_COMMAND

log = logging.getLogger("sitl.link")

ClientKey = tuple  # ("udp", host, port) or ("tcp", fileno)


def parse_listen_url(url: str) -> tuple[str, str, int]:
    """Split ``udpin:HOST:PORT`` / ``tcpin:HOST:PORT``; raise ValueError naming the bad part."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "tcpin"):
        raise ValueError(f"--listen: expected udpin:HOST:PORT or tcpin:HOST:PORT, got {url!r}")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(
            f"--listen: port must be an integer, got {parts[2]!r} in {url!r}"
        ) from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--listen: port {port} out of range 0..65535 in {url!r}")
    return parts[0], parts[1], port


class Encoder:
    """Packs messages as MAVLink 2 from any (sysid, compid), keeping one sequence per source."""

    def __init__(self) -> None:
        self._mavs: dict[tuple[int, int], mavlink2.MAVLink] = {}

    def encode(self, msg: mavlink2.MAVLink_message, sysid: int = 1, compid: int = 1) -> bytes:
        mav = self._mavs.get((sysid, compid))
        if mav is None:
            mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            self._mavs[(sysid, compid)] = mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return bytes(buf)


@dataclass
class _Client:
    key: ClientKey
    parser: mavlink2.MAVLink
    sock: socket.socket | None = None  # TCP only
    sysids: set[int] = field(default_factory=set)


class Link:
    """A listening MAVLink endpoint; see the module docstring."""

    def __init__(
        self,
        url: str,
        sysid: int,
        inbound: FaultChannel,
        outbound: FaultChannel,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.scheme, host, port = parse_listen_url(url)
        self.clock = clock  # the faults' time: the wall clock, or the sim's in lock-step
        self.grants: list[tuple[ClientKey, mavlink2.MAVLink_message]] = []
        self.sysid = sysid
        self.inbound = inbound
        self.outbound = outbound
        self.bad_messages = 0
        self.outage = False  # set by the main loop from the fault schedule
        self.clients: dict[ClientKey, _Client] = {}
        self._sel = selectors.DefaultSelector()
        if self.scheme == "udpin":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        if self.scheme == "tcpin":
            self.sock.listen(8)
        self.sock.setblocking(False)
        self._sel.register(self.sock, selectors.EVENT_READ)
        self.host, self.port = self.sock.getsockname()[:2]

    @property
    def url(self) -> str:
        return f"{self.scheme}:{self.host}:{self.port}"

    def close(self) -> None:
        for c in self.clients.values():
            if c.sock is not None:
                c.sock.close()
        self.sock.close()
        self._sel.close()

    # ---- receiving ------------------------------------------------------------------------
    def _client(self, key: ClientKey, sock: socket.socket | None = None) -> _Client:
        c = self.clients.get(key)
        if c is None:
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            c = _Client(key=key, parser=parser, sock=sock)
            self.clients[key] = c
            log.info("new client %s", key)
        return c

    def _parse(self, client: _Client, data: bytes, now_s: float) -> None:
        parser = client.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input: count and drop
            self.bad_messages += 1
            log.info("dropped malformed input from %s: %s", client.key, exc)
            msgs = []
            self._reset(parser)
        if client.sock is None and parser.buf_len() > 0:
            # A datagram holds whole packets: a partial one left over is garbage, and must not
            # swallow the start of the next datagram.
            self.bad_messages += 1
            self._reset(parser)
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.bad_messages += 1
                continue
            if msg.get_type() == "COMMAND_LONG" and msg.command == LOCKSTEP_COMMAND:
                self.grants.append((client.key, msg))  # the bench's clock: no faults
                continue
            if self.outage:
                continue
            self.inbound.push((client.key, msg), now_s)

    @staticmethod
    def _reset(parser: mavlink2.MAVLink) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def wait(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` (wall seconds) for input and take in whatever arrived."""
        now = self.clock()
        for key, _ in self._sel.select(max(0.0, timeout_s)):
            sock = key.fileobj
            if sock is self.sock and self.scheme == "udpin":
                while True:
                    try:
                        data, addr = self.sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError as exc:  # e.g. ICMP port unreachable surfaced on Linux
                        log.debug("udp recv error: %s", exc)
                        break
                    self._parse(self._client(("udp", addr[0], addr[1])), data, now)
            elif sock is self.sock:
                try:
                    conn, addr = self.sock.accept()
                except (BlockingIOError, InterruptedError):
                    continue
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._client(("tcp", conn.fileno()), conn)
                self._sel.register(conn, selectors.EVENT_READ)
            else:
                ckey = ("tcp", sock.fileno())
                try:
                    data = sock.recv(65535)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    data = b""
                if not data:
                    self._drop_tcp(ckey)
                    continue
                self._parse(self.clients[ckey], data, now)

    def _drop_tcp(self, ckey: ClientKey) -> None:
        c = self.clients.pop(ckey, None)
        if c is not None and c.sock is not None:
            self._sel.unregister(c.sock)
            c.sock.close()
            log.info("client %s disconnected", ckey)

    def received(self, now_s: float) -> list[tuple[ClientKey, mavlink2.MAVLink_message]]:
        """Messages due for the sim after inbound faults, routed: others' traffic is forwarded."""
        out = []
        for key, msg in self.inbound.due(now_s):
            client = self.clients.get(key)
            if client is None:
                continue
            client.sysids.add(msg.get_srcSystem())
            target = getattr(msg, "target_system", 0)
            if target != self.sysid:
                self._forward(key, msg, now_s)
            if target in (0, self.sysid):
                out.append((key, msg))
        return out

    def _forward(self, source: ClientKey, msg: mavlink2.MAVLink_message, now_s: float) -> None:
        buf = bytes(msg.get_msgbuf())
        for key in list(self.clients):
            if key != source:
                self.outbound.push((key, buf), now_s)

    # ---- sending --------------------------------------------------------------------------
    def send(self, data: bytes, key: ClientKey | None = None) -> None:
        """Queue ``data`` to one client (``key``) or all clients (None), through outbound faults."""
        if self.outage:
            return
        now = self.clock()
        keys = [key] if key is not None else list(self.clients)
        for k in keys:
            self.outbound.push((k, data), now)

    def flush(self) -> None:
        """Put every outbound message that is due on the wire."""
        for key, data in self.outbound.due(self.clock()):
            self.send_now(data, key)

    def send_now(self, data: bytes, key: ClientKey) -> None:
        """Put ``data`` on the wire to one client at once, past the faults."""
        client = self.clients.get(key)
        if client is not None:
            try:
                if key[0] == "udp":
                    self.sock.sendto(data, (key[1], key[2]))
                else:
                    client.sock.sendall(data)
            except (BlockingIOError, InterruptedError):
                log.debug("send buffer full for %s: message dropped", key)
            except OSError as exc:
                log.debug("send to %s failed: %s", key, exc)
                if key[0] == "tcp":
                    self._drop_tcp(key)

    def next_event_s(self) -> float | None:
        """Time (``clock``) of the next delayed/held message in either direction."""
        times = [t for t in (self.inbound.next_release_s(), self.outbound.next_release_s()) if t]
        return min(times) if times else None
