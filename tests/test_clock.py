"""The vehicle clock: rate and offset from time_boot_ms, reboots, Unix time, fallback."""

from __future__ import annotations

import numpy as np
import pytest

from companion.mavlink.clock import VehicleClock


class FakeTime:
    def __init__(self, t: float = 500.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_tracks_a_sped_up_vehicle_clock_through_receive_jitter():
    """A sim running 8x faster, 10 Hz time_boot_ms, 0-20 ms receive latency: now_s within 0.1 s
    (0.8 ms of latency-floor error times 8 plus the rate error) and rate within 1 %."""
    rng = np.random.default_rng(3)
    mono = FakeTime()
    clock = VehicleClock(monotonic=mono)
    speedup, boot0_s, start = 8.0, 100.0, mono.t
    for k in range(300):  # 30 wall seconds
        send_wall = start + 0.1 * k
        mono.t = send_wall + rng.uniform(0.0, 0.02)
        clock.observe_boot_ms(int((boot0_s + speedup * (send_wall - start)) * 1000), mono.t)
    assert clock.rate == pytest.approx(speedup, rel=0.01)
    mono.t = start + 30.05
    truth = boot0_s + speedup * 30.05
    assert clock.now_s() == pytest.approx(truth, abs=0.1)
    # Silence: it extrapolates at the estimated rate (wall-clock fallback).
    mono.t += 2.0
    assert clock.now_s() == pytest.approx(truth + 16.0, abs=0.3)


def test_now_never_decreases_and_reboot_starts_a_new_epoch():
    mono = FakeTime()
    clock = VehicleClock(monotonic=mono)
    assert not clock.synced and clock.epoch == 0
    t_fallback = clock.now_s()
    mono.t += 1.0
    assert clock.now_s() == pytest.approx(t_fallback + 1.0)  # wall seconds before any sample
    clock.observe_boot_ms(50_000, mono.t)
    assert clock.synced and clock.epoch == 1
    first = clock.now_s()
    clock.observe_boot_ms(49_990, mono.t)  # a late, slightly older sample: not a reboot
    assert clock.epoch == 1 and clock.now_s() >= first
    mono.t += 0.5
    clock.observe_boot_ms(1_000, mono.t)  # boot time went back by 49 s: reboot
    assert clock.epoch == 2
    assert clock.now_s() == pytest.approx(1.0)


def test_unix_time_from_system_time_else_wall():
    mono = FakeTime()
    wall = FakeTime(1_765_650_000.0)
    clock = VehicleClock(monotonic=mono, wall=wall)
    clock.observe_boot_ms(10_000, mono.t)
    assert clock.to_unix(clock.now_s()) == pytest.approx(wall.t)
    clock.observe_system_time(1_700_000_000_000_000, 10_000)
    assert clock.to_unix(12.5) == pytest.approx(1_700_000_002.5)


def _jittered_run(seed, speedup, hz, stall, duration_s=20.0):
    """Feed a vehicle clock time_boot_ms sent at ``hz`` and received after a delay drawn
    uniformly in 0-0.3 s, in order (one receive thread), with a stall (start s, length s) whose
    messages all arrive at its end; return the worst error of ``now_s`` (wall s, queried every
    20 ms after the first second) and when."""
    rng = np.random.default_rng(seed)
    mono = FakeTime()
    clock = VehicleClock(monotonic=mono)
    start, boot0 = mono.t, 100.0
    sent = np.arange(0.0, duration_s, 1.0 / hz)
    rx = sent + rng.uniform(0.0, 0.3, sent.size)
    if stall is not None:
        at, length = stall
        rx[(rx >= at) & (rx < at + length)] = at + length
    rx = np.maximum.accumulate(rx)  # first in, first out
    events = sorted([(t, 0, k) for k, t in enumerate(rx)] +
                    [(t, 1, -1) for t in np.arange(1.0, duration_s, 0.02)])  # fmt: skip
    worst = (0.0, 0.0)
    for t, query, k in events:
        mono.t = start + t
        if not query:
            clock.observe_boot_ms(int(round((boot0 + speedup * sent[k]) * 1000)), mono.t)
            continue
        err = (clock.now_s() - (boot0 + speedup * t)) / speedup
        if abs(err) > abs(worst[0]):
            worst = (err, t)
    return worst


@pytest.mark.parametrize("hz", [10.0, 50.0])
@pytest.mark.parametrize(
    "speedup, stall",
    [(1.0, None), (1.0, (0.6, 2.0)), (1.0, (1.2, 2.0)), (1.0, (3.0, 1.0)), (1.0, (12.0, 2.0)),
     (5.0, None), (5.0, (3.0, 2.0)), (5.0, (12.0, 1.5))],
)  # fmt: skip
def test_the_clock_holds_through_jitter_and_a_stall(hz, speedup, stall):
    """Receive times jittered by up to 0.3 s, and a 1-2 s stall of the receive thread (its
    backlog taken at once): ``now_s`` within 0.5 wall s of the vehicle's clock throughout, at
    real time whenever the stall comes, sped up 5x once the rate is fitted (2 s of samples).
    The estimator before this (a least-squares rate from 0.5 s of samples) failed it: 0.75 s
    off at real time with the stall at 0.6 s, 1.1 s with the first sample of every 20 ms."""
    worst = max((_jittered_run(seed, speedup, hz, stall) for seed in range(5)),
                key=lambda w: abs(w[0]))  # fmt: skip
    assert abs(worst[0]) <= 0.5, f"{worst[0]:.3f} s off at {worst[1]:.2f} s"
