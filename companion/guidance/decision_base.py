"""What every rule of the loop's decisions stands on: one call of ``machine.decide`` as it
goes (the state as it evolves, the actions gathered), the one way the phase changes
(``enter``), and the vehicle, route and check as the rules see them now.

The rules build on it in turn, each using only what comes before it: ``safe_action`` (no
route, stopping), ``replanning`` (plan, check, upload; the monitor; replans from P), ``takeoff``
(settling, the ground, the take-off), and ``machine._Decision`` (the results and ticks handed to
them). Routes and their times come from ``route_timing`` (pure functions). Frames: ENU metres
around home; times vehicle seconds (``Observation.t_s``), except ``mono_s`` (the timebase).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from companion.guidance import route_timing as rt
from companion.guidance.actions import Action, IoAction, Record
from companion.guidance.loop_state import (
    Candidate,
    Context,
    LoopState,
    Observation,
    Phase,
    StepName,
    Steps,
)
from companion.guidance.route_planning import RouteCheck, check_route
from companion.mavlink.mission_items import Mission, build_mission


class DecisionBase:
    """One call of ``decide``: the state as it evolves and the actions gathered."""

    def __init__(self, state: LoopState, obs: Observation, ctx: Context) -> None:
        self.state = state
        self.obs = obs
        self.ctx = ctx
        self.cfg = ctx.cfg
        self.ap = ctx.autopilot
        self.actions: list[Action] = []

    # ---- the state and the actions ---------------------------------------------------------
    def set(self, **changes: Any) -> None:
        """Change fields of the state (never the phase: ``enter``)."""
        if "phase" in changes:
            raise ValueError("the phase changes only through enter(), which records why")
        self.state = replace(self.state, **changes)

    def enter(self, phase: Phase, why: str) -> None:
        """Change the phase: the one place it changes. Each change is recorded ("phase": from,
        to, why); entering the phase the loop is in changes nothing."""
        old = self.state.phase
        if phase is old:
            return
        self.record("phase", **{"from": old.value, "to": phase.value, "why": why})
        self.state = replace(self.state, phase=phase)

    def stat(self, **changes: Any) -> None:
        self.set(stats=replace(self.state.stats, **changes))

    def record(self, event: str, **fields: Any) -> None:
        self.actions.append(Record(event, fields))

    def act(self, action: IoAction) -> None:
        """Ask for one I/O action; its result comes in the next observation."""
        self.actions.append(action)
        self.set(pending=action)

    def run_steps(self, name: StepName, steps: list[IoAction]) -> None:
        """Start a command sequence; each next one is sent when the previous succeeded."""
        self.set(steps=Steps(name, tuple(steps[1:])))
        self.act(steps[0])

    def fail_later(self) -> None:
        """A step failed: the next attempt after a growing pause."""
        n = self.state.failures + 1
        self.set(failures=n, retry_at_s=self.obs.t_s + self.backoff_s(n))

    def backoff_s(self, attempt: int) -> float:
        """Pause (vehicle s) after the ``attempt``-th failure in a row: 1, 2, 4 ... 16 x the
        configured first pause, at most 16 s."""
        return min(self.cfg.loop.retry_pause_s * 2.0 ** max(attempt - 1, 0), 16.0)

    # ---- the vehicle as the rules see it ---------------------------------------------------
    @property
    def pos(self) -> np.ndarray:
        """The vehicle's horizontal position (ENU m)."""
        return self.obs.vehicle.pos_enu_m[:2]

    @property
    def speed(self) -> float:
        """The cruise speed (m/s): what routes are flown and timed at."""
        return self.cfg.planning.cruise_speed_mps

    @property
    def mode(self) -> str:
        """The vehicle's mode: the last accepted mode change until a newer heartbeat (the
        telemetry in hand may predate a change this loop made a moment ago)."""
        set_ = self.state.mode_set
        if set_ is not None and set_[1] > self.obs.vehicle.mode_mono_s:
            return set_[0]
        return self.obs.vehicle.mode

    def in_flight(self) -> bool:
        v = self.obs.vehicle
        return v.armed and not v.on_ground

    def flying_mission(self) -> bool:
        return self.in_flight() and self.mode == self.ap.auto_mode

    def hold_needed(self) -> bool:
        """A half-written mission could steer the vehicle (in flight, mission mode, in place)."""
        return self.flying_mission() and self.ap.uploads_in_place

    def at_goal(self) -> bool:
        reach = self.cfg.planning.goal_radius_m + self.cfg.mission.acceptance_radius_m + 1.0
        return float(np.hypot(*(self.pos - self.ctx.goal_enu_m))) <= reach

    def latency_s(self) -> float:
        """Vehicle seconds from a trigger until a new mission can steer (as measured)."""
        if self.state.latency_s is not None:
            return self.state.latency_s
        return self.cfg.loop.initial_latency_s * self.obs.rate

    def climb_s(self) -> float:
        """Vehicle seconds until the vehicle (on the ground or climbing) is at route altitude."""
        alt = float(self.obs.vehicle.pos_enu_m[2])
        return rt.climb_s(alt, self.cfg.planning.alt_rel_m, self.cfg.mission.takeoff_climb_mps)

    def takeoff_lead_s(self) -> float:
        """Vehicle seconds from now until a vehicle on the ground (or climbing) could leave
        its first point at route altitude: the first replan latency and the climb."""
        return self.cfg.loop.initial_latency_s * self.obs.rate + self.climb_s()

    def note_vertex(self) -> None:
        """Remember when the vehicle arrived at the vertex of the mission it flies to, if it
        holds there (what is left of a hold is what the rest of the route depends on)."""
        m, v = self.state.mission, self.obs.vehicle
        if m is None or v.mission_seq < 0 or not self.flying_mission():
            return
        k = m.target_vertex(v.mission_seq)
        if m.hold_at(k) <= 0.0:
            return
        near = float(np.hypot(*(m.path_enu_m[k] - self.pos))) <= (
            self.cfg.mission.acceptance_radius_m + 1.0
        )
        held = self.state.at_vertex
        if near and (held is None or held[:2] != (m.mission_id, k)):
            self.set(at_vertex=(m.mission_id, k, self.obs.t_s))

    # ---- routes as flown from now, and their checks ----------------------------------------
    def route_ahead(self, mission: Mission, first_leg_s: float | None = None) -> rt.Route:
        """The rest of ``mission`` as the vehicle flies it from now (``rt.mission_route``)."""
        seq = self.obs.vehicle.mission_seq
        return rt.mission_route(mission, self.pos, seq, self.obs.t_s, self.state.at_vertex,
                                first_leg_s)  # fmt: skip

    def hold_route(self, point: np.ndarray, depart_s: float, mission: Mission | None) -> rt.Route:
        """To ``point``, a hover there until ``depart_s`` (vehicle time), then the mission."""
        return rt.hold_route(self.pos, point, self.speed, self.obs.t_s, depart_s, mission)

    def check(self, route: rt.Route) -> RouteCheck:
        """Check a route flown from now against the picture now (risk and airspace)."""
        obstacles = self.obs.picture.at(self.obs.t_s)
        points, times_rel_s = route
        return check_route(points, times_rel_s, obstacles, self.cfg.planning, self.ctx.airspace)

    def hover_check(self, point: np.ndarray) -> RouteCheck:
        """The straight approach from here to ``point`` at cruise speed and a hover of
        ``loop.hold_check_s`` there, checked (a hold point's or a rally point's)."""
        return self.check(rt.hover_route(self.pos, point, self.speed, self.cfg.loop.hold_check_s))

    def candidate_check(self, cand: Candidate) -> RouteCheck:
        """A mission about to be uploaded, checked as it would be flown from now."""
        return self.check(rt.candidate_route(
            cand.kind == "initial", cand.mission, cand.depart_s, self.pos, self.speed,
            self.obs.t_s, self.takeoff_lead_s(),
        ))  # fmt: skip

    def build(self, legs: tuple[np.ndarray, np.ndarray, np.ndarray], takeoff: bool) -> Mission:
        """The mission of a planned route's ``timed_legs`` (vertices, holds, leg speeds). A
        replan's hold at its first point (P) is not in the mission: the vehicle waits at P in
        the DEPART phase (``Candidate.depart_s``)."""
        p, m = self.cfg.planning, self.cfg.mission
        vertices, holds, speeds = legs[0], legs[1].copy(), legs[2]
        if not takeoff:
            holds[0] = 0.0
        return build_mission(
            vertices,
            self.ctx.frame,
            self.ctx.home_lla,
            p.alt_rel_m,
            p.cruise_speed_mps,
            m.acceptance_radius_m,
            m.final_action,
            self.ap.flavor,
            takeoff,
            mission_id=self.state.stats.mission_id + 1,
            holds_s=holds,
            leg_speeds_mps=speeds,
        )
