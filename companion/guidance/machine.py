"""The replanning loop's decisions, as a pure state machine: ``decide(state, obs, ctx)``.

``decide`` takes the loop's state, an observation (vehicle time, telemetry, the traffic picture,
the results of the actions it asked for last) and the run's fixed context, and returns the new
state and the actions to take. It does no I/O and reads no clock: the runner
(``companion.guidance.runner``) turns actions into MAVLink, planning and log lines, and feeds
their results back in the next observation, at once. Times are vehicle seconds (``obs.t_s``);
positions ENU metres around home.

Phases:

* ``SETTLING``: on the ground, waiting ``loop.settle_s`` after the traffic streams were asked
  for, so that the first route sees the traffic that is there.
* ``GROUND``: on the ground. Plan, check, upload directly (nothing flies the mission, so nothing
  needs holding), verify. With ``fly``: check the route again as if taking off now and arm only
  if it passes; any refusal after arming disarms at once (the vehicle is never left armed on
  the ground waiting). Without a route: report, stay disarmed, retry with growing pauses.
* ``TAKEOFF``: armed and climbing (ArduCopter: a GUIDED take-off, then the mission mode once
  off the ground; PX4: the mission's own take-off). The route, climb-out included, is checked
  every tick as in a cruise.
* ``CRUISE``: flying a verified mission. Every tick the route ahead is checked against the
  fresh picture; a failure, or a new intruder predicted near the route, starts a replan.
* ``HOLD``: replanning in flight. Where a half-written mission could steer the vehicle (in the
  air, in the mission mode, on an autopilot that writes uploads in place: ArduPilot) the
  vehicle is first sent to hold at P, a point ahead on its route reached after the replan
  latency and its braking distance, and no upload starts before the hold is accepted. A
  refused hold falls back to the autopilot's other ways of stopping (``Autopilot.stop_modes``),
  and is reported when none works. PX4 replaces a mission only once the whole new one has
  arrived, so there the vehicle flies on toward P while the new mission uploads.
* ``DEPART``: a verified new mission waits at P until its checked departure time (the route
  is re-checked every tick meanwhile); then the mission resumes at P.
* ``NO_ROUTE``: no checked route: the safe action (hold at a point whose approach and a hover
  pass the check, or RTL), reported once, and a new plan every tick.
* ``LANDING``: at the goal, the final action under way; ``DONE`` once landed (at once for
  loiter and RTL), or when the vehicle landed or was disarmed elsewhere.

Every upload carries the check that passed in the same decision. A failed upload is retried
after growing pauses, ``mission.upload_retries`` times, and then the safe action follows. Every
change of phase is recorded with its reason (a "phase" record: from, to, why).

Where it is written: the values in ``loop_state`` (phases, context, observation, state) and
``actions`` (what ``decide`` asks for, ``Result``); routes and their times in ``route_timing``
(pure functions); the rules in layers, each using only those before it: ``decision_base``
(one decision's bookkeeping, ``enter``: the one place the phase changes, recording why, and
the checks), ``safe_action``, ``replanning``, ``takeoff``, and ``_Decision`` here (results and
ticks handed to them).
"""

from __future__ import annotations

from dataclasses import replace

from companion.guidance import route_timing as rt
from companion.guidance.actions import (
    Action,
    Arm,
    Disarm,
    Hold,
    IoAction,
    Notify,
    Plan,
    PlanKind,
    Record,
    Result,
    SetCurrent,
    SetMode,
    Takeoff,
    Upload,
)
from companion.guidance.loop_state import (
    AUTOPILOTS,
    Autopilot,
    Candidate,
    Context,
    LoopState,
    Observation,
    Phase,
    Replan,
    Stats,
    StepName,
    Steps,
    VehicleView,
    initial_state,
)
from companion.guidance.takeoff import TakeoffRules

__all__ = [
    "AUTOPILOTS",
    "Action",
    "Arm",
    "Autopilot",
    "Candidate",
    "Context",
    "Disarm",
    "Hold",
    "IoAction",
    "LoopState",
    "Notify",
    "Observation",
    "Phase",
    "Plan",
    "PlanKind",
    "Record",
    "Replan",
    "Result",
    "SetCurrent",
    "SetMode",
    "Stats",
    "StepName",
    "Steps",
    "Takeoff",
    "Upload",
    "VehicleView",
    "decide",
    "initial_state",
    "leave_actions",
    "wake_at_s",
]


def wake_at_s(state: LoopState, obs: Observation, ctx: Context) -> float | None:
    """Vehicle time of the next decision that is due by time alone (a departure, a retry)."""
    times = [state.retry_at_s]
    if state.candidate is not None:
        times.append(state.candidate.retry_at_s)
    if state.phase is Phase.DEPART and state.mission is not None and state.depart_s is not None:
        p = state.mission.path_enu_m[0]
        speed = ctx.cfg.planning.cruise_speed_mps
        times.append(rt.departure_due_s(obs.vehicle.pos_enu_m[:2], p, state.depart_s, speed))
    if state.phase is Phase.SETTLING:
        times.append(ctx.streams_requested_s + ctx.cfg.loop.settle_s)
    future = [t for t in times if t > obs.t_s]
    return min(future) if future else None


