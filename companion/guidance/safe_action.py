"""The loop's safe action when no checked route exists (``loop.no_path_action``: hold at a
point whose approach and a hover pass the check, fly to a rally point that does, or RTL), the
escape when no hold passes (the motion that keeps farthest from the intruders and their turns,
chosen again at each attempt, with plans from the way there: with ``loop.escape``, or while an
intruder circles, ``SafeAction.escapes``), and stopping the vehicle when a hold is refused
(``Autopilot.stop_modes``).

``hold_point`` and ``rally_point`` are pure: they take the candidates and a check of the
approach and hover (``DecisionBase.hover_check``). Frames: ENU metres around home.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import replace

import numpy as np

from companion.guidance import route_timing as rt
from companion.guidance.actions import Hold, Notify, SetMode
from companion.guidance.decision_base import DecisionBase
from companion.guidance.loop_state import Phase, StepName
from companion.guidance.route_planning import EscapeRisk, RouteCheck, escape_risk
from planner.obstacles import MixtureObstacle

HoverCheck = Callable[[np.ndarray], RouteCheck]
"""The check of the straight approach to a point and a hover there (ENU m -> RouteCheck)."""
EscapeCheck = Callable[[np.ndarray], EscapeRisk | None]
"""The same route scored as an escape (``DecisionBase.escape_check``): None outside the airspace."""


class SafeAction(DecisionBase):
    """No route: the safe action, reported once; stopping when a hold is refused."""

    def no_route(self, reason: str) -> None:
        """No checked route: the safe action, reported once; another plan next tick."""
        s = self.state
        self.stat(no_path=s.stats.no_path + 1)
        action = self.cfg.loop.no_path_action
        if not s.no_path_reported:
            self.actions.append(Notify(f"ccrrt: no safe route, {action}"))
        self.set(no_path_reported=True)
        if not self.in_flight():
            self.record("no_path", reason=reason, action="stay on the ground")
            self.set(replan=None)
            self.fail_later()
            return
        self.enter(Phase.NO_ROUTE, reason)
        if action == "rtl":
            self.record("no_path", reason=reason, action=action)
            if self.mode != self.ap.rtl_mode:
                self.set(hold_point=None, escaping=False, replan=None)
                self.run_steps(StepName.STOP, [SetMode(self.ap.rtl_mode)])
            return
        if s.phase is Phase.NO_ROUTE and s.escaping and s.hold_point is not None:
            # Escaping already: the next attempt chooses again (``steer_escape``), not this.
            self.record("no_path", reason=reason, action="hold", hold_point_enu_m=s.hold_point,
                        hold_checked=False)  # fmt: skip
            return
        point, safe, action = self.safe_point(action)
        self.record("no_path", reason=reason, action=action, hold_point_enu_m=point,
                    hold_checked=safe)  # fmt: skip
        self.hold_at(point, safe)

    def safe_point(self, action: str) -> tuple[np.ndarray, bool, str]:
        """Where the safe action takes the vehicle: a rally point that passes the check (for
        "rally"), else ``hold_point``'s; whether it passed, and which it is."""
        s = self.state
        if action == "rally":
            point = rally_point(self.pos, self.ctx.airspace.rally_enu_m, s.hold_point,
                                self.hover_check)  # fmt: skip
            if point is not None:
                return point, True, action
        escape = self.escape_check if self.escapes() else None
        point, safe = hold_point(self.pos, self.ctx.goal_enu_m, self.speed, s.hold_point,
                                 self.hover_check, escape)  # fmt: skip
        return point, safe, "hold"

    def escapes(self) -> bool:
        """Whether a hold that no candidate passes is an escape: always with ``loop.escape``;
        else while a track within reach has been turning at least ``loop.escape_turn_rps``
        (circling: the straight-line ranking would hold in its circle), and once escaping
        until the rate falls below ``ESCAPE_RELEASE`` of it (no switching back and forth as
        the measured rate wavers about the limit; an aircraft that has stopped circling is
        held clear of as any other, which kept gliders_cevennes 175 m where escaping on kept
        47 m)."""
        loop = self.cfg.loop
        if loop.escape:
            return True
        limit = loop.escape_turn_rps * (ESCAPE_RELEASE if self.state.escaping else 1.0)
        return limit > 0.0 and any(
            abs(rate) >= limit and self.within_reach(name)
            for name, rate in self.obs.picture.turn_rates_rps.items()
        )

    def within_reach(self, track_id: str) -> bool:
        """Whether the track's aircraft, at its estimated speed, and the vehicle at cruise
        speed could meet within the escape's horizon (``escape_check``): its position now
        (ENU m) within (its speed + the vehicle's) x that horizon of the vehicle's."""
        obs = next((o for o in self.obs.picture.obstacles if o.name == track_id), None)
        if isinstance(obs, MixtureObstacle):
            obs = obs.components[0]
        if obs is None:
            return False
        (mean,), _ = obs.predict(np.array([self.obs.t_s - self.obs.picture.t_s]))
        speed = float(np.hypot(*obs.state[2:])) + self.speed
        return float(np.hypot(*(mean - self.pos))) <= speed * self.escape_horizon_s()

    def escape_horizon_s(self) -> float:
        """The horizon (s from now) every escape candidate is scored to: the farthest
        candidate's approach and a hover of ``loop.hold_check_s``."""
        return max(HOLD_FLIGHTS_S) + self.cfg.loop.hold_check_s

    def hold_at(self, point: np.ndarray, safe: bool) -> bool:
        """Send the vehicle to ``point`` unless it is going there (True when sent); an
        unchecked one is an escape (``LoopState.escaping``)."""
        s = self.state
        self.set(escaping=not safe and self.escapes())
        if s.hold_point is not None and np.allclose(point, s.hold_point):
            return False
        if s.replan is not None:
            self.set(replan=replace(s.replan, point_enu_m=point, held=False))
        self.act(Hold(point))
        return True

    def steer_escape(self) -> bool:
        """While escaping, the escape chosen again from where the vehicle is now (the picture
        has moved): True when it sent the vehicle somewhere new ("escape" event)."""
        point, safe, _ = self.safe_point(self.cfg.loop.no_path_action)
        before = self.state.hold_point
        moved = self.hold_at(point, safe)
        if moved and self.state.escaping:
            self.record("escape", point_enu_m=point, checked=safe,
                        from_enu_m=before)  # fmt: skip
        return moved

    def escape_start(self) -> np.ndarray:
        """Where a plan made while escaping starts: the point on the way to the escape point
        that the vehicle reaches a replan latency from now (ENU m); a plan from the escape
        point itself would leave its approach, which failed the check, unplanned."""
        to = self.state.hold_point - self.pos
        dist = float(np.hypot(*to))
        lead = self.latency_s() * self.speed
        if dist <= lead or dist == 0.0:
            return self.state.hold_point.copy()
        return self.pos + (lead / dist) * to

    def escape_check(self, point: np.ndarray) -> EscapeRisk | None:
        """The straight approach from here to ``point`` at cruise speed and a hover there, to
        the same horizon for every candidate (the farthest one's approach and a hover of
        ``loop.hold_check_s``), scored as an escape against the picture now and the turns its
        tracks have been flying (``escape_risk``); None when the approach leaves the airspace."""
        hover_s = max(self.escape_horizon_s() - rt.flight_s(self.pos, point, self.speed), 0.0)
        points, times_rel_s = rt.hover_route(self.pos, point, self.speed, hover_s)
        if not self.ctx.airspace.keeps_to(points):
            return None
        picture = self.obs.picture
        return escape_risk(points, times_rel_s, picture.at(self.obs.t_s),
                           self.cfg.planning.check_dt_s, picture.turn_rates_rps)  # fmt: skip

    def stop_in_place(self) -> None:
        """The hold was refused: the autopilot's other ways of stopping, in turn."""
        self.run_steps(StepName.STOP, [SetMode(m) for m in self.ap.stop_modes])


