"""Alignments a run's map exchanges must accept more than once before they are fused.

At a run's first exchanges each robot has seen only the place it started in,
and two start places that look alike (the `maze`'s two corner cells, turned
by 180 deg about its centre, hold the same walls and post) give two small maps
that agree at acceptance index 0.99 under the wrong alignment. No check on the
two maps can refuse that: they *are* alike. Ten seconds later the maps hold
more, and the wrong alignment no longer passes. So a pair's alignment that a
map exchange accepts for the first time is held, not fused, and is tried again
(as a prior) at the next exchange; it is fused once consecutive exchanges have
accepted it (`ConfirmConfig.exchanges`), the later one within `max_shift_m` and
`max_turn_deg` of the earlier. An alignment once fused is fused again whenever
an exchange accepts it near where it was; a pair accepted elsewhere starts
over. An exchange may accept a fused alignment at a lower acceptance index
(`merge.api.KEEP_MIN_ACCEPTANCE`, as a map that bends while it grows agrees a
little less); such a "kept" result is fused but does not replace the
alignment it kept. The maps never go back into a robot's SLAM, so holding a
merge costs only its delay.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cslam.maps import OccupancyMap
from cslam.merge import transform as tf

HELD = "held"


@dataclass(frozen=True)
class ConfirmConfig:
    """How often, and how nearly alike, an alignment must be accepted before it is fused.

    Attributes:
        exchanges: consecutive exchanges that must accept a pair's alignment; 1
            fuses what any exchange accepts (each exchange judged alone).
        max_shift_m: at the centroid of map B's known cells, how far two
            acceptances may place it apart and still be the same alignment.
        max_turn_deg: the same for the rotation.
    """

    exchanges: int = 2
    max_shift_m: float = 0.25
    max_turn_deg: float = 5.0

    def __post_init__(self) -> None:
        if not (isinstance(self.exchanges, int) and self.exchanges >= 1):
            raise ValueError(f"merge confirm: exchanges must be an integer >= 1, got {self.exchanges!r}")
        if not (self.max_shift_m > 0 and self.max_turn_deg > 0):
            raise ValueError(f"merge confirm: max_shift_m and max_turn_deg must be > 0, got "
                             f"{self.max_shift_m!r}, {self.max_turn_deg!r}")


def same_alignment(t1: np.ndarray, t2: np.ndarray, centre_b: np.ndarray, config: ConfirmConfig) -> bool:
    """Whether two transforms of map B place B's `centre_b` (and its heading) alike."""
    turn, shift = tf.error(np.asarray(t1, dtype=np.float64), np.asarray(t2, dtype=np.float64), centre_b)
    return bool(shift <= config.max_shift_m and np.degrees(turn) <= config.max_turn_deg)


@dataclass
class PairConfirmation:
    """Each robot pair's fused and held alignments across a run's map exchanges.

    Pairs are keyed by the robots' names (a, b), a first in the exchange's order;
    a transform maps b's frame into a's.
    """

    config: ConfirmConfig = field(default_factory=ConfirmConfig)
    fused: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    # alignment first accepted, and at how many consecutive exchanges since
    held: dict[tuple[str, str], tuple[np.ndarray, int]] = field(default_factory=dict)

    def priors(self, key: tuple[str, str]) -> list[np.ndarray]:
        """The pair's fused and held alignments, to try again at this exchange."""
        out = [self.fused[key]] if key in self.fused else []
        if key in self.held:
            out.append(self.held[key][0])
        return out

    def review(self, key: tuple[str, str], pair, grid_b: OccupancyMap):
        """This exchange's result for a pair, as the global alignment may use it.

        Args:
            key: the pair's robot names (a, b).
            pair: `merge.api.PairResult` of b into a's frame at this exchange.
            grid_b: b's map at this exchange (its known centroid is where two
                alignments are compared).

        Returns:
            `pair` itself if refused or confirmed; else a copy with `accepted`
            False and a reason that starts with "held".
        """
        if not pair.accepted:
            self.held.pop(key, None)  # confirmation needs consecutive exchanges
            return pair
        if pair.kept:
            # accepted at the lower index near the fused alignment, which it keeps
            # but does not move: the hysteresis stays anchored to a full acceptance
            self.held.pop(key, None)
            return pair
        t = np.asarray(pair.transform, dtype=np.float64)
        centre = np.asarray(grid_b.known_centroid(), dtype=np.float64)
        near_fused = key in self.fused and same_alignment(t, self.fused[key], centre, self.config)
        held = self.held.get(key)
        count = held[1] + 1 if held is not None and same_alignment(t, held[0], centre, self.config) else 1
        if near_fused or count >= self.config.exchanges:
            self.fused[key] = t
            self.held.pop(key, None)
            return pair
        self.held[key] = (t, count)
        need = self.config.exchanges - count
        return replace(pair, accepted=False, reason=(
            f"{HELD}: accepted (index {pair.acceptance_index:.3f}) at {count} exchange(s) in a row; "
            f"fused once {need} more accept(s) it within {self.config.max_shift_m:g} m and "
            f"{self.config.max_turn_deg:g} deg"))

    def state(self) -> dict:
        return {"fused": {k: v.tolist() for k, v in self.fused.items()},
                "held": {k: (v.tolist(), n) for k, (v, n) in self.held.items()}}

    def load_state(self, state: dict) -> None:
        self.fused = {tuple(k): np.asarray(v, dtype=np.float64) for k, v in state.get("fused", {}).items()}
        self.held = {tuple(k): (np.asarray(v, dtype=np.float64), int(n)) for k, (v, n) in state.get("held", {}).items()}
