"""`ccrrt campaign` (companion/apps/campaign/): encounter pairs on a two-node Ray cluster give
the records a single process gives for the same encounters, and a pair's flights are what the
campaign says they are.

The cluster is Ray's own test utility (``ray.cluster_utils.Cluster``: a head and a second node
of one CPU each, on this machine's loopback, stopped by the test); the test is skipped, saying
why, when Ray is not installed or cannot start. Lock-step flights are repeatable
(``sitl_tests/sim/lockstep.py``), so every field but the cost ones (``pair.COST_FIELDS``) must
be equal, floats to the last bit.
"""

from __future__ import annotations

import os

import pytest

# Ray's own switch for clusters on one machine: every node (and this driver) on 127.0.0.1, not
# the machine's address. Read when Ray is imported, so set first.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

from companion.apps.campaign import engine
from companion.apps.campaign.pair import COST_FIELDS, MODELS
from companion.config import CompanionConfig

IDS = [0, 1]  # one rotorcraft, one fixed-wing encounter


def _cluster():
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[campaign]')")
    from ray.cluster_utils import Cluster

    try:
        node = {"num_cpus": 1, "include_dashboard": False}
        cluster = Cluster(initialize_head=True, head_node_args=node)
        cluster.add_node(**node)
        cluster.wait_for_nodes()
    except Exception as exc:  # a machine where Ray cannot start its processes
        pytest.skip(f"Ray cannot start a local cluster here: {exc!r}")
    return ray, cluster


def test_a_two_node_ray_cluster_gives_the_records_of_a_single_process(tmp_path):
    cfg = CompanionConfig()
    ray, cluster = _cluster()
    try:
        on_ray = tmp_path / "ray"
        on_ray.mkdir()
        failed = engine.run_on_ray(on_ray, IDS, MODELS, cfg, 400.0, address=cluster.address)
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
    assert failed == 0
    here = tmp_path / "here"
    here.mkdir()
    assert engine.run_in_process(here, IDS, MODELS, cfg, 400.0) == 0
    a = {r["i"]: r for r in engine.read_results(on_ray)}
    b = {r["i"]: r for r in engine.read_results(here)}
    assert sorted(a) == sorted(b) == IDS
    assert len({r["ray_node"] for r in a.values()}) == 2  # both nodes flew one
    for i in IDS:
        ra = {k: v for k, v in a[i].items() if k not in COST_FIELDS}
        rb = {k: v for k, v in b[i].items() if k not in COST_FIELDS}
        assert ra == rb, {k: (ra[k], rb.get(k)) for k in ra if ra[k] != rb.get(k)}
    rotorcraft, fixed_wing = b[0], b[1]
    assert (rotorcraft["model"], rotorcraft["emitter_type"]) == ("rotorcraft", 7)
    assert (fixed_wing["model"], fixed_wing["emitter_type"]) == ("fwse", 1)
    for r in b.values():
        # both flew the mission; the straight one as the pairing placed the intruder (within the
        # flown mission's lag on StraightMission's timing), the companion's audited
        assert (
            r["uneq_reached"] and r["eq_reached"] and r["uneq_flown_m"] == pytest.approx(800, abs=5)
        )
        assert abs(r["uneq_hmd_m"] - r["realised_hmd_m"]) < 100.0
        assert r["eq_audit_failed"] == 0 and r["eq_audit_passed"] == r["eq_uploads"] >= 1