def rally_point(
    pos_enu_m: np.ndarray,
    rally_enu_m: Iterable[tuple[float, float]],
    current: np.ndarray | None,
    hover_check: HoverCheck,
) -> np.ndarray | None:
    """The nearest rally point (ENU m) whose straight approach from ``pos_enu_m`` and a hover
    there pass ``hover_check``; the current hold point first when it is one; None when none
    passes."""

    def order(p: np.ndarray) -> tuple[bool, float]:
        return current is None or not np.allclose(p, current), float(np.hypot(*(p - pos_enu_m)))

    for p in sorted((np.array(r, float) for r in rally_enu_m), key=order):
        if hover_check(p).free:
            return p
    return None


ESCAPE_RELEASE = 0.8
"""An escape from a circling aircraft ends when its turn rate falls below this fraction of
``loop.escape_turn_rps`` (``SafeAction.escapes``)."""

HOLD_FLIGHTS_S = (10.0, 20.0, 40.0)
"""The flight times (s at cruise speed) of the hold candidates away from here."""


def hold_candidates(
    pos_enu_m: np.ndarray, goal_enu_m: np.ndarray, speed_mps: float, current: np.ndarray | None
) -> list[np.ndarray]:
    """Where the vehicle could hold, in the order tried (ENU m): the current hold point, if
    any; here; then 16 directions at 10, 20 and 40 s of flight at ``speed_mps``, nearest
    first and, at each distance, toward the goal first."""
    to_goal = math.atan2(*(goal_enu_m - pos_enu_m)[::-1])
    candidates = [] if current is None else [current]
    candidates.append(pos_enu_m.copy())
    turns = sorted(range(16), key=lambda k: abs(((k * math.pi / 8) + math.pi) % (2 * math.pi)
                                                  - math.pi))  # fmt: skip
    for dist in (t * speed_mps for t in HOLD_FLIGHTS_S):
        for k in turns:
            ang = to_goal + k * math.pi / 8
            candidates.append(pos_enu_m + dist * np.array([math.cos(ang), math.sin(ang)]))
    return candidates


