"""The one module that owns the companion's pymavlink connection.

``MavLink`` connects with a MAVProxy-style connection string, speaks MAVLink 2 (ardupilotmega
dialect), identifies itself as an onboard computer (MAV_COMP_ID_ONBOARD_COMPUTER, HEARTBEAT of
MAV_TYPE_ONBOARD_CONTROLLER at 1 Hz, system id adopted from the autopilot), discovers the
autopilot from its HEARTBEAT (flavor from the ``autopilot`` field), asks for the streams it needs
with MAV_CMD_SET_MESSAGE_INTERVAL (ArduPilot sends nothing, ADSB_VEHICLE included, until asked),
notices when the autopilot goes silent and when it returns, feeds the vehicle clock from the
autopilot's time_boot_ms and SYSTEM_TIME, and optionally enforces MAVLink 2 signing.

Services (traffic intake, telemetry, the mission client) sit on top of it:

* ``subscribe(types, callback)``: callback(msg) for every message of those types (called on the
  receiving thread; keep it short; an exception in it is counted, never propagated);
* ``queue(types, predicate)``: a ``MessageQueue`` to wait for particular replies with
  ``get(timeout_s)`` (open it before sending the request, so no reply is missed);
* ``subscribe_events(callback)``: autopilot found / lost / back;
* ``send(msg)`` (thread-safe), ``mav`` to encode messages, ``command_long``;
* ``mission_transfer()``: held around every mission-protocol transfer (of any mission type, by
  any client on this link or beside it), so that two never overlap: PX4 keeps one transfer at a
  time for all mission types;
* ``interrupt()``: every wait on the link (a reply, the autopilot, a held transfer) ends within
  ``INTERRUPT_POLL_S`` with ``LinkInterrupted`` until ``resume()``; safe to call from a signal
  handler (it only sets a flag).

Either ``start()`` a background receive thread, or drive ``poll(timeout_s)`` from one thread;
``MessageQueue.get`` and ``wait_autopilot`` work in both modes.

Protocol pages followed: MAVLink HEARTBEAT/"Heartbeat/Connection Protocol", "Message Signing",
MAV_CMD_SET_MESSAGE_INTERVAL (511) of the "Message Interval Protocol".
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink.mavutil is imported: speak MAVLink 2

import contextlib
import hashlib
import logging
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from companion.config import LinkConfig
from companion.mavlink.clock import VehicleClock
from companion.mavlink.mav_types import is_vehicle
from companion.mavlink.timebase import WALL, Timebase

mavlink = mavutil.mavlink
log = logging.getLogger(__name__)

MAV_COMP_ID_AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1
MAV_COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER

_FLAVORS = {
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot",
    mavlink.MAV_AUTOPILOT_PX4: "px4",
}

_UDP_TCP_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "udpbcast:")


class LinkError(RuntimeError):
    """The link cannot do what was asked (not open, bad connection string, ...)."""


class LinkTimeout(LinkError):
    """Waiting on the link ran out of time."""


class LinkInterrupted(LinkError):
    """A wait on the link was interrupted (``MavLink.interrupt()``: the process is stopping)."""


INTERRUPT_POLL_S = 0.1  # timebase seconds: how soon a wait sees interrupt() at the latest


class LinkEvent(Enum):
    AUTOPILOT_FOUND = "autopilot_found"
    AUTOPILOT_LOST = "autopilot_lost"
    AUTOPILOT_BACK = "autopilot_back"


@dataclass(frozen=True)
class AutopilotInfo:
    """The autopilot found on the link, from its HEARTBEAT."""

    sysid: int
    compid: int
    flavor: str  # "ardupilot" | "px4" | "generic"
    autopilot: int  # MAV_AUTOPILOT
    mav_type: int  # MAV_TYPE


@dataclass
class LinkCounters:
    """Counts of what the link saw; every dropped message is counted under its reason."""

    received: int = 0
    """Valid messages from others, dispatched."""
    sent: int = 0
    bad_data: int = 0
    """Unparseable bytes / CRC errors (pymavlink BAD_DATA), signature failures excluded."""
    bad_signature: int = 0
    """Signed with a wrong key, or a replayed/old signature timestamp (signing on)."""
    unsigned_rejected: int = 0
    """Unsigned messages dropped because signing is on."""
    own_echo: int = 0
    """Our own messages coming back (e.g. a broadcast link)."""
    dispatch_errors: int = 0
    """Exceptions raised by subscribers (logged, never propagated)."""
    io_errors: int = 0


@dataclass(frozen=True)
class Connection:
    """A parsed connection string: the pymavlink device and serial baud rate."""

    device: str
    baud: int
    is_network: bool


def parse_connection(text: str, default_baud: int = 57600) -> Connection:
    """Parse a MAVProxy-style connection string.

    Accepts ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``udp:HOST:PORT`` (= udpin),
    ``tcp:HOST:PORT`` (client), ``tcpin:HOST:PORT`` (server), ``udpbcast:HOST:PORT`` and serial
    ``DEVICE[,BAUD]`` (``/dev/ttyACM0,57600``, ``COM3,115200``). Raises ValueError naming the part.
    """
    text = text.strip()
    if not text:
        raise ValueError("empty connection string")
    if text.startswith(_UDP_TCP_PREFIXES):
        prefix, _, rest = text.partition(":")
        host, sep, port = rest.rpartition(":")
        if not sep or not host:
            raise ValueError(f"connection {text!r}: expected {prefix}:HOST:PORT")
        if not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ValueError(f"connection {text!r}: port {port!r} is not a number in 0..65535")
        if prefix == "udp":
            text = f"udpin:{rest}"
        return Connection(text, default_baud, True)
    device, sep, baud_text = text.partition(",")
    baud = default_baud
    if sep:
        if not baud_text.isdigit() or int(baud_text) <= 0:
            raise ValueError(f"connection {text!r}: baud {baud_text!r} is not a positive integer")
        baud = int(baud_text)
    return Connection(device, baud, False)


def load_signing_key(path: str | Path) -> bytes:
    """Read a 32-byte MAVLink 2 signing key from a file.

    The file holds 64 hex digits, or exactly 32 raw bytes, or else a passphrase whose SHA-256 is the
    key (MAVProxy's ``signing setup PASSPHRASE`` convention).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"signing key file {str(path)!r}: {exc.strerror}") from None
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    if not text:
        raise ValueError(f"signing key file {str(path)!r} is empty")
    return hashlib.sha256(text).digest()


def message_id(name: str) -> int:
    """The MAVLink message id of a message name (ardupilotmega dialect); ValueError if unknown."""
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name.upper()}", None)
    if msg_id is None:
        raise ValueError(f"unknown MAVLink message name {name!r}")
    return int(msg_id)


