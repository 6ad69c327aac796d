"""What the flight tests assert of the audit of a flight's uploads (companion/guidance/audit.py,
run on the flight's event log file by ``companion.apps.demo.run_demo``)."""

from __future__ import annotations


def assert_audited(audit: dict, uploads: int, events: list[dict]) -> None:
    """At least one upload; every one the vehicle verified (``uploads``, the loop's count) and
    every failed attempt (``events``, as the companion recorded them) audited; none failed the
    audit; none refused by the runner's guard."""
    failed_attempts = sum(1 for e in events if e["event"] == "upload_failed")
    assert uploads >= 1, "no upload"
    assert audit["verified"] == uploads, audit
    assert audit["audited"] == uploads + failed_attempts, audit
    assert audit["passed"] == audit["audited"] and not audit["failed"], audit["failures"]
    assert audit["refused"] == 0, audit
