"""The traffic picture: what planning sees of the traffic at one instant, as plain values.

``TrackManager.picture()`` takes it under the manager's lock, so it is one consistent set of
copies (one prediction epoch), never live filter objects that the receive thread updates while a
check reads them. Frames and units: ENU metres around home, m/s, seconds on the vehicle clock.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from planner.obstacles import ConstantVelocityObstacle


@dataclass(frozen=True)
class TrafficPicture:
    """Obstacles of the tracks that may steer planning, predicted from vehicle time ``t_s``.

    ``obstacles`` have planner time 0 at ``t_s`` and carry the protected radius; ``set_aside``
    are confirmed tracks the altitude rule keeps out of planning; ``track_ids`` the confirmed
    tracks, whatever the altitude rule says of them; ``turn_rates_rps`` the turn rate (rad/s,
    counter-clockwise positive) each obstacle's track has been flying, where it is measured
    (``Track.turn_rate``): the escape's fan of turns is centred on it.
    """

    t_s: float
    obstacles: tuple[ConstantVelocityObstacle, ...] = ()
    track_ids: frozenset[str] = frozenset()
    set_aside: tuple[str, ...] = ()
    tentative: int = 0  # tracks not confirmed yet: counted, never obstacles
    turn_rates_rps: Mapping[str, float] = field(default_factory=dict)

    def at(self, epoch_s: float) -> list[ConstantVelocityObstacle]:
        """The obstacles with planner time 0 at vehicle time ``epoch_s``."""
        shift = epoch_s - self.t_s
        if shift == 0.0:
            return list(self.obstacles)
        return [o.shifted(shift) for o in self.obstacles]

    def predicted_means(self, track_id: str, times_s: np.ndarray) -> np.ndarray | None:
        """Mean positions (T, 2) of one track at vehicle times, None if it is no obstacle."""
        for o in self.obstacles:
            if o.name == track_id:
                return o.predict(np.asarray(times_s, float) - self.t_s)[0]
        return None
