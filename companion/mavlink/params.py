"""Autopilot parameters by name: PARAM_SET, answered with PARAM_VALUE (the MAVLink parameter
protocol). Values are floats as PARAM_VALUE carries them (ArduPilot and
PX4 both send integer parameters' values cast to float in this field)."""

from __future__ import annotations

from companion.mavlink.link import MavLink, mavlink


class ParamError(RuntimeError):
    pass


def _name(msg) -> str:
    pid = msg.param_id
    return (pid.decode() if isinstance(pid, bytes) else pid).rstrip("\x00")


def set_param(
    link: MavLink,
    name: str,
    value: float,
    param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
    timeout_s: float = 2.0,
    retries: int = 3,
) -> float:
    """Set ``name`` and return the value the autopilot echoes (PARAM_VALUE)."""
    ap = link.autopilot
    if ap is None:
        raise ParamError("no autopilot on the link yet")
    with link.queue("PARAM_VALUE", lambda m: _name(m) == name) as replies:
        for _ in range(retries + 1):
            link.send(
                link.mav.param_set_encode(ap.sysid, ap.compid, name.encode(), value, param_type)
            )
            msg = replies.get(timeout_s)
            if msg is not None and abs(float(msg.param_value) - value) < 1e-3:
                return float(msg.param_value)
    raise ParamError(f"parameter {name}: not set to {value} after {retries + 1} tries")
