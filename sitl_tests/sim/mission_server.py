"""Server side of the MAVLink mission protocol, with each flavour's own behaviour.

Follows https://mavlink.io/en/services/mission.html (upload: MISSION_COUNT -> MISSION_REQUEST(_INT)
per seq -> MISSION_ITEM(_INT) -> MISSION_ACK; download: MISSION_REQUEST_LIST -> MISSION_COUNT ->
requests -> items -> MISSION_ACK; MISSION_CLEAR_ALL; MISSION_SET_CURRENT) and, where the two
autopilots differ, what each one does:

- ArduPilot (``../shared/notes/mavlink-facts.md``, measured on ArduCopter 4.7.0-dev SITL): seq 0
  is home and is overwritten with home on upload; items are requested with MISSION_REQUEST and
  written in place as they arrive (MISSION_COUNT n truncates a longer stored mission at once; an
  aborted upload leaves old and new items mixed); re-request every ``rerequest_s``; no progress
  for 8 s cancels with ACK 15 and "Mission upload timeout"; out-of-sequence item -> ACK 13 and
  the upload stays alive; download during upload -> ACK 14; an item with no upload -> ACK 1; a
  rejected item ends the upload and the items before it stay; frames come back in non-INT form.
  A legacy MISSION_REQUEST is answered with a float MISSION_ITEM and a one-time warning, as
  MissionItemProtocol.cpp does (the devguide's mission page now asks for MISSION_ITEM_INT).
- PX4 (``src/modules/mavlink/mavlink_mission.cpp``): the upload goes to a second buffer and
  replaces the mission only when the last item has arrived (atomic); items are requested with
  MISSION_REQUEST_INT (MISSION_REQUEST after a float MISSION_ITEM); out-of-sequence items are
  ignored; re-request every ``rerequest_s``; 5 s without a message from the partner ends the
  transfer with STATUSTEXT "Operation timeout" and no ACK.

Fence (mission_type 1) and rally points (2): stored and served like the mission, each in its
own store (the fence given with ``--fence`` to start with, ``sitl_tests.sim.fence``). Their
uploads are requested as the flavour requests mission items (ArduPilot's MissionItemProtocol
serves all three types alike) and replace the store only when complete; an item that is not a
fence item (5000-5004) or a rally point (5100) is refused with MAV_MISSION_UNSUPPORTED, and a
fence whose polygons do not close with MAV_MISSION_ERROR. An uploaded fence is enforced from
then on (``on_fence``), whatever the fence parameters say; a clear or an empty upload empties
the store.

Protocol timers run on the sim clock, as an autopilot's SITL does under speed-up.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_tests.sim import mission_items as mi
from sitl_tests.sim.faults import FaultSpec
from sitl_tests.sim.flavors import Flavor
from sitl_tests.sim.link import ClientKey
from sitl_tests.sim.vehicle import Vehicle

log = logging.getLogger("sitl.mission")

# MAV_MISSION_RESULT
ACCEPTED = 0
ERROR = 1
UNSUPPORTED_FRAME = 2
UNSUPPORTED = 3
NO_SPACE = 4
INVALID_PARAM5_X = 10
INVALID_PARAM6_Y = 11
INVALID_PARAM7 = 12
INVALID_SEQUENCE = 13
DENIED = 14
OPERATION_CANCELLED = 15

LOCATION_ALT_MAX_M = 83000.0  # ArduPilot AP_Common/Location.h: |alt| limit of a Location

ARDUPILOT_FRAMES = {0: 0, 2: 0, 3: 3, 5: 0, 6: 3, 10: 10, 11: 10}  # accepted -> reported
PX4_POSITION_FRAMES = {0, 3, 5, 6}
PX4_MISSION_FRAME_COMMANDS = frozenset(
    {
        mi.NAV_RETURN_TO_LAUNCH,
        mi.NAV_DELAY,
        mi.DO_JUMP,
        mi.DO_CHANGE_SPEED,
        mi.DO_SET_HOME,
        mi.DO_LAND_START,
        mi.DO_SET_ROI,
        mi.DO_SET_ROI_NONE,
        mi.DO_DIGICAM_CONTROL,
        mi.DO_MOUNT_CONTROL,
        mi.DO_SET_CAM_TRIGG_DIST,
        mi.CONDITION_DELAY,
        mi.CONDITION_DISTANCE,
    }
)

FENCE, RALLY = 1, 2
SIDE_COMMANDS = {FENCE: frozenset({5000, 5001, 5002, 5003, 5004}), RALLY: frozenset({5100})}

Send = Callable[[mavlink2.MAVLink_message, ClientKey | None], None]


@dataclass
class _Upload:
    key: ClientKey
    sysid: int
    compid: int
    count: int
    expected: int = 0
    buffer: list[mi.MissionItem | None] = field(default_factory=list)
    last_request_s: float = 0.0
    last_progress_s: float = 0.0
    attempts: int = 0
    use_int: bool = True
    stalled: bool = False
    mtype: int = 0  # mission type: 0 mission, 1 fence, 2 rally


@dataclass
class _Download:
    key: ClientKey
    count: int
    last_s: float


class MissionServer:
    """Holds the mission and answers the mission protocol; see the module docstring."""

    def __init__(
        self,
        flavor: Flavor,
        vehicle: Vehicle,
        send: Send,
        rerequest_s: float,
        max_items: int,
        faults: FaultSpec,
    ) -> None:
        self.flavor = flavor
        self.vehicle = vehicle
        self.send = send
        self.rerequest_s = rerequest_s
        self.max_items = max_items
        self.faults = faults
        # The FENCE (mission type 1) and RALLY (2) missions, and what applies an uploaded fence.
        self.side: dict[int, list[mi.MissionItem]] = {FENCE: [], RALLY: []}
        self.on_fence: Callable[[list[mi.MissionItem]], None] | None = None
        self._reject_pending = faults.reject_upload
        self._stall_pending = faults.stall_upload
        self._uploads_started = 0
        self.items: list[mi.MissionItem] = [self.home_item()] if flavor.home_at_seq0 else []
        self.upload: _Upload | None = None
        self.download: _Download | None = None
        self.last_upload_count = 0
        self.rerequests = 0
        self.t_s = 0.0
        self._warned: set[str] = set()  # ArduPilot's once-only deprecation warnings

    def home_item(self) -> mi.MissionItem:
        lat, lon, alt = self.vehicle.home_lla
        return mi.MissionItem(
            0, 0, mi.NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt
        )

    # ---- helpers ----------------------------------------------------------------------------
    def _ack(self, key: ClientKey, sysid: int, compid: int, result: int, mtype: int = 0) -> None:
        self.send(mavlink2.MAVLink_mission_ack_message(sysid, compid, result, mtype), key)
        log.info("MISSION_ACK %d to %s", result, key)

    def _text(self, text: str, severity: int = 6) -> None:
        self.vehicle.events.append(("text", severity, text))

    def _warn_once(self, text: str) -> None:
        """ArduPilot (MissionItemProtocol.cpp) warns once about the deprecated float messages."""
        if text not in self._warned:
            self._warned.add(text)
            self._text(text, 4)

    def _request(self, up: _Upload, retry: bool) -> None:
        seq, t = up.expected, up.mtype
        if up.use_int:
            msg = mavlink2.MAVLink_mission_request_int_message(up.sysid, up.compid, seq, t)
        else:
            msg = mavlink2.MAVLink_mission_request_message(up.sysid, up.compid, seq, t)
        up.last_request_s = self.t_s
        log.debug("mission upload: request seq %d", up.expected)
        if retry:
            up.attempts += 1
            self.rerequests += 1
            log.info("mission upload: re-request seq %d (attempt %d)", up.expected, up.attempts)
        else:
            up.attempts = 0
        self.send(msg, up.key)

    # ---- dispatch ---------------------------------------------------------------------------
    def handle(self, key: ClientKey, msg: mavlink2.MAVLink_message, t_s: float) -> bool:
        """Handle a mission-protocol message; False if ``msg`` is not one."""
        self.t_s = t_s
        kind = msg.get_type()
        handler = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
        }.get(kind)
        if handler is None:
            return False
        handler(key, msg)
        return True

    def tick(self, t_s: float) -> None:
        """Timers: re-requests and the flavour's transfer timeout (sim seconds)."""
        self.t_s = t_s
        up = self.upload
        if up is not None:
            if t_s - up.last_progress_s >= self.flavor.upload_timeout_s:
                log.info("mission upload: timeout at seq %d/%d", up.expected, up.count)
                if self.flavor.timeout_ack:
                    self._ack(up.key, up.sysid, up.compid, OPERATION_CANCELLED, up.mtype)
                self._text(self.flavor.timeout_text, 2)
                self.upload = None
            elif not up.stalled and t_s - up.last_request_s >= self.rerequest_s:
                self._request(up, retry=True)
        if self.download is not None and t_s - self.download.last_s > 5.0:
            self.download = None

    # ---- upload -----------------------------------------------------------------------------
    def _on_count(self, key: ClientKey, msg) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = getattr(msg, "mission_type", 0)
        if mtype != 0:
            self._side_count(key, sysid, compid, mtype, msg.count)
            return
        up = self.upload
        if up is not None:
            same = up.key == key and up.sysid == sysid and up.compid == compid
            if self.flavor.atomic_upload:  # PX4: a resent COUNT is fine before the first item
                if same and up.expected == 0:
                    up.last_progress_s = self.t_s
                    self._request(up, retry=False)
                else:
                    if same:
                        self._text("WPM: REJ. CMD: Busy", 2)
                    self._ack(key, sysid, compid, ERROR)
                return
            if not same:
                self._ack(key, sysid, compid, DENIED)
                return
            log.info("mission upload: new MISSION_COUNT from the same sender restarts it")
        if self._reject_pending:
            self._reject_pending = False
            log.info("fault: rejecting this upload once with MAV_MISSION_ERROR")
            self.upload = None
            self._ack(key, sysid, compid, ERROR)
            return
        if msg.count > self.max_items:
            self.upload = None
            if self.flavor.name == "ardupilot":
                self._text(f"Only {self.max_items} items are supported", 3)
            self._ack(key, sysid, compid, NO_SPACE)
            return
        if msg.count == 0:
            self.upload = None
            self.items = []  # ArduCopter too: a download right after gives MISSION_COUNT 0
            self.vehicle.on_cleared()
            self._ack(key, sysid, compid, ACCEPTED)
            if self.flavor.name == "ardupilot":
                self._text("Flight plan received")
            return
        if not self.flavor.atomic_upload and msg.count < len(self.items):
            self.items = self.items[: msg.count]
            self.vehicle.on_truncated(msg.count)
        self.upload = _Upload(
            key=key,
            sysid=sysid,
            compid=compid,
            count=msg.count,
            buffer=[None] * msg.count if self.flavor.atomic_upload else [],
            last_progress_s=self.t_s,
            use_int=self.flavor.request_int,
        )
        self._uploads_started += 1
        log.info("mission upload: MISSION_COUNT %d from %s", msg.count, key)
        self._request(self.upload, retry=False)

    def _side_count(self, key: ClientKey, sysid: int, compid: int, mtype: int, count: int) -> None:
        """MISSION_COUNT of a fence or rally upload (module docstring)."""
        if mtype not in self.side or (self.upload is not None and self.upload.key != key):
            self._ack(key, sysid, compid, UNSUPPORTED if mtype not in self.side else DENIED, mtype)
            return
        if count == 0:
            self._store_side(mtype, [])
            self._ack(key, sysid, compid, ACCEPTED, mtype)
            return
        self.upload = _Upload(key, sysid, compid, count, buffer=[None] * count,
                              last_progress_s=self.t_s, use_int=self.flavor.request_int,
                              mtype=mtype)  # fmt: skip
        log.info("%s upload: MISSION_COUNT %d", "fence" if mtype == FENCE else "rally", count)
        self._request(self.upload, retry=False)

    def _side_item(self, key: ClientKey, msg, up: _Upload) -> None:
        """An item of a fence or rally upload: kept aside until the last one arrives."""
        if key != up.key or msg.seq != up.expected or getattr(msg, "mission_type", 0) != up.mtype:
            return  # re-requested on the timer
        item = mi.item_from_message(msg)
        if item.command not in SIDE_COMMANDS[up.mtype]:
            self.upload = None
            self._ack(key, up.sysid, up.compid, UNSUPPORTED, up.mtype)
            return
        up.buffer[msg.seq] = item
        up.expected += 1
        up.last_progress_s = self.t_s
        if up.expected < up.count:
            self._request(up, retry=False)
            return
        self.upload = None
        try:
            self._store_side(up.mtype, [it for it in up.buffer if it is not None])
        except ValueError as exc:
            log.info("fence upload refused: %s", exc)
            self._ack(key, up.sysid, up.compid, ERROR, up.mtype)
            return
        self._ack(key, up.sysid, up.compid, ACCEPTED, up.mtype)

    def _store_side(self, mtype: int, items: list[mi.MissionItem]) -> None:
        """Replace the fence or rally store; a fence is handed to ``on_fence`` (which raises
        ValueError for one it cannot enforce, and then nothing is replaced)."""
        items = [replace(it, mission_type=mtype) for it in items]
        if mtype == FENCE and self.on_fence is not None:
            self.on_fence(items)
        self.side[mtype] = items

    def _validate(self, item: mi.MissionItem, use_int: bool) -> int:
        if item.command not in mi.MISSION_COMMANDS:
            return UNSUPPORTED
        if self.flavor.name == "ardupilot":
            if item.frame not in ARDUPILOT_FRAMES:
                return UNSUPPORTED_FRAME
        elif item.frame in PX4_POSITION_FRAMES:
            if item.frame in (5, 6) and not use_int:
                return UNSUPPORTED_FRAME
            if item.command in PX4_MISSION_FRAME_COMMANDS - {mi.DO_SET_ROI}:
                return UNSUPPORTED
        elif item.frame == mi.FRAME_MISSION:
            if item.command not in PX4_MISSION_FRAME_COMMANDS:
                return UNSUPPORTED
        else:
            return UNSUPPORTED_FRAME
        if item.command in mi.POSITION_COMMANDS and item.frame != mi.FRAME_MISSION:
            if not -90.0 <= item.lat_deg <= 90.0:
                return INVALID_PARAM5_X
            if not -180.0 <= item.lon_deg <= 180.0:
                return INVALID_PARAM6_Y
            if not abs(item.z) < LOCATION_ALT_MAX_M:
                return INVALID_PARAM7
        return ACCEPTED

    def _on_item(self, key: ClientKey, msg) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        up = self.upload
        if up is not None and up.mtype != 0:
            self._side_item(key, msg, up)
            return
        if up is None:
            if self.flavor.atomic_upload and msg.seq == self.last_upload_count - 1:
                self._ack(key, sysid, compid, ACCEPTED)  # PX4: last item again, ACK was lost
                return
            if self.flavor.atomic_upload:
                self._text("IGN MISSION_ITEM: No transfer", 2)
            self._ack(key, sysid, compid, ERROR)
            return
        if key != up.key or sysid != up.sysid or compid != up.compid:
            log.info("mission item from %s refused: upload belongs to %s", key, up.key)
            if self.flavor.name == "ardupilot":  # MissionItemProtocol.cpp: seq, then sender
                result = INVALID_SEQUENCE if msg.seq != up.expected else DENIED
                self._ack(key, sysid, compid, result)
            else:
                self._text("REJ. MIS ITEM: partner id mismatch", 2)
            return
        if up.stalled:
            return
        if self.flavor.atomic_upload:  # PX4 refreshes its timeout on any item from the partner
            up.last_progress_s = self.t_s
        log.debug("mission upload: got item %d", msg.seq)
        if msg.get_type() == "MISSION_ITEM":
            if self.flavor.name == "px4":
                up.use_int = False
            else:
                self._warn_once("got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        if msg.seq != up.expected:
            log.info("mission upload: item seq %d out of sequence (want %d)", msg.seq, up.expected)
            if self.flavor.out_of_sequence_ack:
                self._ack(key, sysid, compid, INVALID_SEQUENCE)
            return
        item = mi.item_from_message(msg)
        result = self._validate(item, msg.get_type() == "MISSION_ITEM_INT")
        if result != ACCEPTED:
            log.info("mission upload: item %d rejected with %d", msg.seq, result)
            self.upload = None
            self._ack(key, sysid, compid, result)
            return
        up.last_progress_s = self.t_s
        if self.flavor.atomic_upload:
            up.buffer[msg.seq] = item
        else:
            self._write_in_place(item)
        up.expected += 1
        if up.expected == up.count:
            self._finish_upload(up)
            return
        cut = self.faults.cut_upload
        if cut is not None and cut[0] == self._uploads_started and up.expected == up.count // 2:
            self.faults.outages_s.append((self.t_s, cut[1]))
            log.info(
                "fault: link cut for %.1f s at item %d/%d of upload %d",
                cut[1],
                up.expected,
                up.count,
                self._uploads_started,
            )
        if self._stall_pending and up.expected >= up.count // 2:
            self._stall_pending = False
            up.stalled = True
            log.info("fault: upload stalls at seq %d/%d", up.expected, up.count)
            return
        self._request(up, retry=False)

    def _write_in_place(self, item: mi.MissionItem) -> None:
        """ArduPilot: write item ``seq`` into the stored mission now (seq 0 stays home)."""
        if item.seq == 0:
            item = self.home_item()
        if item.seq < len(self.items):
            self.items[item.seq] = item
        else:
            self.items.append(item.with_seq(len(self.items)))
        self.vehicle.on_item_written(item.seq)

    def _finish_upload(self, up: _Upload) -> None:
        self.upload = None
        self.last_upload_count = up.count
        if self.flavor.atomic_upload:
            self.items = [it for it in up.buffer if it is not None]
            hint = next((it.seq for it in self.items if it.current), -1)
            self.vehicle.on_replaced(hint)
        self._ack(up.key, up.sysid, up.compid, ACCEPTED)
        log.info("mission upload: %d items accepted", up.count)
        if self.flavor.name == "ardupilot":
            self._text("Flight plan received")

    # ---- download ---------------------------------------------------------------------------
    def _on_request_list(self, key: ClientKey, msg) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = getattr(msg, "mission_type", 0)
        if mtype != 0:
            count = len(self.side.get(mtype, []))
            self.send(mavlink2.MAVLink_mission_count_message(sysid, compid, count, mtype), key)
            return
        if self.upload is not None:
            if self.flavor.name == "ardupilot":
                self._ack(key, sysid, compid, DENIED)
            else:
                self._text("Mission download request ignored, already active")
            return
        count = len(self.items)
        self.download = _Download(key, count, self.t_s) if count else None
        self.send(mavlink2.MAVLink_mission_count_message(sysid, compid, count, 0), key)

    def _on_request(self, key: ClientKey, msg) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        side = self.side.get(getattr(msg, "mission_type", 0), [])
        if 0 <= msg.seq < len(side):
            f = side[msg.seq]
            self.send(mavlink2.MAVLink_mission_item_int_message(
                sysid, compid, f.seq, f.frame, f.command, 0, 1, f.param1, f.param2, f.param3,
                f.param4, f.x, f.y, f.z, f.mission_type), key)  # fmt: skip
            return
        if getattr(msg, "mission_type", 0) != 0:
            self._ack(key, sysid, compid, ERROR, msg.mission_type)
            return
        if self.download is None and self.flavor.atomic_upload:
            return  # PX4 ignores requests with no transfer (mavlink_mission.cpp)
        if not 0 <= msg.seq < len(self.items):
            self._ack(key, sysid, compid, ERROR)
            return
        if self.download is not None:
            self.download.last_s = self.t_s
        item = self._as_stored(self.items[msg.seq])
        as_int = msg.get_type() == "MISSION_REQUEST_INT"
        if not as_int and self.flavor.name == "ardupilot":
            self._warn_once("got MISSION_REQUEST; use MISSION_REQUEST_INT!")
        frame = self._reported_frame(item, as_int)
        current = 1 if msg.seq == self.vehicle.current_seq else 0
        if as_int:
            out = mavlink2.MAVLink_mission_item_int_message(
                sysid,
                compid,
                item.seq,
                frame,
                item.command,
                current,
                item.autocontinue,
                item.param1,
                item.param2,
                item.param3,
                item.param4,
                item.x,
                item.y,
                item.z,
                0,
            )
        else:
            out = mavlink2.MAVLink_mission_item_message(
                sysid,
                compid,
                item.seq,
                frame,
                item.command,
                current,
                item.autocontinue,
                item.param1,
                item.param2,
                item.param3,
                item.param4,
                item.x * 1e-7,
                item.y * 1e-7,
                item.z,
                0,
            )
        self.send(out, key)

    def _as_stored(self, item: mi.MissionItem) -> mi.MissionItem:
        """What a download gives back: the fields the autopilot keeps (measured on the real
        ones, ../shared/*/README.md and sitl_tests/test_real_autopilots.py). ArduCopter: seq 0
        is its own home; NAV_WAYPOINT keeps no acceptance / pass radius (param2, param3 0);
        NAV_LAND's param4 comes back 1; NAV_LOITER_TIME keeps param3's sign only and no param2.
        PX4: NAV_LOITER_TIME's NaN param4 comes back 0."""
        if self.flavor.name == "ardupilot":
            if item.seq == 0:
                lat, lon, alt = self.vehicle.home_lla
                return replace(item, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt)
            if item.command == mi.NAV_WAYPOINT:
                return replace(item, param2=0.0, param3=0.0)
            if item.command == mi.NAV_LAND:
                return replace(item, param4=1.0)
            if item.command == mi.NAV_LOITER_TIME:
                return replace(item, param2=0.0, param3=-1.0 if item.param3 < 0 else 1.0)
        elif item.command == mi.NAV_LOITER_TIME and math.isnan(item.param4):
            return replace(item, param4=0.0)
        return item

    def _reported_frame(self, item: mi.MissionItem, as_int: bool) -> int:
        if self.flavor.report_non_int_frames:
            if item.command not in mi.POSITION_COMMANDS:
                # AP_Mission keeps no frame for a command without a location: GLOBAL (0)
                # whatever was sent (measured: RTL sent in 6, DO_CHANGE_SPEED in 2, both 0).
                return mi.FRAME_GLOBAL
            return ARDUPILOT_FRAMES.get(item.frame, item.frame)
        if item.frame == mi.FRAME_MISSION:
            return item.frame
        relative = item.frame in mi.RELATIVE_FRAMES
        if as_int:
            return mi.FRAME_GLOBAL_RELATIVE_ALT_INT if relative else mi.FRAME_GLOBAL_INT
        return mi.FRAME_GLOBAL_RELATIVE_ALT if relative else mi.FRAME_GLOBAL

    def _on_ack(self, key: ClientKey, msg) -> None:
        """Ends a download. MISSION_ACK OPERATION_CANCELLED from the uploader cancels an upload on
        PX4 (mavlink_mission.cpp, handle_mission_ack in GETLIST); ArduPilot does not support
        explicit cancellation (devguide mission page, "ArduPilot") and times out instead."""
        if self.download is not None and self.download.key == key:
            self.download = None
        up = self.upload
        if (
            up is not None
            and self.flavor.atomic_upload
            and up.key == key
            and msg.type == OPERATION_CANCELLED
        ):
            log.info("mission upload: cancelled by the client at seq %d", up.expected)
            self.upload = None

    # ---- clear / set current ----------------------------------------------------------------
    def _on_clear(self, key: ClientKey, msg) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        mtype = getattr(msg, "mission_type", 0)
        if self.upload is not None:
            if self.flavor.name == "ardupilot":
                self._ack(key, sysid, compid, DENIED, mtype)
            else:
                self._text("WPM: IGN CLEAR CMD: Busy", 2)
            return
        for t in self.side if mtype == 255 else [mtype] if mtype in self.side else []:
            self._store_side(t, [])
        if mtype in (0, 255):
            v = self.vehicle
            running = v.mode == "AUTO" and v.armed and v.mission_started and not v.mission_complete
            if self.flavor.name == "ardupilot" and running:
                # devguide mission page, "ArduPilot": a mission cannot be cleared while it runs
                self._ack(key, sysid, compid, ERROR, mtype)
                return
            self.items = []  # ArduCopter too (measured): home is not kept at seq 0
            self.vehicle.on_cleared()
        self._ack(key, sysid, compid, ACCEPTED, mtype)

    def _on_set_current(self, key: ClientKey, msg) -> None:
        if self.upload is not None and self.flavor.name == "px4":
            self._text("WPM: IGN WP CURR CMD: Busy", 2)
            return
        if not self.vehicle.set_current(msg.seq):
            if self.flavor.name == "px4":
                self._text("WPM: WP CURR CMD: Not in list", 2)
            # ArduPilot: an invalid seq gets no reply at all (mavlink-facts.md)

    def set_current_command(self, seq: int, reset: bool) -> bool:
        """MAV_CMD_DO_SET_MISSION_CURRENT: True if accepted (ArduPilot/PX4 reply DENIED else)."""
        if self.upload is not None and self.flavor.name == "px4":
            return False
        return self.vehicle.set_current(seq, reset=reset)