def leave_actions(state: LoopState, obs: Observation) -> tuple[list[Hold | Disarm], str]:
    """What the companion does to the vehicle when it is stopped (SIGINT, SIGTERM), and what
    that leaves it doing (README, "Stopping the companion"): armed by the companion and still
    on the ground, it is disarmed; in flight on a mission of ours, it holds where it is (the
    route ahead is checked no more); held, stopped or landing by our doing, or the pilot's,
    it is left as it is. One try each: the process ends within 2 s."""
    v = obs.vehicle
    if not v.armed:
        return [], "disarmed (mission on the vehicle kept)"
    if v.on_ground:
        if state.armed_by_us:
            return [Disarm()], "disarmed on the ground (armed by the companion)"
        return [], "armed on the ground, as it was armed by someone else"
    if state.phase in (Phase.LANDING, Phase.DONE):
        return [], "flying its final action at the goal"
    if state.stopped:
        return [], "holding (or returning) where the companion had sent it"
    return [Hold(v.pos_enu_m[:2].copy())], "holding where it was"


# ---------------------------------------------------------------------------- the decision


def decide(state: LoopState, obs: Observation, ctx: Context) -> tuple[LoopState, list[Action]]:
    """The loop's next state and actions (module docstring)."""
    d = _Decision(state, obs, ctx)
    d.note_vertex()
    for result in obs.results:
        d.on_result(result)
    if not obs.results:  # a tick: the periodic look (results continue their own flow)
        d.on_tick()
    return d.state, d.actions


class _Decision(TakeoffRules):
    """One call of ``decide``: each result handed to the rule it answers, each tick to its
    phase's rule (``tick_<phase>``), landing and the end of the flight."""

    # ---- results ---------------------------------------------------------------------------
    def on_result(self, r: Result) -> None:
        self.set(pending=None)
        a = r.action
        if isinstance(a, SetMode) and r.ok:
            self.set(mode_set=(a.mode, r.mono_s))
        if isinstance(a, Arm | Disarm) and r.ok:
            self.set(armed_by_us=isinstance(a, Arm))
        if isinstance(a, Plan):
            self.on_plan(a, r)
        elif isinstance(a, Upload):
            self.on_upload(a, r)
        elif isinstance(a, Hold):
            self.on_hold(a, r)
        elif self.state.steps is not None:
            self.on_step(a, r)
        elif isinstance(a, Disarm):
            self.record("disarm", ok=r.ok, error=r.error)

    def on_step(self, a: IoAction, r: Result) -> None:
        steps = replace(self.state.steps, done=(*self.state.steps.done, a))
        self.set(steps=steps)
        if steps.name is StepName.STOP:
            self.on_stop_step(a, r)
            return
        if not r.ok:
            self.set(steps=None)
            self.record(f"{steps.name.value}_refused", step=type(a).__name__, error=r.error)
            self.fail_later()
            armed_by_us = any(isinstance(x, Arm) for x in steps.done[:-1])
            n = self.state.failures
            if steps.name is StepName.START and (armed_by_us or self.obs.vehicle.armed):
                self.act(Disarm())  # never left armed on the ground, waiting
            elif steps.name is not StepName.START and n > self.cfg.mission.upload_retries:
                self.no_route(f"{steps.name.value} refused {n} times: {r.error}")
            return
        if steps.todo:
            self.set(steps=replace(steps, todo=steps.todo[1:]))
            self.act(steps.todo[0])
            return
        self.set(steps=None, failures=0)
        if steps.name is StepName.START:
            self.started()
        elif steps.name is StepName.MISSION:
            self.set(mission_started=True)
            self.record("mission_started", mission_id=self.state.stats.mission_id)
        elif steps.name is StepName.RESUME:
            self.enter(Phase.CRUISE, "left the replan point on the new mission")
            self.set(
                depart_s=None, hold_point=None, escaping=False, stopped=False, mission_started=True
            )
            self.record("depart", mission_id=self.state.stats.mission_id)

    # ---- ticks -------------------------------------------------------------------------------
    def on_tick(self) -> None:
        s, v = self.state, self.obs.vehicle
        if not v.alive:
            return
        phase = s.phase
        if phase is Phase.TAKEOFF and v.on_ground:
            if self.takeoff_failed():
                return
        elif phase in (Phase.CRUISE, Phase.HOLD, Phase.DEPART, Phase.NO_ROUTE):
            if not v.armed or v.on_ground:
                # Landed or disarmed away from the goal, not by the companion: the flight ends.
                self.record("landed_before_goal", phase=phase.value, position_enu_m=self.pos)
                self.enter(Phase.DONE, "landed or disarmed away from the goal")
                return
        if phase in (Phase.TAKEOFF, Phase.CRUISE, Phase.DEPART, Phase.NO_ROUTE):
            if s.mission is not None and s.mission_started and self.at_goal():
                self.reached_goal()
                return
        getattr(self, f"tick_{phase.value}")()

    def reached_goal(self) -> None:
        if not self.state.stats.reached_goal:
            self.record("goal_reached", position_enu_m=self.pos)
        self.stat(reached_goal=True)
        final = self.cfg.mission.final_action
        self.enter(Phase.LANDING if final == "land" else Phase.DONE, f"at the goal: {final}")
        self.set(replan=None, candidate=None)

    def tick_landing(self) -> None:
        if self.obs.vehicle.on_ground:
            self.enter(Phase.DONE, "landed at the goal")

    def tick_done(self) -> None:
        pass
