"""Is the mission the vehicle holds the one that was uploaded, in what the vehicle will fly?

A download never equals the upload field by field: autopilots store only some parameters of each
command and report frames in their own form. The comparison is of command, seq, position
(lat/lon degE7 exactly) and altitude, and of the parameters the autopilot keeps for each
command, to float32 precision (the wire format). Frames are equal up to the INT form
(GLOBAL_RELATIVE_ALT_INT 6 = GLOBAL_RELATIVE_ALT 3, GLOBAL_INT 5 = GLOBAL 0), and for items
without a position MAV_FRAME_MISSION (2) equals GLOBAL (0).

The tolerated differences, one table per flavor, as measured on the real autopilots
(``../shared/ardupilot``, ``../shared/px4``; pinned by ``sitl_tests/test_real_autopilots.py``):

ArduCopter 4.7 (parameters it keeps; the others come back changed or zero):

====================  ===================  =============================================
command               compared params      what comes back otherwise
====================  ===================  =============================================
seq 0 (home)          none, no position    the vehicle's own home (0, 0, 0 before it has one)
NAV_WAYPOINT          param1 (hold s)      param2 (acceptance radius) 0, param3 0
NAV_TAKEOFF           none                 frame 3 for 6
NAV_LAND              none                 param4 1.0
NAV_LOITER_TIME       param1 (s)           param2 0, param3 only its sign (0 -> 1)
NAV_LOITER_UNLIM      none
NAV_RETURN_TO_LAUNCH  none                 frame 0 for 2 (0 for any frame)
DO_CHANGE_SPEED       param1-3             frame 0 for 2
NAV_DELAY             param1-4             frame 0 for 2
other commands        param1-4
====================  ===================  =============================================

PX4 1.15: every field comes back as sent (frames included); all parameters are compared.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from companion.mavlink.mission_items import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL,
    FRAME_GLOBAL_INT,
    FRAME_MISSION,
    FRAME_REL_ALT,
    FRAME_REL_ALT_INT,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
)

ALL_PARAMS = (1, 2, 3, 4)
ARDUPILOT_KEPT_PARAMS = {
    NAV_WAYPOINT: (1,),
    NAV_TAKEOFF: (),
    NAV_LAND: (),
    NAV_LOITER_TIME: (1,),
    NAV_LOITER_UNLIM: (),
    NAV_RTL: (),
    DO_CHANGE_SPEED: (1, 2, 3),
    NAV_DELAY: (1, 2, 3, 4),
}
_INT_FORM = {FRAME_REL_ALT: FRAME_REL_ALT_INT, FRAME_GLOBAL: FRAME_GLOBAL_INT}


def _frame(item: MissionItem) -> int:
    """The frame in its INT form; items without a position: MISSION (2) and GLOBAL (0) alike."""
    frame = _INT_FORM.get(item.frame, item.frame)
    if item.x == 0 and item.y == 0 and frame in (FRAME_MISSION, FRAME_GLOBAL_INT):
        return FRAME_MISSION
    return frame


def _same(a: float, b: float) -> bool:
    x, y = np.float32(a), np.float32(b)
    return bool(np.isclose(x, y, rtol=1e-6, atol=1e-4, equal_nan=True))


def item_differences(sent: MissionItem, got: MissionItem, flavor: str) -> list[str]:
    """The fields of ``got`` that differ from ``sent`` in what the vehicle will fly."""
    out = []
    if sent.seq != got.seq or sent.command != got.command:
        return [f"seq/command {got.seq}/{got.command} != {sent.seq}/{sent.command}"]
    if flavor == "ardupilot" and sent.seq == 0:
        return []  # home: the vehicle keeps its own
    if _frame(sent) != _frame(got):
        out.append(f"frame {got.frame} != {sent.frame}")
    if sent.x != got.x or sent.y != got.y:
        out.append(f"position {got.x},{got.y} != {sent.x},{sent.y}")
    if not _same(sent.z, got.z):
        out.append(f"altitude {got.z} != {sent.z}")
    kept = (
        ARDUPILOT_KEPT_PARAMS.get(sent.command, ALL_PARAMS) if flavor == "ardupilot" else ALL_PARAMS
    )
    for k in kept:
        a, b = getattr(sent, f"param{k}"), getattr(got, f"param{k}")
        if not _same(a, b):
            out.append(f"param{k} {b} != {a}")
    return out


def mission_differences(
    sent: Sequence[MissionItem], got: Sequence[MissionItem], flavor: str
) -> list[str]:
    """Every difference, as "item N: field got != sent"; empty when the missions match."""
    if len(sent) != len(got):
        return [f"{len(got)} items on the vehicle, {len(sent)} uploaded"]
    out = []
    for a, b in zip(sent, got, strict=True):
        out += [f"item {a.seq}: {d}" for d in item_differences(a, b, flavor)]
    return out
