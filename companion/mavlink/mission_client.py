"""Client side of the MAVLink mission protocol (upload, download, clear, set current).

Follows the MAVLink developer guide's mission protocol page (shared/notes/mavlink-facts.md):
upload MISSION_COUNT -> the vehicle requests each seq (MISSION_REQUEST_INT, or the legacy
MISSION_REQUEST that ArduPilot still sends; both are answered with MISSION_ITEM_INT) ->
MISSION_ACK; download MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per seq ->
items -> MISSION_ACK. Timeouts: 1.5 s by default, 0.25 s per item, 5 retries; errors arrive only
as MISSION_ACK.type and end the transfer, except MAV_MISSION_INVALID_SEQUENCE, after which
ArduPilot keeps the upload alive and re-requests. Every failure raises ``MissionError`` naming
the MAV_MISSION_RESULT (or the timeout) and the step.

Setting the current item: MAV_CMD_DO_SET_MISSION_CURRENT (ArduCopter acknowledges it), falling
back to MISSION_SET_CURRENT when it is unsupported (PX4 1.15); success is an accepting
COMMAND_ACK, or the MISSION_CURRENT broadcast with the requested seq.

Every transfer holds the link's ``mission_transfer()``: the loop's uploads and the background
reads of the fence and the rally points never overlap (PX4 keeps one transfer at a time for all
mission types). ``MissionUploader`` is what the loop needs of a mission client; this one and
``mavsdk_uploader.MavsdkMissionClient`` are both one.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from companion.mavlink.link import MavLink, mavlink
from companion.mavlink.mission_items import MissionItem

log = logging.getLogger(__name__)

MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION


def result_name(code: int) -> str:
    """MAV_MISSION_RESULT name for a MISSION_ACK type, e.g. 'MAV_MISSION_NO_SPACE'."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({code})"


class MissionError(RuntimeError):
    """A mission transfer failed: ``result`` is the MAV_MISSION_RESULT (None for a timeout)."""

    def __init__(self, step: str, message: str, result: int | None = None) -> None:
        self.step = step
        self.result = result
        name = f" [{result_name(result)}]" if result is not None else ""
        super().__init__(f"mission {step}: {message}{name}")


@dataclass(frozen=True)
class ProtocolTimeouts:
    """Wall-clock seconds: per step, per item, retries and the whole transfer's deadline."""

    step_s: float = 1.5
    item_s: float = 0.25
    retries: int = 5
    deadline_s: float = 20.0


@dataclass(frozen=True)
class UploadReport:
    """What an upload took: wall seconds, MISSION_COUNT resends, item requests seen."""

    duration_s: float
    count_resends: int
    requests: int
    rerequests: int
    ack_seen: bool