def replaces(new: EscapeRisk, current: EscapeRisk) -> bool:
    """An escape gives way to another only when that one is clearly safer: a fifth less
    exposure and at least 0.1 s less, or as much and a quarter of a sigma more margin. No
    dithering between near-equal points from one decision to the next."""
    if new.exposure_s < 0.8 * current.exposure_s - 0.1:
        return True
    return new.exposure_s <= current.exposure_s and new.margin > current.margin + 0.25


def hold_point(
    pos_enu_m: np.ndarray,
    goal_enu_m: np.ndarray,
    speed_mps: float,
    current: np.ndarray | None,
    hover_check: HoverCheck,
    escape_check: EscapeCheck | None = None,
) -> tuple[np.ndarray, bool]:
    """Where to hold while no route to the goal exists: the first of ``hold_candidates``
    whose approach and hover pass ``hover_check`` (with True): the current hold point, else
    here, else the nearest such point, toward the goal first. When none passes (with False):
    without ``escape_check``, the candidate with the smallest risk bound; with it, the
    escape, the candidate whose approach and hover it ranks safest against the intruders and
    their turns (the current point unless another ``replaces`` it), never one whose approach
    leaves the airspace (here when every one would)."""
    candidates = hold_candidates(pos_enu_m, goal_enu_m, speed_mps, current)
    least, least_risk = pos_enu_m.copy(), math.inf
    for c in candidates:
        check = hover_check(c)
        if check.free:
            return c, True
        if check.risk < least_risk:
            least, least_risk = c, check.risk
    if escape_check is None:
        return least, False
    scored = [(r, c) for c in candidates if (r := escape_check(c)) is not None]
    if not scored:
        return pos_enu_m.copy(), False
    best_r, best = min(scored, key=lambda rc: rc[0].rank)
    if current is not None and scored[0][1] is current and not replaces(best_r, scored[0][0]):
        return current, False
    return best, False
