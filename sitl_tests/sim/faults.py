"""Link and autopilot faults for ``--faults SPEC``: loss, duplication, reordering, delay, outages.

SPEC is comma-separated ``key=value``. Keys (probabilities in [0, 1], per MAVLink message):

- ``loss``, ``dup``, ``reorder``, ``delay_ms``: both directions; ``loss_in`` / ``loss_out`` (and
  ``dup_in``, ``dup_out``, ``reorder_in``, ``reorder_out``, ``delay_in_ms``, ``delay_out_ms``) one
  direction. "in" is client -> sim, "out" is sim -> client. Delays are wall-clock milliseconds
  (the network does not speed up with ``--speedup``).
- ``outage=START_S:DURATION_S``: nothing passes either way from START_S for DURATION_S sim seconds
  (repeatable: ``outage=10:3,outage=30:2``).
- ``reject_upload=1``: the first mission upload is refused at its MISSION_COUNT with MISSION_ACK
  MAV_MISSION_ERROR (1); later uploads go through.
- ``cut_upload=N:DURATION_S``: a link outage of DURATION_S sim seconds that begins when the N-th
  mission upload (1-based) has half of its items: an upload cut off half way, in flight.
- ``stall_upload=1``: the first mission upload stops requesting items half way, so the flavour's
  own timeout ends it (ArduPilot: ACK 15 after 8 s; PX4: "Operation timeout" after 5 s).
- ``flood=RATE:RADIUS_M``: RATE valid-looking ADSB_VEHICLE per sim second, each from a new ICAO
  address (never repeated) and each sent once, at a random place within RADIUS_M of the ownship
  (``sitl_tests/sim/hostile.py``).
- ``spoof=ICAO:START_S:OFFSET_M``: from traffic time START_S on, every report of the traffic
  file's ICAO address is followed, half a report interval later, by a spoofed one for the same
  address OFFSET_M east of it (a second transmitter; the aircraft goes on reporting; repeatable).

Every random draw comes from one ``numpy.random.Generator`` seeded with ``--seed``, so a failing
run is replayed by running it again with the same seed and the same client behaviour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_PROB_KEYS = ("loss", "dup", "reorder")
_DIRECTIONS = ("in", "out")


@dataclass
class ChannelFaults:
    """Faults of one direction: probabilities per message and an extra delay (wall seconds)."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0

    @property
    def active(self) -> bool:
        return bool(self.loss or self.dup or self.reorder or self.delay_s)


@dataclass
class FaultSpec:
    """Parsed ``--faults``; see the module docstring for the keys."""

    inbound: ChannelFaults = field(default_factory=ChannelFaults)
    outbound: ChannelFaults = field(default_factory=ChannelFaults)
    outages_s: list[tuple[float, float]] = field(default_factory=list)  # (start, duration) sim s
    reject_upload: bool = False
    stall_upload: bool = False
    cut_upload: tuple[int, float] | None = None  # (N-th upload, outage sim seconds)
    flood: tuple[float, float] | None = None  # (new addresses per sim second, radius m)
    spoofs: list[tuple[int, float, float]] = field(default_factory=list)  # (icao, start, offset)

    def in_outage(self, t_sim_s: float) -> bool:
        """True while a scheduled outage cuts the link."""
        return any(start <= t_sim_s < start + dur for start, dur in self.outages_s)


KNOWN_KEYS = (
    [k for k in _PROB_KEYS]
    + [f"{k}_{d}" for k in _PROB_KEYS for d in _DIRECTIONS]
    + [
        "delay_ms",
        "delay_in_ms",
        "delay_out_ms",
        "outage",
        "cut_upload",
        "reject_upload",
        "stall_upload",
        "flood",
        "spoof",
    ]
)


def _number(key: str, text: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"--faults: key {key!r} needs a number, got {text!r} in {spec!r}"
        ) from None
    if not np.isfinite(value) or value < 0:
        raise ValueError(f"--faults: key {key!r} must be a finite number >= 0, got {text!r}")
    return value


