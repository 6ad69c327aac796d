"""Autopilot parameters by name: PARAM_SET and PARAM_REQUEST_READ, answered with PARAM_VALUE
(the MAVLink parameter protocol).

PARAM_VALUE and PARAM_SET carry every value in a float field, and the two autopilots fill it
differently for integer parameters (the protocol's two encodings, measured on the SITLs here):
ArduPilot casts the integer to float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST: FENCE_TYPE 7
arrives as 7.0); PX4 copies the integer's bytes into the float
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: GF_ACTION 2 arrives as 2.8e-45). Sent as a
cast, 3.0 becomes GF_ACTION 1077936128 on PX4, and its echo looks right (3.0 read the same
wrong way). So integers go to and from PX4 bytewise, to and from ArduPilot as a cast.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

from companion.mavlink.link import MavLink, mavlink

_FORMATS = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<I",
    mavlink.MAV_PARAM_TYPE_INT8: "<i",
    mavlink.MAV_PARAM_TYPE_UINT16: "<I",
    mavlink.MAV_PARAM_TYPE_INT16: "<i",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I",
    mavlink.MAV_PARAM_TYPE_INT32: "<i",
}  # the integer types, and how their bytes read
_INT_TYPES = frozenset(_FORMATS)


class ParamError(RuntimeError):
    pass


def _name(msg) -> str:
    pid = msg.param_id
    return (pid.decode() if isinstance(pid, bytes) else pid).rstrip("\x00")


def _from(msg, ap) -> bool:
    """The message comes from the autopilot (not another component answering the name)."""
    return msg.get_srcSystem() == ap.sysid and msg.get_srcComponent() == ap.compid


def _bytewise(link: MavLink) -> bool:
    return link.autopilot is not None and link.autopilot.autopilot == mavlink.MAV_AUTOPILOT_PX4


def encode_value(value: float, param_type: int, bytewise: bool) -> float:
    """The float field that carries ``value`` of ``param_type`` (module docstring)."""
    if param_type not in _INT_TYPES or not bytewise:
        return float(value)
    fmt = _FORMATS[param_type]
    return struct.unpack("<f", struct.pack(fmt, int(round(value))))[0]


def decode_value(field: float, param_type: int, bytewise: bool) -> float:
    """The parameter's value from the float field of a PARAM_VALUE (module docstring)."""
    if param_type not in _INT_TYPES or not bytewise:
        return float(field)
    return float(struct.unpack(_FORMATS[param_type], struct.pack("<f", field))[0])


def get_param(link: MavLink, name: str, timeout_s: float = 2.0, retries: int = 3) -> float:
    """The autopilot's value of ``name`` (PARAM_REQUEST_READ by name); ParamError when it does
    not answer (or has no such parameter: neither autopilot answers for an unknown name)."""
    ap = link.autopilot
    if ap is None:
        raise ParamError("no autopilot on the link yet")
    with link.queue("PARAM_VALUE", lambda m: _from(m, ap) and _name(m) == name) as replies:
        for _ in range(retries + 1):
            link.send(link.mav.param_request_read_encode(ap.sysid, ap.compid, name.encode(), -1))
            msg = replies.get(timeout_s)
            if msg is not None:
                return decode_value(msg.param_value, msg.param_type, _bytewise(link))
    raise ParamError(f"parameter {name}: no PARAM_VALUE after {retries + 1} requests")


def get_params(
    link: MavLink, names: Sequence[str], deadline_s: float, resend_s: float = 1.0
) -> dict[str, float]:
    """The values of ``names`` that the autopilot gives within ``deadline_s`` (timebase s):
    every request sent at once, those not answered sent again every ``resend_s``. Names that
    did not answer are left out (the caller reports them)."""
    ap = link.autopilot
    if ap is None:
        raise ParamError("no autopilot on the link yet")
    wanted = set(names)
    values: dict[str, float] = {}
    tb = link.timebase
    end = tb.monotonic() + deadline_s
    with link.queue("PARAM_VALUE", lambda m: _from(m, ap) and _name(m) in wanted) as replies:
        while len(values) < len(wanted) and tb.monotonic() < end:
            for name in sorted(wanted - set(values)):
                link.send(link.mav.param_request_read_encode(ap.sysid, ap.compid,
                                                             name.encode(), -1))  # fmt: skip
            resend = min(tb.monotonic() + resend_s, end)
            while len(values) < len(wanted) and tb.monotonic() < resend:
                msg = replies.get(resend - tb.monotonic())
                if msg is not None:
                    values[_name(msg)] = decode_value(msg.param_value, msg.param_type,
                                                      _bytewise(link))  # fmt: skip
    return values


def set_param(
    link: MavLink,
    name: str,
    value: float,
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
    timeout_s: float = 2.0,
    retries: int = 3,
) -> float:
    """Set ``name`` and return the value the autopilot echoes (PARAM_VALUE), decoded."""
    ap = link.autopilot
    if ap is None:
        raise ParamError("no autopilot on the link yet")
    bytewise = _bytewise(link)
    field = encode_value(value, param_type, bytewise)
    with link.queue("PARAM_VALUE", lambda m: _from(m, ap) and _name(m) == name) as replies:
        for _ in range(retries + 1):
            link.send(
                link.mav.param_set_encode(ap.sysid, ap.compid, name.encode(), field, param_type)
            )
            msg = replies.get(timeout_s)
            if msg is None:
                continue
            echoed = decode_value(msg.param_value, msg.param_type, bytewise)
            if abs(echoed - value) < 1e-3:
                return echoed
    raise ParamError(f"parameter {name}: not set to {value} after {retries + 1} tries")
