"""Mission transfers through MAVSDK-Python 4.x's ``MissionRaw`` (``--uploader mavsdk``).

``MavsdkMissionClient`` is a ``mission_client.MissionUploader``, as ``MissionClient`` is (upload,
download, clear, set_current, close; ``UploadReport``; ``MissionItem`` lists; ``MissionError``)
for users
who already build on MAVSDK. It opens a MAVSDK connection of its own, as a companion computer
(``ComponentType.COMPANION_COMPUTER``: system id 1, component id 195), beside the companion's
pymavlink link, and moves items field by field between ``MissionItem`` and MAVSDK's
MISSION_ITEM_INT-shaped ``mission_raw.MissionItem``. Only MAV_MISSION_TYPE_MISSION is transferred.

MAVSDK runs the protocol itself (its own wall-clock timeouts and retries; they cannot be set from
Python), so ``ProtocolTimeouts`` supplies the deadline and the retry count here:

- A MAVSDK upload gives up with TIMEOUT after 5 retries and counts every repeated request, so at
  20 % loss each way a 30-item upload fails now and then (sitl_tests/test_sim_faults.py). A
  TIMEOUT is therefore retried whole, until the deadline; any other result is an error at once.
  Past the deadline the running transfer is cancelled.
- The vehicle's item requests (MISSION_REQUEST_INT, or the legacy MISSION_REQUEST that ArduPilot
  sends; MAVSDK answers both with MISSION_ITEM_INT) are counted through MAVSDK's
  ``mavlink_direct`` plugin, so ``UploadReport.requests`` / ``rerequests`` are what the vehicle
  asked for. ``count_resends`` counts whole uploads restarted after a TIMEOUT: MAVSDK's own
  MISSION_COUNT resends are not visible.

MAVSDK's log lines go to the ``companion.mavsdk`` logger instead of stderr.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from companion.mavlink.mission_client import (
    MISSION_TYPE_MISSION,
    MissionError,
    ProtocolTimeouts,
    UploadReport,
)
from companion.mavlink.mission_items import MissionItem

if TYPE_CHECKING:
    from companion.mavlink.link import MavLink

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("companion.mavsdk")

# pymavlink connection scheme -> MAVSDK URL scheme (pymavlink's "udp:" listens, like udpin:).
_SCHEMES = {
    "udpout": "udpout",
    "udpin": "udpin",
    "udp": "udpin",
    "tcp": "tcpout",
    "tcpin": "tcpin",
}


def mavsdk_url(connect: str) -> str:
    """MAVSDK's URL for a pymavlink-style connection string.

    ``udpout:HOST:PORT`` -> ``udpout://HOST:PORT``, ``udpin:`` (and pymavlink's ``udp:``) ->
    ``udpin://``, ``tcp:`` -> ``tcpout://``, ``tcpin:`` -> ``tcpin://``; a string that already
    has ``://`` is returned as it is. ValueError for anything else (a serial port cannot be
    opened by two connections: give the MAVSDK uploader its own, ``mission.mavsdk_connect``).

    A udpin port cannot be shared by two processes or sockets: the companion's pymavlink link
    holds it, so with ``udpin:`` the MAVSDK uploader needs its own port (``mission.mavsdk_connect``,
    e.g. a second MAVLink output of the autopilot or a router); deriving it from ``link.connect``
    fails with MAVSDK's BIND_ERROR. ``udpout:`` and ``tcp:`` work as two connections to one
    endpoint when that endpoint serves several clients (MAVProxy, mavlink-router, the sim).
    """
    if "://" in connect:
        return connect
    scheme, _, rest = connect.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in _SCHEMES or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(
            f"cannot derive a MAVSDK connection URL from {connect!r}: expected "
            f"{'/'.join(_SCHEMES)}:HOST:PORT; set mission.mavsdk_connect "
            "(MAVSDK syntax, e.g. udpout://127.0.0.1:14550)"
        )
    return f"{_SCHEMES[scheme]}://{host}:{port}"


def _import_mavsdk() -> Any:
    try:
        import mavsdk
        import mavsdk.plugins.mavlink_direct
        import mavsdk.plugins.mission_raw
    except ImportError as exc:
        raise ImportError(
            "the mavsdk uploader needs MAVSDK-Python 4.x: pip install 'ccrrt[mavsdk]' "
            f"(or pip install 'mavsdk>=4'), or use --uploader pymavlink ({exc})"
        ) from exc
    return mavsdk


_LOGGING_ROUTED = False


def _route_mavsdk_logging(mavsdk: Any) -> None:
    """MAVSDK's own log lines (process-wide) to the ``companion.mavsdk`` logger."""
    global _LOGGING_ROUTED
    if _LOGGING_ROUTED:
        return
    levels = {
        mavsdk.LogLevel.DEBUG: logging.DEBUG,
        mavsdk.LogLevel.INFO: logging.INFO,
        mavsdk.LogLevel.WARN: logging.WARNING,
        mavsdk.LogLevel.ERROR: logging.ERROR,
    }

    def forward(level: Any, message: str, file: str | None, line: int) -> bool:
        mavsdk_log.log(levels.get(level, logging.INFO), "%s (%s:%d)", message, file, line)
        return True  # handled: MAVSDK prints nothing itself

    mavsdk.log_subscribe(forward)
    _LOGGING_ROUTED = True


