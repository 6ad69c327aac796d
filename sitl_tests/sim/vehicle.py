"""The simulated multicopter: point-mass kinematics, flight modes, arming and mission execution.

Frames and units: position and velocity in ENU metres (m/s) from the sim's origin (``--home``,
``origin_lla``); time in sim seconds. Geodesy (ENU <-> WGS84) with pymap3d, altitudes AMSL taken
as ellipsoidal heights (the sim has no geoid). The vehicle's home (``home``, ENU) is the origin,
except in the PX4 flavour: there, while disarmed, the position (the vehicle's estimate; the sim
keeps no other) wanders about where the vehicle rests and the home follows it, fixed at arming
(``sitl_tests/sim/estimate.py``). Relative altitudes are above that home, and in flight the
ground is at the home's height.

Guidance (``_track``): the vehicle flies straight legs between waypoints. Along the leg its
speed follows ``min(cruise, sqrt(v_end^2 + 2 a d))`` (d: distance to the switch point), across
the leg it is pulled back with ``sqrt(2 a e)`` (e: cross-track error), and the velocity vector
changes by at most ``accel_mps2 * dt`` per step. A waypoint is reached inside its acceptance
radius R (param2 of NAV_WAYPOINT, the flavour's default when 0) and the vehicle turns through it
at a corner speed ``v_c = min(cruise, sqrt(2 a_p B) / sin(theta))`` (theta the turn angle,
sin taken as 1 beyond 90 degrees, a_p = 0.7 accel). The velocity across the new leg when it
switches is then at most ``v_c sin(theta)``, which the cross-track law stops within B, so the
stated bound is: **the vehicle stays within R + B of the planned polyline**, B =
``CORNER_OVERSHOOT_M`` (2 m); ``test_sim_flight.py`` measures it on sharp turns.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pymap3d

from sitl_tests.sim import mission_items as mi
from sitl_tests.sim.estimate import EstimateWander
from sitl_tests.sim.flavors import Flavor

CORNER_OVERSHOOT_M = 2.0
ACCEL_Z_MPS2 = 2.5
POSITION_GAIN_PER_S = 1.2  # v = k * distance near a target, so steps converge without chatter
LOITER_NO_RC_DESCENT_MPS = 2.5  # ArduCopter LOITER with no RC input descends (mavlink-facts.md)

# MAV_RESULT
ACCEPTED, DENIED, UNSUPPORTED, FAILED = 0, 2, 3, 4

# MAV_SEVERITY
SEV_WARNING, SEV_INFO = 4, 6


@dataclass
class Leg:
    """A straight leg from ``start`` to ``end`` (ENU m), passed at ``end_speed_mps``."""

    start: np.ndarray
    end: np.ndarray
    end_speed_mps: float = 0.0
    accept_radius_m: float = 2.0
    speed_mps: float | None = None  # None: the cruise speed


class Vehicle:
    """Point-mass multicopter with the flavour's modes; see the module docstring."""

    def __init__(
        self,
        flavor: Flavor,
        origin_lla: tuple[float, float, float],
        items: Callable[[], list[mi.MissionItem]],
        gps_fix_s: float = 2.0,
    ) -> None:
        self.flavor = flavor
        self.origin_lla = origin_lla
        self.home = np.zeros(3)  # ENU m; see the module docstring
        self.home_lla = origin_lla
        # the estimate's walk, disarmed, in a flavour with estimate_update_s (None: home put)
        self.wander: EstimateWander | None = None
        self.offset = np.zeros(3)  # the estimate's offset (ENU m) from where the vehicle rests
        self.next_estimate_s = 0.0
        self._items = items
        self.gps_fix_s = gps_fix_s
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        self.armed = False
        self.landed = True
        self.mode = flavor.boot_mode
        self.cruise_mps = flavor.cruise_speed_mps
        self.guided_speed_mps = flavor.guided_speed_mps
        self.acceptance_radius_m = flavor.acceptance_radius_m
        self.takeoff_alt_m = flavor.takeoff_alt_m
        self.rtl_alt_m = flavor.rtl_alt_m
        self.t_s = 0.0
        self.events: list[tuple] = []  # ("text", sev, str) ("reached", seq) ("current",) ("home",)
        # guidance state
        self.hold = np.zeros(3)
        self.leg: Leg | None = None
        self.vertical_only = False
        self.landing = False
        self.land_t_s: float | None = None
        self.armed_t_s: float | None = None  # armed on the ground, not yet taken off, since
        self.auto_takeoff = False  # ArduCopter AUTO_OPTIONS bit 2: take off in AUTO by itself
        # mission execution
        self.current_seq = 1 if flavor.home_at_seq0 else 0
        self.active: mi.MissionItem | None = None
        self.mission_started = False
        self.mission_complete = False
        self.wait_until_s: float | None = None
        self.jump_counts: dict[int, int] = {}
        self.rtl_phase: str | None = None
        self._prev_end: np.ndarray | None = None  # waypoint passed through: the next leg's start

    # ---- geodesy ----------------------------------------------------------------------------
    def enu_to_lla(self, enu: np.ndarray) -> tuple[float, float, float]:
        lat0, lon0, h0 = self.origin_lla
        lat, lon, h = pymap3d.enu2geodetic(enu[0], enu[1], enu[2], lat0, lon0, h0)
        return float(lat), float(lon), float(h)

    def lla_to_enu(self, lat: float, lon: float, alt_amsl: float) -> np.ndarray:
        lat0, lon0, h0 = self.origin_lla
        return np.array(pymap3d.geodetic2enu(lat, lon, alt_amsl, lat0, lon0, h0), dtype=float)

    def item_target(self, item: mi.MissionItem) -> np.ndarray:
        """ENU target of an item; lat = lon = 0 means "here", altitude per the item's frame."""
        if item.frame in mi.RELATIVE_FRAMES:
            alt_amsl = self.home_lla[2] + item.z
        else:
            alt_amsl = item.z
        if item.x == 0 and item.y == 0:
            target = self.pos.copy()
            target[2] = alt_amsl - self.origin_lla[2]
            return target
        return self.lla_to_enu(item.lat_deg, item.lon_deg, alt_amsl)

    # ---- status -----------------------------------------------------------------------------
    @property
    def gps_ok(self) -> bool:
        return self.t_s >= self.gps_fix_s

    @property
    def first_seq(self) -> int:
        return 1 if self.flavor.home_at_seq0 else 0

    def mission_count(self) -> int:
        """Number of mission items excluding ArduPilot's home."""
        n = len(self._items())
        return max(0, n - 1) if self.flavor.home_at_seq0 else n

    def mission_state(self) -> int:
        """MISSION_CURRENT.mission_state: 1 none, 2 not started, 3 active, 4 paused, 5 complete."""
        if self.mission_count() == 0:
            return 1
        if self.mission_complete:
            return 5
        if self.mode == "AUTO" and self.armed and self.mission_started:
            return 3
        return 4 if self.mission_started else 2

    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state: 1 ground, 2 air, 3 takeoff, 4 landing."""
        if self.landed:
            return 1
        if self.landing:
            return 4
        if self.vertical_only and self.vel[2] > 0.2:
            return 3
        return 2

    def _text(self, text: str, severity: int = SEV_INFO) -> None:
        self.events.append(("text", severity, text))

    # ---- commands ---------------------------------------------------------------------------
    def arm(self, force: bool = False) -> int:
        if self.armed:
            return ACCEPTED
        if not force:
            if not self.gps_ok:
                if self.flavor.name == "ardupilot":
                    self._text("PreArm: Need Position Estimate", 2)
                else:
                    self._text("Arming denied: no global position", 2)
                return self.flavor.arming_refused_result
            if self.mode not in self.flavor.armable_modes:
                self._text("Arm: Mode not armable", 2)
                return self.flavor.arming_refused_result
        self.armed = True
        self.land_t_s = None
        self.armed_t_s = self.t_s
        self._text("Arming motors")
        self.events.append(("home",))
        if self.mode == "AUTO":
            self._start_item(self.current_seq)
        return ACCEPTED

    def disarm(self, force: bool = False) -> int:
        if not self.armed:
            return ACCEPTED
        if not self.landed and not force:
            self._text("Disarm: vehicle in air, use force", SEV_WARNING)
            return FAILED
        self._disarm()
        return ACCEPTED

    def _disarm(self) -> None:
        self.armed = False
        self.vel[:] = 0.0
        self.landing = False
        self._text("Disarming motors")
        self.next_estimate_s = self.t_s  # PX4: the home follows the estimate again

    def _wander(self) -> None:
        """PX4 flavour, disarmed with a fix: every ``estimate_update_s`` the position estimate
        takes a step of its walk about where the vehicle rests, and the home (sent at once as
        HOME_POSITION) moves with it."""
        interval = self.flavor.estimate_update_s
        if self.wander is None or interval is None or not self.gps_ok or not self.landed:
            return
        if self.t_s < self.next_estimate_s - 1e-9:
            return
        self.next_estimate_s = self.t_s + interval
        rest = self.pos - self.offset
        self.offset = self.wander.step(self.offset)
        self.pos[:] = rest + self.offset
        self.set_home(self.pos)

    def set_home(self, enu: np.ndarray) -> None:
        """Move the home to ``enu`` (ENU m) and tell it (HOME_POSITION)."""
        self.home = np.array(enu, dtype=float)
        self.home_lla = self.enu_to_lla(self.home)
        self.events.append(("home",))

    def set_mode(self, mode: str) -> int:
        if mode not in self.flavor.modes:
            return UNSUPPORTED
        if mode == "AUTO":
            if self.mission_count() == 0:
                self._text("Mode change to AUTO failed: no mission", SEV_WARNING)
                return FAILED
            first = (
                self._items()[self.current_seq] if self.current_seq < len(self._items()) else None
            )
            if (
                self.flavor.name == "ardupilot"
                and self.armed
                and self.landed
                and (first is None or first.command != mi.NAV_TAKEOFF)
            ):
                self._text("Auto: Missing Takeoff Cmd", SEV_WARNING)
                return FAILED
        if mode in ("LOITER", "GUIDED", "RTL", "LAND", "AUTO") and not self.gps_ok:
            return FAILED
        previous = self.mode
        self.mode = mode
        self.rtl_phase = None
        self.landing = False
        if mode == "GUIDED" and self.flavor.name == "ardupilot":
            # ArduCopter flies GUIDED at WPNAV_SPEED, and AUTO resumes at it: the mission's
            # DO_CHANGE_SPEED is lost until one is flown again (measured).
            self.cruise_mps = self.guided_speed_mps
        if mode == "AUTO":
            if self.mission_complete:
                self.mission_complete = False
                self.current_seq = self.first_seq
            if previous != "AUTO" and self.armed:
                self._start_item(self.current_seq)
        elif mode in ("LOITER", "GUIDED", "STABILIZE", "POSCTL", "BRAKE"):
            self._hold_here()
        elif mode == "TAKEOFF":
            self._takeoff_to(self.takeoff_alt_m)
        elif mode == "RTL":
            self.rtl_phase = "climb"
        elif mode == "LAND":
            self.landing = True
        return ACCEPTED

    def takeoff(self, alt_rel_m: float | None) -> int:
        """NAV_TAKEOFF as a command: ArduPilot in GUIDED, PX4 switches to its Takeoff mode."""
        if not self.armed:
            return FAILED if self.flavor.name == "ardupilot" else DENIED
        if self.flavor.name == "ardupilot":
            if self.mode != "GUIDED" or not self.landed:
                return FAILED
        else:
            self.mode = "TAKEOFF"
        alt = alt_rel_m if alt_rel_m is not None and alt_rel_m > 0 else self.takeoff_alt_m
        self._takeoff_to(alt)
        return ACCEPTED

    def goto(self, target_enu: np.ndarray, speed_mps: float | None = None) -> int:
        """Reposition (GUIDED target / PX4 DO_REPOSITION), at ``speed_mps`` or the flavor's
        reposition speed (ArduCopter WPNAV_SPEED, PX4 MPC_XY_CRUISE)."""
        if not self.armed or self.landed:
            return FAILED
        if self.flavor.name == "px4":
            self.mode = "LOITER"
        elif self.mode != "GUIDED":
            return FAILED
        speed = speed_mps or self.guided_speed_mps
        self.leg = Leg(self.pos.copy(), np.asarray(target_enu, float), 0.0, 1.0, speed)
        self.vertical_only = False
        return ACCEPTED

    def set_speed(self, speed_mps: float) -> int:
        if speed_mps > 0:
            self.cruise_mps = float(speed_mps)
        return ACCEPTED

    def set_current(self, seq: int, reset: bool = False) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT; False if seq is not in the mission."""
        items = self._items()
        if self.flavor.home_at_seq0 and seq == 0:
            seq = 1
        if not 0 <= seq < len(items):
            return False
        self.current_seq = seq
        self.jump_counts.clear()
        if self.mission_complete and not reset:
            self.mission_started = False
            self.mission_complete = False
            self.events.append(("current",))
            return True
        self.mission_complete = False
        if self.mode == "AUTO" and self.armed:
            self._start_item(seq)
        self.events.append(("current",))
        return True

    # ---- mission changes (from the mission server) ------------------------------------------
    def on_item_written(self, seq: int) -> None:
        """ArduPilot writes items in place: an item at the current index restarts the command."""
        running = self.mission_started and not self.mission_complete
        if self.mode == "AUTO" and self.armed and running and seq == self.current_seq:
            self._text("Auto mission changed, restarted command")
            self._start_item(seq)

    def on_truncated(self, count: int) -> None:
        """ArduPilot truncates at MISSION_COUNT; the cached current item flies on if now gone."""
        if self.mission_started and self.current_seq >= count and not self.mission_complete:
            if self.mode == "AUTO" and self.armed:
                self._text("Auto mission changed but failed to restart command", SEV_WARNING)

    def on_replaced(self, current_hint: int) -> None:
        """PX4 (mission_base.cpp, updateMavlinkMission/onMissionUpdate): the new mission's
        current_seq is the item marked current or else the old index clamped to the new count;
        in Mission mode the vehicle re-plans toward that item at once."""
        n = len(self._items())
        self.jump_counts.clear()
        if n == 0:
            self.current_seq = 0
            self.mission_complete = False
            self.mission_started = False
            if self.mode == "AUTO":
                self._hold_here()
            self.events.append(("current",))
            return
        self.current_seq = (
            current_hint if current_hint >= 0 else min(max(self.current_seq, 0), n - 1)
        )
        if self.mode == "AUTO" and self.armed:
            self.mission_complete = False
            self._start_item(self.current_seq)
        self.events.append(("current",))

    def on_cleared(self) -> None:
        self.current_seq = self.first_seq
        self.mission_complete = False
        self.mission_started = False
        self.active = None
        if self.mode == "AUTO":
            self._hold_here()
        self.events.append(("current",))

    # ---- mission execution ------------------------------------------------------------------
    def _hold_here(self) -> None:
        """Hold where a stop from the current velocity ends (as a BRAKE or a GUIDED stop)."""
        v = self.vel[:2]
        speed = float(np.linalg.norm(v))
        self.hold = self.pos.copy()
        if speed > 0.1:
            self.hold[:2] += v * speed / (2 * 0.7 * self.flavor.accel_mps2)
        self.leg = None
        self.vertical_only = False

    def _takeoff_to(self, alt_rel_m: float) -> None:
        target = self.pos.copy()
        target[2] = max(self.home[2] + alt_rel_m, self.pos[2])
        self.hold = target
        self.leg = None
        self.vertical_only = True
        if self.armed:
            self.landed = False
            self.armed_t_s = None

    def _start_item(self, seq: int) -> None:
        """Begin executing item ``seq`` (caches a copy, as ArduPilot does)."""
        items = self._items()
        for _ in range(len(items) + 1):  # pass over DO items without consuming sim time
            if seq >= len(items):
                self._complete()
                return
            item = items[seq]
            self.current_seq = seq
            self.active = item
            self.mission_started = True
            self.wait_until_s = None
            if item.command == mi.DO_CHANGE_SPEED:
                self.set_speed(item.param2)
                seq += 1
                continue
            if item.command == mi.DO_JUMP:
                done = self.jump_counts.get(seq, 0)
                if item.param2 < 0 or done < item.param2:
                    self.jump_counts[seq] = done + 1
                    seq = int(item.param1)
                else:
                    seq += 1
                continue
            if item.command not in mi.NAV_COMMANDS or item.command in (mi.NAV_DELAY,):
                seq += 1
                continue
            break
        self.events.append(("current",))
        self._begin_nav(item)

    def _begin_nav(self, item: mi.MissionItem) -> None:
        self.landing = False
        self.rtl_phase = None
        target = self.item_target(item) if item.command in mi.POSITION_COMMANDS else self.pos
        if item.command == mi.NAV_TAKEOFF or (self.landed and self.flavor.name == "px4"):
            if self.landed and not (self.flavor.auto_takeoff_on_ground or self.auto_takeoff):
                # ArduCopter on the ground in AUTO waits for throttle (none in SITL) unless
                # AUTO_OPTIONS has bit 2; disarmed after DISARM_DELAY (measured).
                self.hold = self.pos.copy()
                return
            alt_rel = target[2] - self.home[2]
            self._takeoff_to(alt_rel if item.command == mi.NAV_TAKEOFF else max(alt_rel, 2.5))
            return
        if item.command == mi.NAV_RETURN_TO_LAUNCH:
            self.rtl_phase = "climb"
            self.leg = None
            return
        if item.command == mi.NAV_LAND:
            land_point = target.copy()
            land_point[2] = self.pos[2]
            if item.x == 0 and item.y == 0:
                self.landing = True
                self.hold = self.pos.copy()
                self.leg = None
                return
            self.leg = Leg(self.pos.copy(), land_point, 0.0, self._radius(item))
            self.vertical_only = False
            return
        start = self._prev_end if self._prev_end is not None else self.pos.copy()
        self._prev_end = None
        self.leg = Leg(start, target, self._end_speed(item, start, target), self._radius(item))
        self.vertical_only = False

    def _radius(self, item: mi.MissionItem) -> float:
        if item.command == mi.NAV_WAYPOINT and item.param2 > 0:
            return float(item.param2)
        return self.acceptance_radius_m

    def _next_nav(self, seq: int) -> mi.MissionItem | None:
        items = self._items()
        for s in range(seq + 1, len(items)):
            if items[s].command in mi.NAV_COMMANDS:
                return items[s]
            if items[s].command == mi.DO_JUMP:
                return None
        return None

    def _end_speed(self, item: mi.MissionItem, start: np.ndarray, target: np.ndarray) -> float:
        """Corner speed through a pass-through waypoint (module docstring); 0 to stop there."""
        if item.command != mi.NAV_WAYPOINT or item.param1 > 0:
            return 0.0
        nxt = self._next_nav(item.seq)
        if nxt is None or nxt.command != mi.NAV_WAYPOINT:
            return 0.0
        after = self.item_target(nxt)
        d_in = (target - start)[:2]
        d_out = (after - target)[:2]
        n_in, n_out = np.linalg.norm(d_in), np.linalg.norm(d_out)
        if n_in < 1e-3 or n_out < 1e-3:
            return 0.0
        cos_t = float(np.dot(d_in, d_out) / (n_in * n_out))
        sin_eff = 1.0 if cos_t <= 0 else math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        a_p = 0.7 * self.flavor.accel_mps2
        return min(self.cruise_mps, math.sqrt(2 * a_p * CORNER_OVERSHOOT_M) / max(sin_eff, 1e-6))

    def _complete(self) -> None:
        self.mission_complete = True
        self.active = None
        self._hold_here()
        self.events.append(("current",))
        self._text("Mission complete")

    def _reached_active(self) -> None:
        item = self.active
        if item is None:
            return
        self.events.append(("reached", item.seq))
        self._text(f"Reached command #{item.seq}")
        if item.command == mi.NAV_LOITER_UNLIM:
            self._hold_here()
            self.active = None
            return
        hold_s = item.param1 if item.command in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME) else 0.0
        if hold_s > 0 and self.wait_until_s is None:
            self.wait_until_s = self.t_s + hold_s
            self.hold = self.pos.copy() if self.leg is None else self.leg.end.copy()
            self.leg = None
            return
        self._advance()

    def _advance(self) -> None:
        nxt = self.current_seq + 1
        self._start_item(nxt)

    # ---- dynamics ---------------------------------------------------------------------------
    def _track(self, leg: Leg, dt: float) -> None:
        a_max = self.flavor.accel_mps2
        a_p = 0.7 * a_max
        cruise = leg.speed_mps or self.cruise_mps
        p = self.pos[:2]
        a, b = leg.start[:2], leg.end[:2]
        ab = b - a
        length = float(np.linalg.norm(ab))
        dz = leg.end[2] - self.pos[2]
        end_speed = leg.end_speed_mps if abs(dz) < leg.accept_radius_m else 0.0
        if length < 0.01:
            v_des = self._toward(b - p, cruise, a_p, 0.0)
        else:
            u = ab / length
            r = p - a
            s = float(np.dot(r, u))
            e_vec = r - s * u
            rem = length - s
            if rem >= 0:
                d_switch = max(rem - (leg.accept_radius_m if end_speed > 0 else 0.0), 0.0)
                v_along = min(cruise, math.sqrt(end_speed**2 + 2 * a_p * d_switch))
                if end_speed == 0.0:
                    v_along = min(v_along, POSITION_GAIN_PER_S * rem)
            else:
                v_along = -min(cruise, math.sqrt(2 * a_p * -rem), POSITION_GAIN_PER_S * -rem)
            v_cross = self._toward(-e_vec, cruise, a_p, 0.0)
            cross_n = float(np.linalg.norm(v_cross))
            along_cap = math.sqrt(max(cruise**2 - cross_n**2, 0.0))
            v_along = max(-along_cap, min(along_cap, v_along))
            v_des = v_along * u + v_cross
        self._apply_horizontal(v_des, a_max, dt)
        self._apply_vertical(leg.end[2], dt)

    @staticmethod
    def _toward(vec: np.ndarray, cruise: float, a: float, floor: float) -> np.ndarray:
        d = float(np.linalg.norm(vec))
        if d < 1e-6:
            return np.zeros(2)
        speed = min(cruise, math.sqrt(2 * a * d), POSITION_GAIN_PER_S * d)
        return vec / d * max(speed, floor)

    def _apply_horizontal(self, v_des: np.ndarray, a_max: float, dt: float) -> None:
        dv = v_des - self.vel[:2]
        n = float(np.linalg.norm(dv))
        if n > a_max * dt:
            dv *= a_max * dt / n
        v_old = self.vel[:2].copy()
        self.vel[:2] = v_old + dv
        self.pos[:2] += 0.5 * (v_old + self.vel[:2]) * dt

    def _apply_vertical(self, target_u: float, dt: float, rate_mps: float | None = None) -> None:
        dz = target_u - self.pos[2]
        if rate_mps is not None:
            vz_des = -rate_mps
        else:
            mag = min(math.sqrt(2 * ACCEL_Z_MPS2 * abs(dz)), POSITION_GAIN_PER_S * abs(dz))
            vz_des = max(
                -self.flavor.descent_mps, min(self.flavor.climb_mps, math.copysign(mag, dz))
            )
        dvz = max(-ACCEL_Z_MPS2 * dt, min(ACCEL_Z_MPS2 * dt, vz_des - self.vel[2]))
        vz_old = self.vel[2]
        self.vel[2] = vz_old + dvz
        self.pos[2] += 0.5 * (vz_old + self.vel[2]) * dt
        if self.pos[2] <= self.home[2] and self.vel[2] <= 0.0:
            self.pos[2] = self.home[2]
            self.vel[2] = 0.0

    def step(self, dt: float) -> None:
        """Advance ``dt`` sim seconds."""
        self.t_s += dt
        if not self.armed:
            self.vel[:] = 0.0
            self._wander()
            return
        if self.landed and not self.vertical_only:
            self.vel[:] = 0.0
            self._maybe_auto_disarm()
            return
        self._guidance(dt)
        if self.landed:
            return
        landed = self.pos[2] <= self.home[2] and self.vel[2] <= 0.0
        if landed and (self.landing or self._descending_mode()):
            self._touch_down()

    def _descending_mode(self) -> bool:
        return self.flavor.name == "ardupilot" and self.mode == "LOITER"

    def _touch_down(self) -> None:
        self.landed = True
        self.landing = False
        self.vel[:] = 0.0
        self.land_t_s = self.t_s
        self._text("Land complete")
        if self.mode == "AUTO" and self.active is not None:
            self.events.append(("reached", self.active.seq))
            self._complete()

    def _maybe_auto_disarm(self) -> None:
        """After a landing (1 s ArduPilot, 2 s PX4), or armed on the ground without taking off
        (the flavor's disarm_idle_s: ArduCopter DISARM_DELAY, PX4 COM_DISARM_PRFLT, 10 s)."""
        delay = 1.0 if self.flavor.name == "ardupilot" else 2.0
        idle = self.armed_t_s is not None and self.t_s - self.armed_t_s >= self.flavor.disarm_idle_s
        if (self.land_t_s is not None and self.t_s - self.land_t_s >= delay) or idle:
            self.land_t_s = None
            self.armed_t_s = None
            self._disarm()

    def _guidance(self, dt: float) -> None:
        if self.vertical_only:
            self._apply_horizontal(np.zeros(2), self.flavor.accel_mps2, dt)
            self._apply_vertical(self.hold[2], dt)
            if self.pos[2] > self.home[2] + 0.05:
                self.landed = False
            if abs(self.hold[2] - self.pos[2]) < 0.3:
                self.vertical_only = False
                self.hold[:2] = self.pos[:2]  # keep the takeoff altitude as the hold height
                if self.mode == "TAKEOFF":
                    self.mode = "LOITER"
                elif self.mode == "AUTO" and self.active is not None:
                    if self.active.command == mi.NAV_TAKEOFF:
                        self._reached_active()
                    else:
                        self._begin_nav(self.active)
            return
        if self.landing:
            self._apply_horizontal(
                self._toward(self.hold[:2] - self.pos[:2], 2.0, 1.0, 0.0),
                self.flavor.accel_mps2,
                dt,
            )
            low = self.pos[2] - self.home[2] < 10.0
            rate = self.flavor.land_speed_mps if low else self.flavor.descent_mps
            self._apply_vertical(self.home[2] - 1.0, dt, rate_mps=rate)
            return
        if self.rtl_phase is not None:
            self._rtl(dt)
            return
        if self._descending_mode():
            self._apply_horizontal(np.zeros(2), self.flavor.accel_mps2, dt)
            self._apply_vertical(self.home[2] - 1.0, dt, rate_mps=LOITER_NO_RC_DESCENT_MPS)
            return
        if self.mode == "AUTO" and self.wait_until_s is not None:
            self._track(Leg(self.hold, self.hold), dt)
            if self.t_s >= self.wait_until_s:
                self.wait_until_s = None
                self._advance()
            return
        if self.leg is not None:
            self._track(self.leg, dt)
            if np.linalg.norm(self.leg.end - self.pos) <= self.leg.accept_radius_m:
                if self.mode == "AUTO" and self.active is not None:
                    if self.active.command == mi.NAV_LAND:
                        self.landing = True
                        self.hold = self.leg.end.copy()
                        self.leg = None
                    else:
                        end = self.leg.end.copy()
                        if self.leg.end_speed_mps > 0:
                            self._prev_end = end
                        self._reached_active()
                        self._prev_end = None
                        if self.leg is None and not self.landing and self.rtl_phase is None:
                            if not self.vertical_only and self.wait_until_s is None:
                                self.hold = end
                else:
                    self.hold = self.leg.end.copy()
                    self.leg = None
            return
        self._track(Leg(self.hold, self.hold), dt)

    def _rtl(self, dt: float) -> None:
        home = self.home
        alt = max(self.pos[2], home[2] + self.rtl_alt_m)
        if self.rtl_phase == "climb":
            self._apply_horizontal(np.zeros(2), self.flavor.accel_mps2, dt)
            self._apply_vertical(alt, dt)
            if abs(alt - self.pos[2]) < 0.5:
                self.rtl_phase = "return"
                self.leg = Leg(self.pos.copy(), np.array([*home[:2], self.pos[2]]), 0.0, 1.0)
        elif self.rtl_phase == "return":
            self._track(self.leg, dt)
            if np.linalg.norm(self.pos[:2] - home[:2]) < 1.0 and np.linalg.norm(self.vel) < 0.5:
                self.rtl_phase = None
                self.leg = None
                self.landing = True
                self.hold = home.copy()
