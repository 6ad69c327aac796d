"""Routes in the loop's decisions: plan, check, upload (from the ground and in the air), the
monitor of the route ahead (CRUISE, and the climb-out), and replanning from P (HOLD, DEPART,
NO_ROUTE's new plans). ``machine``'s module docstring says what each phase does.

Every upload carries the check that passed in the same decision; a failed one is retried after
growing pauses, ``mission.upload_retries`` times, and then the safe action follows
(``safe_action``). Frames: ENU metres around home; times vehicle seconds, ``mono_s`` timebase.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from companion.guidance import route_timing as rt
from companion.guidance.actions import (
    Hold,
    Notify,
    Plan,
    PlanKind,
    Result,
    SetCurrent,
    SetMode,
    Upload,
)
from companion.guidance.loop_state import Candidate, Phase, Replan, StepName
from companion.guidance.route_planning import RouteCheck
from companion.guidance.safe_action import SafeAction
from companion.mavlink.mission_items import Mission
from planner.timing import timed_legs


class Replanning(SafeAction):
    """Plan, check, upload; the monitor; replans from P."""

    # ---- the monitor ------------------------------------------------------------------------
    def tick_cruise(self) -> None:
        self.monitor()

    def monitor(self, first_leg_s: float | None = None) -> None:
        """Check the route ahead against the fresh picture; replan when it fails or a new
        intruder is predicted near it (``first_leg_s``: still climbing at the first point)."""
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
            return
        if s.mission is None:
            self.start_replan("no mission")
            return
        route = self.route_ahead(s.mission, first_leg_s)
        check = self.check(route)
        self.set(last_risk=check.risk)
        newcomer = self.newcomer_near(route)
        if check.free and newcomer is None:
            return
        self.record(
            "trigger",
            free=check.free,
            bad_leg=check.bad_leg,
            risk=check.risk,
            newcomer=newcomer,
            route_enu_m=route[0],
            mission_seq=self.obs.vehicle.mission_seq,
            mode=self.mode,
            mission_id=s.stats.mission_id,
        )
        if not check.free:
            self.start_replan(f"route risk check failed on leg {check.bad_leg}")
        else:
            self.start_replan(f"new intruder {newcomer} near the route")

    def newcomer_near(self, route: rt.Route) -> str | None:
        """A track new since the last look whose prediction passes near the route."""
        pic = self.obs.picture
        new = pic.track_ids - self.state.known_tracks
        self.set(known_tracks=pic.track_ids)
        if not new or len(route[0]) < 2:
            return None
        ts, xs = rt.positions_at(route, 50)
        for tid in sorted(new):
            means = pic.predicted_means(tid, self.obs.t_s + ts)
            if means is None:
                continue
            if np.min(np.hypot(*(means - xs).T)) < self.cfg.planning.near_route_m:
                return tid
        return None

    # ---- replanning from P ------------------------------------------------------------------
    def start_replan(self, reason: str) -> None:
        s = self.state
        if s.replan is not None:  # already replanning: another attempt of the same one
            self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
            self.plan_replan()
            return
        if s.hold_point is not None:
            point = s.hold_point.copy()
            earliest = self.obs.t_s + rt.flight_s(self.pos, point, self.speed)
        else:
            point, earliest = self.replan_point()
        hold = self.hold_needed() and s.hold_point is None
        rp = Replan(reason, self.obs.t_s, self.obs.mono_s, self.obs.report_mono_s, point,
                    earliest, held=hold or s.hold_point is not None)  # fmt: skip
        self.set(replan=rp)
        self.enter(Phase.GROUND if s.phase is Phase.GROUND else Phase.HOLD, reason)
        if hold:
            self.act(Hold(point))
        else:
            self.plan_replan()

    def replan_point(self) -> tuple[np.ndarray, float]:
        """P, and the vehicle time it can leave P at the earliest: far enough ahead that the
        vehicle, sent there, is still cruising when the new mission takes over
        (``rt.replan_point``); its own position when the approach or a hover at P fails the
        check (it stops)."""
        s = self.state
        now = self.obs.t_s
        if s.mission is None or not self.in_flight():
            return self.pos.copy(), now + self.latency_s()
        point = rt.replan_point(self.route_ahead(s.mission), self.speed, self.latency_s(),
                                self.cfg.planning.brake_decel_mps2)  # fmt: skip
        earliest = now + rt.flight_s(self.pos, point, self.speed)
        # The contingency: the approach to P and a hover there (loop.hold_check_s) pass.
        hover = self.hold_route(point, earliest + self.cfg.loop.hold_check_s, None)
        if not self.check(hover).free:
            return self.pos.copy(), now + self.latency_s()
        return point, earliest

    def plan_replan(self) -> None:
        rp = self.state.replan
        t = self.obs.t_s
        arrive = t + rt.flight_s(self.pos, rp.point_enu_m, self.speed)
        first = max(rp.earliest_s, arrive, t + self.cfg.loop.initial_latency_s * self.obs.rate)
        # Departures later than the earliest only where the vehicle waits at P (held).
        waits = self.cfg.loop.wait_options_s if rp.held else []
        epochs = [first] + [first + w for w in waits]
        self.set(replan=replace(rp, attempt_mono_s=self.obs.mono_s))
        self.act(self.plan_action("replan", rp.point_enu_m, epochs))

    def plan_action(self, kind: PlanKind, start: np.ndarray, epochs: list[float]) -> Plan:
        pic = self.obs.picture
        self.set(known_tracks=pic.track_ids)  # the plan sees them: none is "new" after it
        options = tuple((e, tuple(pic.at(e))) for e in epochs)
        seed = self.cfg.planning.seed + self.state.stats.plans
        return Plan(kind, np.asarray(start, float)[:2].copy(), options, seed)

    def tick_hold(self) -> None:
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
        elif s.replan is None:
            self.start_replan("holding")
        elif self.obs.t_s >= s.retry_at_s:
            if s.replan.held or not self.hold_needed():
                self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
                self.plan_replan()
            else:
                self.act(Hold(s.replan.point_enu_m))

    def tick_depart(self) -> None:
        s = self.state
        point = s.mission.path_enu_m[0]
        check = self.check(self.hold_route(point, s.depart_s, s.mission))
        self.set(last_risk=check.risk, known_tracks=self.obs.picture.track_ids)
        if not check.free:
            self.record("trigger", free=False, bad_leg=check.bad_leg, risk=check.risk,
                        waiting=True, mission_id=s.stats.mission_id)  # fmt: skip
            reason = f"route waiting at the replan point failed on leg {check.bad_leg}"
            self.enter(Phase.HOLD, reason)
            self.set(depart_s=None)
            self.start_replan(reason)
        elif self.obs.t_s >= s.retry_at_s:
            self.depart_if_due()

    def depart_if_due(self) -> None:
        s = self.state
        due = rt.departure_due_s(self.pos, s.mission.path_enu_m[0], s.depart_s, self.speed)
        if self.obs.t_s >= due:
            # From the speed item before P's waypoint, so the mission's speed is set again.
            seq = s.mission.resume_seq
            self.run_steps(StepName.RESUME, [SetCurrent(seq), SetMode(self.ap.auto_mode)])

    def tick_no_route(self) -> None:
        s = self.state
        if s.candidate is not None:
            self.retry_candidate()
            return
        if self.obs.t_s < s.retry_at_s:
            return
        if s.escaping and s.hold_point is not None and self.steer_escape():
            return  # plan once the vehicle is on its way
        s = self.state
        if s.replan is None:
            point = s.hold_point if s.hold_point is not None else self.pos.copy()
            held = s.hold_point is not None
            self.set(replan=Replan("no route", self.obs.t_s, self.obs.mono_s, None, point,
                                   self.obs.t_s + self.latency_s(), held=held))  # fmt: skip
        else:
            self.set(replan=replace(s.replan, attempts=s.replan.attempts + 1))
        if s.escaping and s.hold_point is not None:
            lead = self.obs.t_s + self.latency_s()
            self.set(replan=replace(self.state.replan, point_enu_m=self.escape_start(),
                                    earliest_s=lead, held=False))  # fmt: skip
        self.plan_replan()

    # ---- plans and uploads ------------------------------------------------------------------
    def on_plan(self, a: Plan, r: Result) -> None:
        self.stat(plans=self.state.stats.plans + 1)
        route = r.value
        if route is None or not route.feasible:
            self.no_route(route.reason if route is not None else (r.error or "planner failed"))
            return
        self.set(failures=0)
        legs = timed_legs(route.path_enu_m, route.times_s)
        if a.kind == "initial":
            cand = Candidate("initial", self.build(legs, takeoff=True), route.epoch_s)
        else:
            # The route's hover at P (if any) is a later departure from P.
            depart = route.epoch_s + float(np.ceil(legs[1][0] - 1e-6))
            cand = Candidate("replan", self.build(legs, takeoff=False), depart)
        check = self.candidate_check(cand)
        self.record("check", kind=a.kind, free=check.free, risk=check.risk)
        if not check.free:
            # The picture moved while planning: try again (the vehicle holds or stays down).
            self.set(retry_at_s=self.obs.t_s + self.backoff_s(1))
            return
        self.upload(cand, check)

    def retry_candidate(self) -> None:
        if self.obs.t_s >= self.state.candidate.retry_at_s:
            self.upload(self.state.candidate)

    def upload(self, cand: Candidate, check: RouteCheck | None = None) -> None:
        """Upload a candidate; ``check`` is its check in this decision, else it is checked now
        (a retry comes later, and the picture has moved)."""
        check = check or self.candidate_check(cand)
        if not check.free:
            self.set(candidate=None)
            self.record("check", kind=f"{cand.kind} retry", free=False, risk=check.risk)
            return
        self.set(candidate=replace(cand, attempts=cand.attempts + 1))
        self.act(Upload(cand.kind, cand.mission, check, self.obs.t_s))

    def on_upload(self, a: Upload, r: Result) -> None:
        cand = self.state.candidate
        if not r.ok:
            self.stat(upload_failures=self.state.stats.upload_failures + 1)
            attempts = cand.attempts if cand is not None else 1
            if cand is None or attempts > self.cfg.mission.upload_retries:
                self.set(candidate=None)
                self.record("upload_gave_up", mission_id=a.mission.mission_id, error=r.error)
                self.no_route(f"mission upload failed {attempts} times: {r.error}")
                return
            pause = self.backoff_s(attempts)
            self.set(candidate=replace(cand, retry_at_s=self.obs.t_s + pause))
            self.record("upload_retry", mission_id=a.mission.mission_id, in_s=pause)
            if not self.ap.uploads_in_place and self.flying_mission():
                # An atomic upload may have replaced the mission before its verification failed.
                self.act(Hold(self.pos.copy()))
            return
        mission = a.mission
        self.set(
            mission=mission, candidate=None, no_path_reported=False, failures=0, escaping=False
        )
        self.stat(uploads=self.state.stats.uploads + 1, mission_id=mission.mission_id)
        uploaded = f"mission {mission.mission_id} on the vehicle"
        if a.kind == "initial":
            self.enter(Phase.GROUND, uploaded)
            return
        self.replan_done(mission, cand.depart_s if cand is not None else self.obs.t_s, r)
        if self.obs.vehicle.on_ground:
            self.enter(Phase.GROUND, f"{uploaded}, on the ground")
        elif not self.state.stopped and self.state.mission_started:
            # Nothing of ours took the vehicle off its mission: in the mission mode an atomic
            # upload flies the new mission already (PX4); any other mode is the pilot's.
            self.enter(Phase.CRUISE, f"{uploaded}, flown at once")
            self.set(depart_s=None)
        else:
            # Held by us, or still in a guided take-off (the mission never started): it
            # leaves P by entering the mission mode when its departure is due.
            self.enter(Phase.DEPART, f"{uploaded}, leaving P when due")
            self.set(depart_s=cand.depart_s if cand else self.obs.t_s)
            self.depart_if_due()

    def replan_done(self, mission: Mission, depart_s: float, r: Result) -> None:
        rp = self.state.replan
        self.set(replan=None)
        if rp is None:
            return
        stats = self.state.stats
        latency_ms = 1e3 * (r.mono_s - rp.attempt_mono_s)  # plan + upload of this attempt
        since_trigger_ms = 1e3 * (r.mono_s - rp.trigger_mono_s)  # all attempts
        changes: dict[str, Any] = {
            "replans": stats.replans + 1,
            "replan_latency_ms": (*stats.replan_latency_ms, latency_ms),
        }
        report_ms = None
        if rp.report_mono_s is not None:
            report_ms = 1e3 * (r.mono_s - rp.report_mono_s)
            changes["report_to_ack_ms"] = (*stats.report_to_ack_ms, report_ms)
            changes["report_to_ack_attempts"] = (*stats.report_to_ack_attempts, rp.attempts)
        self.stat(**changes)
        measured = (r.mono_s - rp.attempt_mono_s) * self.obs.rate  # vehicle s
        old = self.state.latency_s
        self.set(latency_s=measured if old is None else 0.7 * old + 0.3 * measured)
        self.record(
            "replan",
            reason=rp.reason,
            mission_id=mission.mission_id,
            latency_ms=latency_ms,
            since_trigger_ms=since_trigger_ms,
            report_to_ack_ms=report_ms,
            attempts=rp.attempts,
            replan_point_enu_m=mission.path_enu_m[0],
            depart_s=depart_s,
            wait_s=max(depart_s - rp.earliest_s, 0.0),
        )

    # ---- holding and stopping ---------------------------------------------------------------
    def on_hold(self, a: Hold, r: Result) -> None:
        if not r.ok:
            self.set(hold_point=None, escaping=False)
            self.record("hold_failed", error=r.error, point_enu_m=a.point_enu_m)
            self.stop_in_place()
            return
        point = np.asarray(a.point_enu_m, float).copy()
        self.set(hold_point=point, stopped=True)
        rp = self.state.replan
        if rp is not None:
            self.set(replan=replace(rp, point_enu_m=point, held=True))
            if self.state.phase is Phase.HOLD and self.state.candidate is None:
                self.plan_replan()

    def on_stop_step(self, a: SetMode, r: Result) -> None:
        """A stop mode's result (``safe_action``): the next one after a refusal; stopped, a
        replan from where the vehicle stops (RTL: no replan, it is flying home)."""
        steps = self.state.steps
        if not r.ok:
            self.record("stop_mode_refused", mode=a.mode, error=r.error)
            if steps.todo:
                self.set(steps=replace(steps, todo=steps.todo[1:]))
                self.act(steps.todo[0])
                return
            self.set(steps=None)
            self.actions.append(Notify("ccrrt: cannot stop the vehicle; route ahead unsafe"))
            self.record("stop_failed", error=r.error)
            self.fail_later()
            return
        self.set(steps=None, stopped=True)
        self.record("stopped", mode=a.mode)
        if a.mode == self.ap.rtl_mode:
            self.actions.append(Notify("ccrrt: route unsafe, cannot hold: RTL"))
            self.enter(Phase.NO_ROUTE, f"cannot hold: {a.mode}")
            self.set(hold_point=None, escaping=False)
            return
        # Stopped where it is, after its braking distance: replan from there.
        point = self.pos + self.brake_distance_m() * self.heading()
        self.set(hold_point=point)
        rp = self.state.replan
        if rp is not None:
            self.set(replan=replace(rp, point_enu_m=point, held=True))
            self.plan_replan()

    def brake_distance_m(self) -> float:
        """Metres the vehicle needs to stop from its speed now."""
        return rt.brake_distance_m(self.obs.vehicle.speed_mps, self.cfg.planning.brake_decel_mps2)

    def heading(self) -> np.ndarray:
        """Where the vehicle flies (a unit vector along its route; zero without a mission)."""
        mission = self.state.mission
        if mission is None:
            return np.zeros(2)
        return rt.heading(self.route_ahead(mission))