def to_mavsdk_item(item: MissionItem, item_cls: Any) -> Any:
    """``MissionItem`` -> ``mavsdk.plugins.mission_raw.MissionItem`` (same fields, same units)."""
    return item_cls(
        seq=item.seq,
        frame=item.frame,
        command=item.command,
        current=item.current,
        autocontinue=item.autocontinue,
        param1=item.param1,
        param2=item.param2,
        param3=item.param3,
        param4=item.param4,
        x=item.x,
        y=item.y,
        z=item.z,
        mission_type=item.mission_type,
    )


def from_mavsdk_item(raw: Any) -> MissionItem:
    """``mavsdk.plugins.mission_raw.MissionItem`` -> ``MissionItem``."""
    return MissionItem(
        seq=int(raw.seq),
        frame=int(raw.frame),
        command=int(raw.command),
        param1=float(raw.param1),
        param2=float(raw.param2),
        param3=float(raw.param3),
        param4=float(raw.param4),
        x=int(raw.x),
        y=int(raw.y),
        z=float(raw.z),
        current=int(raw.current),
        autocontinue=int(raw.autocontinue),
        mission_type=int(raw.mission_type),
    )


class MavsdkMissionError(MissionError):
    """A MAVSDK mission transfer failed; ``mavsdk_result`` is the MissionRawResult (None for
    our own deadline). ``result`` (a MAV_MISSION_RESULT) stays None: MAVSDK does not pass the
    vehicle's ACK type on."""

    def __init__(self, step: str, message: str, mavsdk_result: Any = None) -> None:
        self.mavsdk_result = mavsdk_result
        name = f" [MAVSDK {mavsdk_result.name}]" if mavsdk_result is not None else ""
        super().__init__(step, message + name)


