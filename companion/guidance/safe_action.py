"""The loop's safe action when no checked route exists (``loop.no_path_action``: hold at a
point whose approach and a hover pass the check, fly to a rally point that does, or RTL), and
stopping the vehicle when a hold is refused (``Autopilot.stop_modes``).

``hold_point`` and ``rally_point`` are pure: they take the candidates and a check of the
approach and hover (``DecisionBase.hover_check``). Frames: ENU metres around home.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import replace

import numpy as np

from companion.guidance.actions import Hold, Notify, SetMode
from companion.guidance.decision_base import DecisionBase
from companion.guidance.loop_state import Phase, StepName
from companion.guidance.route_planning import RouteCheck

HoverCheck = Callable[[np.ndarray], RouteCheck]
"""The check of the straight approach to a point and a hover there (ENU m -> RouteCheck)."""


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
                self.set(hold_point=None, replan=None)
                self.run_steps(StepName.STOP, [SetMode(self.ap.rtl_mode)])
            return
        point = None
        if action == "rally":
            point = rally_point(self.pos, self.ctx.airspace.rally_enu_m, s.hold_point,
                                self.hover_check)  # fmt: skip
        if point is not None:
            safe = True
        else:
            point, safe = hold_point(self.pos, self.ctx.goal_enu_m, self.speed, s.hold_point,
                                     self.hover_check)  # fmt: skip
            action = "hold"
        self.record("no_path", reason=reason, action=action, hold_point_enu_m=point,
                    hold_checked=safe)  # fmt: skip
        if s.hold_point is None or not np.allclose(point, s.hold_point):
            if self.state.replan is not None:
                self.set(replan=replace(self.state.replan, point_enu_m=point, held=False))
            self.act(Hold(point))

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
    for dist in (10.0 * speed_mps, 20.0 * speed_mps, 40.0 * speed_mps):
        for k in turns:
            ang = to_goal + k * math.pi / 8
            candidates.append(pos_enu_m + dist * np.array([math.cos(ang), math.sin(ang)]))
    return candidates


def hold_point(
    pos_enu_m: np.ndarray,
    goal_enu_m: np.ndarray,
    speed_mps: float,
    current: np.ndarray | None,
    hover_check: HoverCheck,
) -> tuple[np.ndarray, bool]:
    """Where to hold while no route to the goal exists: the first of ``hold_candidates``
    whose approach and hover pass ``hover_check`` (with True): the current hold point, else
    here, else the nearest such point, toward the goal first. When none passes, the candidate
    with the smallest risk bound (with False)."""
    best, best_risk = pos_enu_m.copy(), math.inf
    for c in hold_candidates(pos_enu_m, goal_enu_m, speed_mps, current):
        check = hover_check(c)
        if check.free:
            return c, True
        if check.risk < best_risk:
            best, best_risk = c, check.risk
    return best, False