Callback = Callable[[Any], None]
EventCallback = Callable[[LinkEvent, AutopilotInfo], None]


class Subscription:
    """Handle returned by ``MavLink.subscribe``; ``cancel()`` stops the callbacks."""

    def __init__(self, link: MavLink, types: tuple[str | None, ...], callback: Callback) -> None:
        self._link = link
        self._types = types
        self._callback = callback

    def cancel(self) -> None:
        self._link._unsubscribe(self._types, self._callback)


class MessageQueue:
    """Messages of given types (and matching ``predicate``) kept for a waiting caller.

    Use as a context manager around a request::

        with link.queue({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}) as replies:
            link.send(link.mav.mission_count_encode(...))
            reply = replies.get(timeout_s=1.5)   # None on timeout

    Holds at most ``maxlen`` messages (oldest dropped first, counted in ``overflowed``).
    """

    def __init__(
        self,
        link: MavLink,
        types: Iterable[str] | str | None,
        predicate: Callable[[Any], bool] | None = None,
        maxlen: int = 1000,
    ) -> None:
        self._link = link
        self._predicate = predicate
        self._items: deque[Any] = deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self.overflowed = 0
        self._subscription = link.subscribe(types, self._push)

    def _push(self, msg: Any) -> None:
        if self._predicate is not None and not self._predicate(msg):
            return
        with self._cond:
            if len(self._items) >= self._maxlen:
                self._items.popleft()
                self.overflowed += 1
            self._items.append(msg)
            self._cond.notify_all()

    def get(self, timeout_s: float) -> Any | None:
        """The next matching message, waiting up to ``timeout_s`` (timebase seconds); None if
        none came."""
        tb = self._link.timebase
        start = tb.monotonic()
        while True:
            with self._cond:
                if self._items:
                    return self._items.popleft()
                self._link.check_interrupt()
                remaining = start + timeout_s - tb.monotonic()
                if remaining <= 0.0:
                    return None
                if self._link.running:
                    step = min(remaining, INTERRUPT_POLL_S)
                    tb.wait(self._cond, step, tb.monotonic() - start)
                    continue
            self._link.poll(min(remaining, 0.05))

    def cancel(self) -> None:
        self._subscription.cancel()

    def __enter__(self) -> MessageQueue:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cancel()


@dataclass
class _StreamRequest:
    rate_hz: float
    requested_mono: float = -1.0
    tries: int = 0
    seen: bool = False