class MavsdkMissionClient:
    """Mission transfers through MAVSDK's MissionRaw over a connection of its own (``url`` in
    MAVSDK syntax, e.g. ``udpout://127.0.0.1:14550``); ``close()`` ends it. With ``link`` (the
    companion's pymavlink link to the same autopilot) every transfer holds its
    ``mission_transfer()`` and every wait ends on its ``interrupt()``."""

    def __init__(
        self,
        url: str,
        timeouts: ProtocolTimeouts | None = None,
        target_system: int | None = None,
        connect_timeout_s: float = 10.0,
        link: MavLink | None = None,
    ) -> None:
        self._link = link
        mavsdk = _import_mavsdk()
        _route_mavsdk_logging(mavsdk)
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.mission_raw import MissionItem as RawItem
        from mavsdk.plugins.mission_raw import MissionRaw, MissionRawResult

        self.url = url
        self.timeouts = timeouts or ProtocolTimeouts()
        self._raw_item = RawItem
        self._ok = MissionRawResult.SUCCESS
        self._timeout = MissionRawResult.TIMEOUT
        self._no_mission = MissionRawResult.NO_MISSION_AVAILABLE
        self._requests: list[int] | None = None  # seqs requested during an upload
        self._lock = threading.Lock()
        self._progress = threading.Condition()
        self._current = -1
        config = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.COMPANION_COMPUTER
        )
        self._own_compid = config.component_id
        self._sdk = mavsdk.Mavsdk(config)
        try:
            result = self._sdk.add_any_connection(url)
            if result != mavsdk.ConnectionResult.SUCCESS:
                hint = (
                    " (a udpin port held by the companion's link cannot be shared: give the "
                    "MAVSDK uploader a port of its own, mission.mavsdk_connect)"
                    if result == mavsdk.ConnectionResult.BIND_ERROR
                    else ""
                )
                raise MissionError("setup", f"MAVSDK could not open {url!r}: {result.name}{hint}")
            system = self._sdk.first_autopilot(connect_timeout_s)
            if system is None:
                raise MissionError(
                    "setup", f"MAVSDK saw no autopilot on {url!r} within {connect_timeout_s:g} s"
                )
            if target_system is not None and system.get_system_id() != target_system:
                raise MissionError(
                    "setup",
                    f"MAVSDK's first autopilot on {url!r} is system {system.get_system_id()}, "
                    f"not the companion's autopilot {target_system}",
                )
            self.system_id = system.get_system_id()
            self._mission = MissionRaw(system)
            self._mission.subscribe_mission_progress(self._on_progress)
            self._direct = MavlinkDirect(system)
            for name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                self._direct.subscribe_message(name, self._on_request)
        except BaseException:
            self._sdk.destroy()
            raise
        log.info("MAVSDK uploader on %s: autopilot system %d", url, self.system_id)

    def close(self) -> None:
        """End the MAVSDK connection (idempotent)."""
        self._sdk.destroy()

    # ------------------------------------------------------------- callbacks

    def _on_request(self, msg: Any, _user_data: Any) -> None:
        """MAVSDK's receive thread: an item request addressed to us, counted during an upload."""
        if msg.target_component_id not in (0, self._own_compid):
            return
        with self._lock:
            if self._requests is not None:
                self._requests.append(int(json.loads(msg.fields_json)["seq"]))

    def _on_progress(self, progress: Any, _user_data: Any) -> None:
        with self._progress:
            self._current = int(progress.current)
            self._progress.notify_all()

    # ---------------------------------------------------------------- helpers

    @staticmethod
    def _check_type(step: str, mission_type: int) -> None:
        if mission_type != MISSION_TYPE_MISSION:
            raise MissionError(
                step, f"the mavsdk uploader transfers mission_type 0 only, got {mission_type}"
            )

    def _run(self, start: Any, cancel: Any, timeout_s: float, step: str) -> tuple[Any, Any]:
        """Start an async MAVSDK call, wait for its callback up to ``timeout_s``; on expiry
        cancel it and raise. Returns (MissionRawResult, data or None)."""
        done = threading.Event()
        out: list[Any] = []

        def callback(result: Any, *rest: Any) -> None:
            out.append((result, rest[0] if len(rest) == 2 else None))
            done.set()

        start(callback)
        end = time.monotonic() + max(0.0, timeout_s)
        while not done.wait(max(0.0, min(end - time.monotonic(), 0.1))):
            interrupted = self._link is not None and self._link.interrupted
            if time.monotonic() < end and not interrupted:
                continue
            try:
                cancel()
            except Exception as exc:  # noqa: BLE001 - e.g. the transfer ended meanwhile
                log.debug("MAVSDK %s: cancel failed: %s", step, exc)
            if interrupted:
                self._link.check_interrupt()
            raise MavsdkMissionError(step, f"deadline passed after {timeout_s:.2f} s")
        return out[0]

    def _transfer(self) -> contextlib.AbstractContextManager:
        return self._link.mission_transfer() if self._link is not None else contextlib.nullcontext()

    # ------------------------------------------------------------------ upload

    def upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int = MISSION_TYPE_MISSION,
        deadline_s: float | None = None,
    ) -> UploadReport:
        """Upload ``items`` (seq 0..N-1); return once MAVSDK reports the accepting MISSION_ACK.

        A MAVSDK TIMEOUT (lost messages) starts the upload again, until the deadline; any other
        MAVSDK result raises MissionError naming it, as does the deadline."""
        self._check_type("upload", mission_type)
        for it in items:
            self._check_type("upload", it.mission_type)
        raw = [to_mavsdk_item(it, self._raw_item) for it in items]
        t0 = time.monotonic()
        deadline = t0 + (deadline_s if deadline_s is not None else self.timeouts.deadline_s)
        with self._lock:
            self._requests = []
        try:
            with self._transfer():
                restarts = self._upload_until(raw, deadline)
        finally:
            with self._lock:
                seqs, self._requests = self._requests, None
        rerequests = len(seqs) - len(set(seqs))
        return UploadReport(time.monotonic() - t0, restarts, len(seqs), rerequests, True)

    def _upload_until(self, raw: list, deadline: float) -> int:
        """MAVSDK uploads, one that timed out started again, until the deadline; returns the
        restarts."""
        restarts = 0
        while True:
            result, _ = self._run(
                lambda cb: self._mission.upload_mission_async(raw, cb),
                self._mission.cancel_mission_upload,
                deadline - time.monotonic(),
                "upload",
            )
            if result == self._ok:
                return restarts
            if result != self._timeout or time.monotonic() >= deadline:
                raise MavsdkMissionError(
                    "upload", f"failed after {restarts + 1} attempt(s)", result
                )
            restarts += 1
            log.info("MAVSDK upload timed out (lost messages); starting it again")

    # ---------------------------------------------------------------- download

    def download(
        self, mission_type: int = MISSION_TYPE_MISSION, deadline_s: float | None = None
    ) -> list[MissionItem]:
        """The vehicle's mission, item by item ([] when it has none), within ``deadline_s``."""
        self._check_type("download", mission_type)
        t_end = time.monotonic() + (
            deadline_s if deadline_s is not None else self.timeouts.deadline_s
        )
        result = None
        with self._transfer():
            for _ in range(self.timeouts.retries + 1):
                result, data = self._run(
                    self._mission.download_mission_async,
                    self._mission.cancel_mission_download,
                    t_end - time.monotonic(),
                    "download",
                )
                if result == self._ok:
                    return [from_mavsdk_item(raw) for raw in data]
                if result == self._no_mission:
                    return []  # MISSION_COUNT 0: an empty mission
                if result != self._timeout:
                    raise MavsdkMissionError("download", "failed", result)
        raise MavsdkMissionError("download", f"timed out {self.timeouts.retries + 1} times", result)

    # ------------------------------------------------------------------- clear

    def clear(self, mission_type: int = MISSION_TYPE_MISSION) -> None:
        """Clear the mission (MAVSDK on ArduPilot uploads a one-item mission, home, instead of
        sending MISSION_CLEAR_ALL; the vehicle ends up the same)."""
        self._check_type("clear", mission_type)
        with self._transfer():
            self._blocking("clear", self._mission.clear_mission_async)

    # ------------------------------------------------------------- set current

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current item; success is a MISSION_CURRENT reporting it."""
        with self._transfer():
            self._blocking(
                "set current", lambda cb: self._mission.set_current_mission_item_async(seq, cb)
            )
        with self._progress:
            if not self._progress.wait_for(lambda: self._current == seq, self.timeouts.step_s):
                raise MissionError(
                    "set current",
                    f"MAVSDK accepted seq {seq} but no MISSION_CURRENT reported it "
                    f"(current {self._current})",
                )

    def _blocking(self, step: str, start: Any) -> None:
        """An async MAVSDK call without a cancel, retried on TIMEOUT up to ``retries``."""
        result = None
        for _ in range(self.timeouts.retries + 1):
            result, _ = self._run(start, lambda: None, self.timeouts.deadline_s, step)
            if result == self._ok:
                return
            if result != self._timeout:
                raise MavsdkMissionError(step, "failed", result)
        raise MavsdkMissionError(step, f"timed out {self.timeouts.retries + 1} times", result)
