"""From the ground into the air in the loop's decisions: SETTLING (the traffic picture fills),
GROUND (plan, check, upload; arm only when the route passes again), TAKEOFF (arm, take off,
the mission mode once off the ground, the climb-out monitored as a cruise), and a take-off that
does not leave the ground. ``machine``'s module docstring says what each phase does.
"""

from __future__ import annotations

from companion.guidance import route_timing as rt
from companion.guidance.actions import Arm, Disarm, IoAction, SetCurrent, SetMode, Takeoff
from companion.guidance.loop_state import Phase, StepName
from companion.guidance.replanning import Replanning

ARMED_SHOWN_S = 3.0
"""Vehicle seconds a HEARTBEAT (1 Hz) is given to show the vehicle armed after a take-off."""


class TakeoffRules(Replanning):
    """SETTLING, GROUND and TAKEOFF."""

    def tick_settling(self) -> None:
        if self.in_flight():
            self.enter(Phase.CRUISE, "flying at the start")
            self.set(mission_started=True)  # started in flight: plan now
            self.start_replan("first plan, in flight")
            return
        if self.obs.t_s >= self.ctx.streams_requested_s + self.cfg.loop.settle_s:
            self.enter(Phase.GROUND, "settled: the traffic picture is in")
            self.tick_ground()

    def tick_ground(self) -> None:
        s, v = self.state, self.obs.vehicle
        if self.in_flight():  # the pilot took off
            self.enter(Phase.TAKEOFF if s.mission is not None else Phase.CRUISE,
                       "in the air: taken off by the pilot")  # fmt: skip
            self.set(mission_started=v.mode == self.ap.auto_mode)
            return
        if self.obs.t_s < s.retry_at_s:
            return
        if s.candidate is not None:
            if self.obs.t_s >= s.candidate.retry_at_s:
                self.upload(s.candidate)
            return
        if s.mission is not None:
            check = self.check(rt.ground_route(s.mission, self.pos, self.takeoff_lead_s()))
            self.set(last_risk=check.risk)
            if check.free:
                if self.ctx.fly and not v.armed and not self.ctx.airspace_pending:
                    self.start_flight()
                return
            self.record("trigger", free=False, bad_leg=check.bad_leg, risk=check.risk,
                        ground=True)  # fmt: skip
        if v.armed and self.ctx.fly:  # armed without a checked route: never wait armed
            self.act(Disarm())
            return
        lead = self.takeoff_lead_s()
        self.act(self.plan_action("initial", self.pos.copy(), [self.obs.t_s + lead]))

    def start_flight(self) -> None:
        """Arm in an armable mode, then take off (module docstring)."""
        steps: list[IoAction] = []
        if self.ap.arm_mode and self.mode != self.ap.arm_mode:
            steps.append(SetMode(self.ap.arm_mode))
        steps.append(Arm())
        if self.ap.guided_takeoff:
            steps.append(Takeoff(self.cfg.planning.alt_rel_m))
        else:
            steps += [SetCurrent(self.state.mission.items[self.ap.first_seq].seq),
                      SetMode(self.ap.auto_mode)]  # fmt: skip
        self.run_steps(StepName.START, steps)

    def started(self) -> None:
        """The start's steps succeeded: armed, and the take-off is under way."""
        self.enter(Phase.TAKEOFF, "armed, taking off")
        self.set(takeoff_t_s=self.obs.t_s, mission_started=not self.ap.guided_takeoff)
        self.record("takeoff", guided=self.ap.guided_takeoff)

    def tick_takeoff(self) -> None:
        s, v = self.state, self.obs.vehicle
        if not s.mission_started:
            if v.pos_enu_m[2] > self.cfg.mission.takeoff_mission_alt_m:
                if self.obs.t_s >= s.retry_at_s:
                    seq = s.mission.items[self.ap.first_seq].seq
                    self.run_steps(StepName.MISSION, [SetCurrent(seq), SetMode(self.ap.auto_mode)])
                    return
        if v.pos_enu_m[2] >= 0.9 * self.cfg.planning.alt_rel_m and s.mission_started:
            self.enter(Phase.CRUISE, "at route altitude, flying the mission")
            self.monitor()
            return
        self.monitor(first_leg_s=self.climb_s())

    def takeoff_failed(self) -> bool:
        """Still on the ground after the take-off: disarmed (or never shown armed) after
        ``ARMED_SHOWN_S``, or still down after ``loop.takeoff_timeout_s``: back to GROUND, a
        retry after a pause (disarming the vehicle if it is armed)."""
        s, v = self.state, self.obs.vehicle
        started = s.takeoff_t_s if s.takeoff_t_s is not None else self.obs.t_s
        since = self.obs.t_s - started
        if not ((not v.armed and since > ARMED_SHOWN_S) or since > self.cfg.loop.takeoff_timeout_s):
            return False
        # It did not leave the ground (refused, or disarmed itself): retry later.
        self.record("takeoff_failed", armed=v.armed)
        self.enter(Phase.GROUND, "the take-off did not leave the ground")
        self.set(mission_started=False)
        self.fail_later()
        if v.armed:
            self.act(Disarm())
        return True