class MissionUploader(Protocol):
    """A mission client as the loop uses it (``MissionClient``, ``MavsdkMissionClient``):
    each call raises ``MissionError`` naming the step and the reason."""

    def upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int = MISSION_TYPE_MISSION,
        deadline_s: float | None = None,
    ) -> UploadReport:
        """Upload ``items``; return once the vehicle accepted them (see UploadReport)."""

    def download(
        self, mission_type: int = MISSION_TYPE_MISSION, deadline_s: float | None = None
    ) -> list[MissionItem]:
        """The vehicle's mission of ``mission_type``, within ``deadline_s`` (s)."""

    def clear(self, mission_type: int = MISSION_TYPE_MISSION) -> None:
        """Clear the vehicle's mission of ``mission_type``."""

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current mission item."""

    def close(self) -> None:
        """Release what the client holds (its own connection, if any)."""


class MissionClient:
    """Mission transfers with the link's autopilot (``link.autopilot`` must be known)."""

    def __init__(self, link: MavLink, timeouts: ProtocolTimeouts | None = None) -> None:
        self.link = link
        self.timeouts = timeouts or ProtocolTimeouts()

    def close(self) -> None:
        """Nothing to release: the link is its owner's."""

    def _now(self) -> float:
        return self.link.timebase.monotonic()

    def _target(self) -> tuple[int, int]:
        ap = self.link.autopilot
        if ap is None:
            raise MissionError("setup", "no autopilot on the link yet")
        return ap.sysid, ap.compid

    def _from_target(self, msg: Any) -> bool:
        sysid, compid = self._target()
        return msg.get_srcSystem() == sysid and msg.get_srcComponent() == compid

    def _for_us(self, msg: Any) -> bool:
        tsys = getattr(msg, "target_system", 0)
        tcomp = getattr(msg, "target_component", 0)
        return (
            self._from_target(msg)
            and tsys in (0, self.link.sysid)
            and tcomp in (0, self.link.compid)
        )

    # ------------------------------------------------------------------ upload

    def upload(
        self,
        items: Sequence[MissionItem],
        mission_type: int = MISSION_TYPE_MISSION,
        deadline_s: float | None = None,
    ) -> UploadReport:
        """Upload ``items`` (seq 0..N-1); return when the vehicle ACKs with MAV_MISSION_ACCEPTED.

        Raises MissionError on an error ACK, on silence past the retries, or past the deadline.
        When the final ACK is lost after every item was requested, returns with ack_seen=False:
        the caller must verify by download (the companion always does).
        """
        with self.link.mission_transfer():
            return self._upload(items, mission_type, deadline_s)

    def _upload(
        self, items: Sequence[MissionItem], mission_type: int, deadline_s: float | None
    ) -> UploadReport:
        sysid, compid = self._target()
        mav = self.link.mav
        to = self.timeouts
        t0 = self._now()
        deadline = t0 + (deadline_s if deadline_s is not None else to.deadline_s)
        count = len(items)
        types = {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}
        with self.link.queue(types, self._for_us) as replies:
            send_count = mav.mission_count_encode(sysid, compid, count, mission_type)
            self.link.send(send_count)
            resends = requests = rerequests = 0
            sent: set[int] = set()
            last_seq = -1
            silent_tries = 0
            probed_after_all = False
            while True:
                now = self._now()
                if now >= deadline:
                    self._cancel(mission_type)
                    raise MissionError(
                        "upload",
                        f"deadline passed after {now - t0:.2f} s "
                        f"({len(sent)}/{count} items requested)",
                    )
                msg = replies.get(min(to.step_s, deadline - now))
                if msg is None:
                    silent_tries += 1
                    if silent_tries > to.retries:
                        if len(sent) == count:
                            # Every item was requested and no ACK came: the ACK was lost, or
                            # the last item was. The caller verifies by download.
                            return UploadReport(
                                self._now() - t0, resends, requests, rerequests, False
                            )
                        self._cancel(mission_type)
                        raise MissionError(
                            "upload",
                            f"vehicle silent after {to.retries} "
                            f"retries ({len(sent)}/{count} items requested)",
                        )
                    if last_seq < 0:
                        self.link.send(send_count)  # MISSION_COUNT lost: send it again
                        resends += 1
                    else:
                        # The item (or the vehicle's next request) was lost: resend the item.
                        self.link.send(items[last_seq].encode(mav, sysid, compid))
                        probed_after_all = len(sent) == count
                    continue
                if getattr(msg, "mission_type", mission_type) != mission_type:
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                        return UploadReport(self._now() - t0, resends, requests, rerequests, True)
                    if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                        continue  # ArduPilot keeps the upload alive and re-requests
                    if probed_after_all and msg.type == mavlink.MAV_MISSION_ERROR:
                        # Our resent last item reached a vehicle that had already finished
                        # (ArduPilot answers an item with no upload running with ERROR).
                        return UploadReport(self._now() - t0, resends, requests, rerequests, False)
                    raise MissionError(
                        "upload",
                        f"rejected by the vehicle after {len(sent)}/{count} items",
                        result=int(msg.type),
                    )
                seq = int(msg.seq)
                silent_tries = 0
                if not 0 <= seq < count:
                    raise MissionError("upload", f"vehicle requested seq {seq} of {count}")
                requests += 1
                if seq in sent:
                    rerequests += 1
                sent.add(seq)
                last_seq = seq
                self.link.send(items[seq].encode(mav, sysid, compid))

    def _cancel(self, mission_type: int) -> None:
        """Tell the vehicle we gave up (MISSION_ACK OPERATION_CANCELLED), so it does not stay
        busy with the transfer: PX4 refuses a new MISSION_COUNT until its own timeout otherwise."""
        sysid, compid = self._target()
        self.link.send(
            self.link.mav.mission_ack_encode(
                sysid, compid, mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type
            )
        )

    # ---------------------------------------------------------------- download

    def download(
        self, mission_type: int = MISSION_TYPE_MISSION, deadline_s: float | None = None
    ) -> list[MissionItem]:
        """The vehicle's mission, item by item, within ``deadline_s`` (timebase s; default
        the timeouts' deadline)."""
        with self.link.mission_transfer():
            return self._download(mission_type, deadline_s)

    def _download(self, mission_type: int, deadline_s: float | None) -> list[MissionItem]:
        sysid, compid = self._target()
        mav = self.link.mav
        to = self.timeouts
        t0 = self._now()
        end = t0 + (deadline_s if deadline_s is not None else to.deadline_s)
        with self.link.queue({"MISSION_COUNT", "MISSION_ACK"}, self._for_us) as replies:
            count = None
            for _ in range(to.retries + 1):
                left = end - self._now()
                if left <= 0.0:
                    break
                self.link.send(mav.mission_request_list_encode(sysid, compid, mission_type))
                msg = replies.get(min(to.step_s, left))
                if msg is None:
                    continue
                if msg.get_type() == "MISSION_ACK":
                    raise MissionError("download", "refused by the vehicle", result=int(msg.type))
                count = int(msg.count)
                break
            if count is None:
                raise MissionError(
                    "download",
                    f"no MISSION_COUNT in {self._now() - t0:.1f} s (up to {to.retries} retries)",
                )
        items: list[MissionItem] = []
        with self.link.queue(
            {"MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"}, self._for_us
        ) as replies:
            for seq in range(count):
                item = None
                for _ in range(to.retries + 1):
                    self.link.send(mav.mission_request_int_encode(sysid, compid, seq, mission_type))
                    end = self._now() + to.item_s
                    while item is None and self._now() < end:
                        msg = replies.get(end - self._now())
                        if msg is None:
                            break
                        if msg.get_type() == "MISSION_ACK":
                            raise MissionError(
                                "download",
                                f"ended by the vehicle at seq {seq}",
                                result=int(msg.type),
                            )
                        if int(msg.seq) == seq:
                            item = MissionItem.from_message(msg)
                    if item is not None:
                        break
                if item is None:
                    raise MissionError(
                        "download", f"item {seq}/{count} did not arrive after {to.retries} retries"
                    )
                items.append(item)
                if self._now() > end:
                    raise MissionError("download", f"deadline passed at item {seq}/{count}")
        self.link.send(
            mav.mission_ack_encode(sysid, compid, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        )
        return items

    # ------------------------------------------------------------------- clear

    def clear(self, mission_type: int = MISSION_TYPE_MISSION) -> None:
        """MISSION_CLEAR_ALL, waiting for an accepting MISSION_ACK."""
        sysid, compid = self._target()
        with (
            self.link.mission_transfer(),
            self.link.queue({"MISSION_ACK"}, self._for_us) as replies,
        ):
            for _ in range(self.timeouts.retries + 1):
                self.link.send(self.link.mav.mission_clear_all_encode(sysid, compid, mission_type))
                msg = replies.get(self.timeouts.step_s)
                if msg is None:
                    continue
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise MissionError("clear", "refused", result=int(msg.type))
                return
        raise MissionError("clear", f"no MISSION_ACK after {self.timeouts.retries} retries")

    # ------------------------------------------------------------- set current

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current item; success is a MISSION_CURRENT reporting it."""
        sysid, compid = self._target()
        cmd = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        use_command = True
        with (
            self.link.mission_transfer(),  # PX4 refuses it during a transfer ("Busy")
            self.link.queue({"MISSION_CURRENT", "COMMAND_ACK"}, self._from_target) as replies,
        ):
            for attempt in range(self.timeouts.retries + 1):
                if use_command:
                    self.link.command_long(cmd, float(seq), confirmation=min(attempt, 255))
                else:
                    self.link.send(self.link.mav.mission_set_current_encode(sysid, compid, seq))
                end = self._now() + self.timeouts.step_s
                while self._now() < end:
                    msg = replies.get(end - self._now())
                    if msg is None:
                        break
                    if msg.get_type() == "MISSION_CURRENT":
                        if int(msg.seq) == seq:
                            return
                    elif msg.command == cmd:
                        if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                            return  # ArduCopter: accepted; MISSION_CURRENT may show the nav seq
                        if msg.result == mavlink.MAV_RESULT_UNSUPPORTED:
                            use_command = False  # PX4 1.15: MISSION_SET_CURRENT instead
                            break
                        raise MissionError(
                            "set current", f"seq {seq} refused with MAV_RESULT {msg.result}"
                        )
        raise MissionError(
            "set current",
            f"no MISSION_CURRENT with seq {seq} after {self.timeouts.retries} retries",
        )
