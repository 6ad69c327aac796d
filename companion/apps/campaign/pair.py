"""One encounter pair: drawn, flown unequipped and equipped, measured into one flat record.

``fly_pair(i, models)`` is the campaign's unit of work (one Ray task): encounter ``i`` of the
campaign uses model ``models[i % len(models)]`` and encounter id ``i`` (the sampler's seed with
the model's name, placed against ``flights.MISSION``), and the sim's seed ``i``; the same ``i``
gives the same record on any machine (lock-step, seeded), apart from the cost fields
(``COST_FIELDS``).
"""

from __future__ import annotations

import os
import platform
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

from companion.apps.campaign import metrics as mx
from companion.apps.campaign.flights import (
    GOAL_ENU_M,
    MISSION,
    Flight,
    fly_equipped,
    fly_unequipped,
    reach_m,
    write_traffic,
)
from companion.config import CompanionConfig
from sitl_tests.sim.encounters import Encounter, sample_encounter

MODELS = ("rotorcraft", "fwse")
# Where and at what cost (the rest is the same anywhere). The grants are a cost: how many
# synchronisations a flight needed depends on when replies happened to come (lockstep.py).
COST_FIELDS = ("wall_s", "cpu_s", "node", "pid", "ray_node", "uneq_wall_s", "uneq_cpu_s",
               "eq_wall_s", "eq_cpu_s", "uneq_grants", "eq_grants")  # fmt: skip


def encounter_of(i: int, models: tuple[str, ...] = MODELS) -> tuple[int, str]:
    """(encounter id, model) of the campaign's encounter ``i``."""
    return i, models[i % len(models)]


def flight_fields(prefix: str, fl: Flight, cfg: CompanionConfig) -> dict[str, Any]:
    t, own, armed, intruders = mx.truth_arrays(fl.truth)
    radius = cfg.planning.protected_radius_m
    seps = [s for s in (mx.separation(t, own, p, armed, radius) for p in intruders.values()) if s]
    closest = min(seps, key=lambda s: s.hmd_m, default=None)
    at_goal = mx.goal_time_s(t, own, GOAL_ENU_M, reach_m(cfg))
    took_off = next((float(t[k]) for k in range(len(t)) if armed[k] and own[k, 2] > 0.5), None)
    out = {
        "hmd_m": closest.hmd_m if closest else None,
        "vmd_m": closest.vmd_m if closest else None,
        "t_cpa_s": closest.t_s if closest else None,
        "nmac": any(s.nmac for s in seps),
        "lowc": any(s.lowc for s in seps),
        "loss_radius": any(s.loss_radius for s in seps),
        "reached": at_goal is not None,
        "ready_s": fl.ready_s,
        "takeoff_s": took_off,
        "goal_s": at_goal,
        "time_s": at_goal - fl.ready_s if at_goal is not None and fl.ready_s is not None else None,
        "flown_m": mx.flown_m(own, armed),
        "sim_s": float(t[-1]) if len(t) else 0.0,
        "grants": fl.stats.get("grants"),
        "wall_s": fl.wall_s,
        "cpu_s": fl.cpu_s,
    }
    return {f"{prefix}_{k}": v for k, v in out.items()}


def _outcome(reached: bool, no_path: int) -> str:
    if reached:
        return "reached" if no_path == 0 else "reached after a safe action"
    return "no route" if no_path else "not reached"


def record(enc: Encounter, un: Flight, eq: Flight, cfg: CompanionConfig) -> dict[str, Any]:
    """The flat record of one pair (README, "Encounter campaigns")."""
    rec: dict[str, Any] = {
        "i": enc.encounter_id, "model": enc.model, "emitter_type": enc.emitter_type,
        "weight": enc.weight, **{f"w_{k}": v for k, v in enc.weights.items()},
        "target_t_s": enc.target.t_s, "target_hmd_m": enc.target.hmd_m,
        "target_vmd_m": enc.target.vmd_m, "realised_t_s": enc.realised.t_s,
        "realised_hmd_m": enc.realised.hmd_m, "realised_vmd_m": enc.realised.vmd_m,
        "course_rel_deg": enc.course_rel_deg,
        "intruder_speed_mps": float(enc.initial_values["v"]) * 0.514444,
        "intruder_alt_ft": float(enc.initial_values["L"]),
    }  # fmt: skip
    rec |= flight_fields("uneq", un, cfg) | flight_fields("eq", eq, cfg)
    st = eq.stats
    safe = sorted({e.get("action", "") for e in eq.events if e["event"] == "no_path"})
    rec |= {
        "eq_replans": st["replans"], "eq_uploads": st["uploads"], "eq_plans": st["plans"],
        "eq_upload_failures": st["upload_failures"], "eq_no_path": st["no_path"],
        "eq_no_route_s": mx.no_route_s(eq.events), "eq_safe_actions": ",".join(safe),
        "eq_audit_passed": st["audit"]["passed"], "eq_audit_failed": st["audit"]["failed"],
        "eq_audit_refused": st["audit"]["refused"],
        "eq_outcome": _outcome(rec["eq_reached"], st["no_path"]),
    }  # fmt: skip
    both = rec["eq_time_s"] is not None and rec["uneq_time_s"]
    rec["time_ratio"] = rec["eq_time_s"] / rec["uneq_time_s"] if both else None
    rec["extra_time_s"] = rec["eq_time_s"] - rec["uneq_time_s"] if both else None
    flown = rec["eq_reached"] and rec["uneq_flown_m"] > 0
    rec["stretch"] = rec["eq_flown_m"] / rec["uneq_flown_m"] if flown else None
    return rec


def fly_pair(i: int, models: tuple[str, ...] = MODELS, cfg: CompanionConfig | None = None,
             max_s: float = 400.0) -> dict[str, Any]:  # fmt: skip
    """Draw the campaign's encounter ``i`` and fly it unequipped, then equipped (module
    docstring); the record with this task's cost (wall and CPU seconds of this process)."""
    cfg = cfg or CompanionConfig()
    wall0 = time.monotonic()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    eid, model = encounter_of(i, models)
    enc = sample_encounter(eid, model, MISSION)
    with tempfile.TemporaryDirectory(prefix=f"ccrrt-enc{i}-") as tmp:
        wd = Path(tmp)
        traffic = write_traffic(enc, wd)
        after = float(enc.intruder.t_s[-1]) + 2.0  # the intruder's last second, from take-off
        un = fly_unequipped(traffic, cfg, eid, wd, max_s, after)
        eq = fly_equipped(traffic, cfg, eid, wd, max_s, after)
    rec = record(enc, un, eq, cfg)
    ru = resource.getrusage(resource.RUSAGE_SELF)
    rec |= {"wall_s": time.monotonic() - wall0,
            "cpu_s": ru.ru_utime + ru.ru_stime - ru0.ru_utime - ru0.ru_stime,
            "node": platform.node(), "pid": os.getpid()}  # fmt: skip
    return rec