class MavLink:
    """The companion's MAVLink connection to its autopilot (see the module docstring)."""

    def __init__(self, config: LinkConfig | None = None, timebase: Timebase | None = None) -> None:
        self.config = config or LinkConfig()
        self.timebase = timebase or WALL
        self.clock = VehicleClock(monotonic=self.timebase.monotonic)
        self._mono = self.timebase.monotonic
        self._conn: Any = None
        self._connection = parse_connection(self.config.connect, self.config.baud)
        self._streams = {
            message_id(name): _StreamRequest(rate) for name, rate in self.config.streams_hz.items()
        }
        self._signing_key = (
            load_signing_key(self.config.signing_key_file) if self.config.signing_key_file else None
        )
        self._subs: dict[str | None, tuple[Callback, ...]] = {}
        self._event_subs: tuple[EventCallback, ...] = ()
        self._subs_lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._poll_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._found = threading.Condition()
        self._counters = LinkCounters()
        self.sysid = self.config.sysid if self.config.sysid is not None else 1
        self.compid = self.config.compid
        self.autopilot: AutopilotInfo | None = None
        self.autopilot_alive = False
        self._last_autopilot_hb_mono = -1.0
        self._next_heartbeat_mono = 0.0
        self._interrupted = False
        self._transfer_lock = threading.Lock()

    # ----------------------------------------------------------------- lifecycle

    def open(self) -> MavLink:
        """Open the connection and send the first heartbeat (a udpout peer learns us from it)."""
        if self._conn is not None:
            return self
        try:
            self._conn = mavutil.mavlink_connection(
                self._connection.device,
                baud=self._connection.baud,
                source_system=self.sysid,
                source_component=self.compid,
                dialect="ardupilotmega",
                autoreconnect=True,
            )
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open MAVLink link {self.config.connect!r}: {exc}") from exc
        if self._signing_key is not None:
            self._conn.setup_signing(
                self._signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=lambda _mav, _msg_id: False,
                link_id=self.config.signing_link_id,
            )
        self._tick(self._mono())
        return self

    def start(self) -> MavLink:
        """Open if needed and start the background receive thread."""
        self.open()
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="ccrrt-mavlink", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the receive thread (if any) and close the connection."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> MavLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        """True while the background receive thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def local_port(self) -> int | None:
        """The local UDP/TCP port (useful after ``udpin:127.0.0.1:0``), None for serial."""
        port = getattr(self._conn, "port", None)
        try:
            return int(port.getsockname()[1])
        except (AttributeError, OSError, TypeError, IndexError):
            return None

    @property
    def mav(self) -> Any:
        """The pymavlink MAVLink object, for ``*_encode`` calls (send the result with ``send``)."""
        self._require_open()
        return self._conn.mav

    @property
    def sent(self) -> int:
        """Messages sent so far (what ``counters`` says, without its snapshot: a lock-step
        timebase asks at every wait)."""
        return self._counters.sent

    @property
    def counters(self) -> LinkCounters:
        """A snapshot of the link counters."""
        snap = replace(self._counters)
        if self._conn is not None and self._signing_key is not None:
            signing = self._conn.mav.signing
            snap.bad_signature = signing.badsig_count
            snap.unsigned_rejected = signing.reject_count - signing.badsig_count
        return snap

    # ----------------------------------------------------------------- services

    def subscribe(self, types: Iterable[str] | str | None, callback: Callback) -> Subscription:
        """Call ``callback(msg)`` for each received message of ``types`` (None: every message)."""
        keys: tuple[str | None, ...]
        if types is None:
            keys = (None,)
        elif isinstance(types, str):
            keys = (types,)
        else:
            keys = tuple(types)
        with self._subs_lock:
            subs = dict(self._subs)
            for key in keys:
                subs[key] = (*subs.get(key, ()), callback)
            self._subs = subs
        return Subscription(self, keys, callback)

    def _unsubscribe(self, keys: tuple[str | None, ...], callback: Callback) -> None:
        with self._subs_lock:
            subs = dict(self._subs)
            for key in keys:
                remaining = tuple(cb for cb in subs.get(key, ()) if cb is not callback)
                if remaining:
                    subs[key] = remaining
                else:
                    subs.pop(key, None)
            self._subs = subs

    def queue(
        self,
        types: Iterable[str] | str | None,
        predicate: Callable[[Any], bool] | None = None,
        maxlen: int = 1000,
    ) -> MessageQueue:
        """A ``MessageQueue`` collecting messages of ``types`` that satisfy ``predicate``."""
        return MessageQueue(self, types, predicate, maxlen)

    def subscribe_events(self, callback: EventCallback) -> None:
        """Call ``callback(event, autopilot)`` on autopilot found / lost / back."""
        with self._subs_lock:
            self._event_subs = (*self._event_subs, callback)

    def send(self, msg: Any) -> None:
        """Send an encoded message (thread-safe; signs it when signing is on)."""
        self._require_open()
        with self._send_lock:
            self._conn.mav.send(msg)
            self._counters.sent += 1

    def command_long(self, command: int, *params: float, confirmation: int = 0) -> None:
        """Send COMMAND_LONG ``command`` with up to 7 params to the autopilot."""
        target = self._require_autopilot()
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.send(
            self.mav.command_long_encode(target.sysid, target.compid, command, confirmation, *p[:7])
        )

    def request_message_interval(self, name: str, rate_hz: float) -> None:
        """Ask the autopilot for ``name`` at ``rate_hz`` (0 stops it); re-asked on its return."""
        msg_id = message_id(name)
        self._streams[msg_id] = _StreamRequest(rate_hz)
        if self.autopilot is not None:
            self._send_stream_request(msg_id, self._mono())

    # ----------------------------------------------------------------- stopping

    def interrupt(self) -> None:
        """End every wait on the link with LinkInterrupted until ``resume()`` (module
        docstring; signal-safe: it takes no lock)."""
        self._interrupted = True

    def resume(self) -> None:
        """Waits wait again (after an interrupt, for the last commands before closing)."""
        self._interrupted = False

    @property
    def interrupted(self) -> bool:
        return self._interrupted

    def check_interrupt(self) -> None:
        """LinkInterrupted if ``interrupt()`` was called (for the waits of services on top)."""
        if self._interrupted:
            raise LinkInterrupted("interrupted: the companion is stopping")

    @contextlib.contextmanager
    def mission_transfer(self) -> Iterator[None]:
        """Hold the link's one mission-protocol transfer (module docstring); waiting for it
        is interruptible."""
        while not self._transfer_lock.acquire(timeout=INTERRUPT_POLL_S):
            self.check_interrupt()
        try:
            self.check_interrupt()
            yield
        finally:
            self._transfer_lock.release()

    def wait_autopilot(self, timeout_s: float) -> AutopilotInfo:
        """Block until the autopilot's heartbeat has been seen; LinkTimeout after ``timeout_s``
        (timebase seconds)."""
        start = self._mono()
        with self._found:
            while self.autopilot is None:
                self.check_interrupt()
                remaining = start + timeout_s - self._mono()
                if remaining <= 0.0:
                    raise LinkTimeout(
                        f"no autopilot heartbeat on {self.config.connect!r} within {timeout_s:g} s"
                    )
                if self.running:
                    step = min(remaining, INTERRUPT_POLL_S)
                    self.timebase.wait(self._found, step, self._mono() - start)
                else:
                    self._found.release()
                    try:
                        self.poll(min(remaining, 0.05))
                    finally:
                        self._found.acquire()
        return self.autopilot

    # ----------------------------------------------------------------- receiving

    def poll(self, timeout_s: float = 0.0) -> int:
        """Receive and dispatch what has arrived (waiting up to ``timeout_s`` for the first byte),
        send due heartbeats and stream requests; return the number of messages handled.

        Call from one thread only, and not while the background thread runs.
        """
        self._require_open()
        if self.running and threading.current_thread() is not self._thread:
            raise LinkError("poll() called while the background receive thread is running")
        with self._poll_lock:
            n = self._drain()
            if n == 0 and timeout_s > 0.0:
                wait_s = min(timeout_s, max(0.0, self._next_heartbeat_mono - self._mono()))
                if wait_s > 0.0:
                    self._conn.select(wait_s)
                n = self._drain()
            self._tick(self._mono())
            return n

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll(0.05)
            except Exception:  # the receive thread must survive anything; log and go on
                self._counters.io_errors += 1
                log.exception("MAVLink receive loop error")
                self._stop.wait(0.1)

    def _drain(self, max_messages: int = 2000) -> int:
        n = 0
        while n < max_messages:
            conn = self._conn
            if conn is None or self._stop.is_set():  # closing: the connection is going away
                return n
            try:
                msg = conn.recv_msg()
            except OSError:
                self._counters.io_errors += 1
                return n
            if msg is None:
                return n
            n += 1
            self._handle(msg)
        return n

    def _handle(self, msg: Any) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if "signature" not in str(getattr(msg, "reason", "")).lower():
                self._counters.bad_data += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self.sysid, self.compid):
            self._counters.own_echo += 1
            return
        self._counters.received += 1
        now = self._mono()
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, src, now)
        ap = self.autopilot
        if ap is not None and src == (ap.sysid, ap.compid):
            boot_ms = getattr(msg, "time_boot_ms", None)
            if isinstance(boot_ms, int):  # the clock keeps one sample per 20 ms (clock.py)
                self.clock.observe_boot_ms(boot_ms, now)
            if mtype == "SYSTEM_TIME":
                self.clock.observe_system_time(msg.time_unix_usec, msg.time_boot_ms)
            stream = self._streams.get(msg.get_msgId())
            if stream is not None:
                stream.seen = True
        subs = self._subs
        for cb in (*subs.get(mtype, ()), *subs.get(None, ())):
            try:
                cb(msg)
            except Exception:  # a subscriber's bug must not stop the link
                self._counters.dispatch_errors += 1
                log.exception("subscriber %r failed on %s", cb, mtype)

    def _on_heartbeat(self, msg: Any, src: tuple[int, int], now: float) -> None:
        if not is_vehicle(msg.type) or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        ap = self.autopilot
        if ap is None:
            wanted = self.config.target_system
            if (wanted is not None and src[0] != wanted) or src[1] != MAV_COMP_ID_AUTOPILOT1:
                return
            ap = AutopilotInfo(
                sysid=src[0],
                compid=src[1],
                flavor=_FLAVORS.get(msg.autopilot, "generic"),
                autopilot=msg.autopilot,
                mav_type=msg.type,
            )
            if self.config.sysid is None:
                self.sysid = ap.sysid
                self._conn.mav.srcSystem = ap.sysid
            self.autopilot = ap
            self._last_autopilot_hb_mono = now
            self.autopilot_alive = True
            log.info("autopilot found: %s", ap)
            self._next_heartbeat_mono = now  # announce ourselves under the adopted id at once
            self._restart_streams(now)
            with self._found:
                self._found.notify_all()
            self._emit(LinkEvent.AUTOPILOT_FOUND, ap)
        elif src == (ap.sysid, ap.compid):
            self._last_autopilot_hb_mono = now
            if not self.autopilot_alive:
                self.autopilot_alive = True
                log.info("autopilot back: %s", ap)
                self._restart_streams(now)
                self._emit(LinkEvent.AUTOPILOT_BACK, ap)

    def _emit(self, event: LinkEvent, ap: AutopilotInfo) -> None:
        for cb in self._event_subs:
            try:
                cb(event, ap)
            except Exception:
                self._counters.dispatch_errors += 1
                log.exception("event subscriber %r failed on %s", cb, event)

    # ----------------------------------------------------------------- periodic work

    def _tick(self, now: float) -> None:
        if now >= self._next_heartbeat_mono:
            self._send_heartbeat()
            self._next_heartbeat_mono = now + 1.0 / self.config.heartbeat_hz
        ap = self.autopilot
        if ap is None:
            return
        if self.autopilot_alive and now - self._last_autopilot_hb_mono > self.config.silence_s:
            self.autopilot_alive = False
            log.warning("autopilot silent for %.1f s", now - self._last_autopilot_hb_mono)
            self._emit(LinkEvent.AUTOPILOT_LOST, ap)
        if self.autopilot_alive:
            cfg = self.config
            for msg_id, req in self._streams.items():
                if req.seen or req.rate_hz <= 0 or req.tries >= cfg.stream_tries:
                    continue  # (a stream turned off is asked once, and again on return)
                pause = min(cfg.stream_rerequest_s * 2.0 ** (req.tries - 1), 30.0)
                if now - req.requested_mono >= pause:
                    self._send_stream_request(msg_id, now)
                    if req.tries == cfg.stream_tries:
                        log.warning(
                            "%s: not seen after %d requests; asking no more",
                            mavlink.mavlink_map[msg_id].msgname, req.tries,
                        )  # fmt: skip

    def _send_heartbeat(self) -> None:
        self.send(
            self._conn.mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def _restart_streams(self, now: float) -> None:
        for msg_id, req in self._streams.items():
            req.tries = 0
            req.seen = False
            self._send_stream_request(msg_id, now)

    def _send_stream_request(self, msg_id: int, now: float) -> None:
        req = self._streams[msg_id]
        interval_us = -1.0 if req.rate_hz <= 0.0 else 1e6 / req.rate_hz
        req.tries += 1
        req.requested_mono = now
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us)

    def _require_open(self) -> None:
        if self._conn is None:
            raise LinkError("MAVLink connection is not open (call open() or start())")

    def _require_autopilot(self) -> AutopilotInfo:
        if self.autopilot is None:
            raise LinkError("no autopilot found on the link yet")
        return self.autopilot