def parse_faults(spec: str | None) -> FaultSpec:
    """Parse a SPEC string; raise ValueError naming the offending key."""
    faults = FaultSpec()
    if not spec:
        return faults
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"--faults: expected key=value, got {part!r} in {spec!r}")
        key, text = (s.strip() for s in part.split("=", 1))
        if key not in KNOWN_KEYS:
            raise ValueError(
                f"--faults: unknown key {key!r} in {spec!r} (known: {', '.join(KNOWN_KEYS)})"
            )
        if key == "outage":
            pieces = text.split(":")
            if len(pieces) != 2:
                raise ValueError(f"--faults: key 'outage' needs START_S:DURATION_S, got {text!r}")
            faults.outages_s.append((_number(key, pieces[0], spec), _number(key, pieces[1], spec)))
            continue
        if key == "cut_upload":
            pieces = text.split(":")
            if len(pieces) != 2:
                raise ValueError(f"--faults: key 'cut_upload' needs N:DURATION_S, got {text!r}")
            nth = _number(key, pieces[0], spec)
            if nth < 1 or nth != int(nth):
                raise ValueError(f"--faults: key 'cut_upload' needs a whole N >= 1, got {text!r}")
            faults.cut_upload = (int(nth), _number(key, pieces[1], spec))
            continue
        if key == "flood":
            pieces = text.split(":")
            if len(pieces) != 2:
                raise ValueError(f"--faults: key 'flood' needs RATE:RADIUS_M, got {text!r}")
            faults.flood = (_number(key, pieces[0], spec), _number(key, pieces[1], spec))
            continue
        if key == "spoof":
            pieces = text.split(":")
            try:
                icao = int(pieces[0], 16)
            except ValueError:
                icao = -1
            if len(pieces) != 3 or not 0 < icao <= 0xFFFFFF:
                raise ValueError(
                    f"--faults: key 'spoof' needs ICAO:START_S:OFFSET_M (ICAO hex), got {text!r}"
                )
            faults.spoofs.append(
                (icao, _number(key, pieces[1], spec), _number(key, pieces[2], spec))
            )
            continue
        value = _number(key, text, spec)
        if key in ("reject_upload", "stall_upload"):
            if value not in (0.0, 1.0):
                raise ValueError(f"--faults: key {key!r} takes 0 or 1, got {text!r}")
            setattr(faults, key, value == 1.0)
            continue
        if key.startswith("delay"):
            channels = _channels(faults, key.removeprefix("delay").removesuffix("_ms"))
            for ch in channels:
                ch.delay_s = value / 1000.0
            continue
        name, _, direction = key.partition("_")
        if value > 1.0:
            raise ValueError(f"--faults: key {key!r} is a probability in [0, 1], got {text!r}")
        for ch in _channels(faults, f"_{direction}" if direction else ""):
            setattr(ch, name, value)
    return faults


def _channels(faults: FaultSpec, suffix: str) -> list[ChannelFaults]:
    if suffix == "_in":
        return [faults.inbound]
    if suffix == "_out":
        return [faults.outbound]
    return [faults.inbound, faults.outbound]


class FaultChannel:
    """Applies one direction's faults to a stream of items (messages) on the wall clock.

    ``push(item, now)`` returns nothing; ``due(now)`` returns the items to deliver now, in order.
    A reordered item is held back until the next item has passed (or 0.1 s at most).
    """

    HOLD_MAX_S = 0.1

    def __init__(self, faults: ChannelFaults, rng: np.random.Generator) -> None:
        self.faults = faults
        self.rng = rng
        self._queue: list[tuple[float, int, object]] = []  # (release wall time, order, item)
        self._held: tuple[float, object] | None = None
        self._order = 0
        self.dropped = 0
        self.duplicated = 0
        self.reordered = 0

    def _enqueue(self, release_s: float, item: object) -> None:
        self._queue.append((release_s, self._order, item))
        self._order += 1

    def push(self, item: object, now_s: float) -> None:
        f = self.faults
        if f.loss and self.rng.random() < f.loss:
            self.dropped += 1
            return
        release = now_s + f.delay_s
        if f.reorder and self._held is None and self.rng.random() < f.reorder:
            self._held = (now_s, item)
            self.reordered += 1
            return
        self._enqueue(release, item)
        if f.dup and self.rng.random() < f.dup:
            self.duplicated += 1
            self._enqueue(release, item)
        if self._held is not None:
            self._enqueue(release, self._held[1])
            self._held = None

    def due(self, now_s: float) -> list[object]:
        if self._held is not None and now_s - self._held[0] >= self.HOLD_MAX_S:
            self._enqueue(now_s + self.faults.delay_s, self._held[1])
            self._held = None
        if not self._queue:
            return []
        self._queue.sort(key=lambda e: (e[0], e[1]))
        out = []
        while self._queue and self._queue[0][0] <= now_s:
            out.append(self._queue.pop(0)[2])
        return out

    def next_release_s(self) -> float | None:
        """Wall time of the next pending release, for the main loop's select timeout."""
        times = [e[0] for e in self._queue]
        if self._held is not None:
            times.append(self._held[0] + self.HOLD_MAX_S)
        return min(times) if times else None
