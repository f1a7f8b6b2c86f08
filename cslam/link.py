"""An unreliable radio link for map sharing between robots (pure numpy).

Each `Link.send` either loses the message or schedules it for delivery:

1. one uniform u ~ U(0, 1) is drawn from the link's Generator for every send,
   whatever happens next, so the same seed gives the same random losses
   whatever the range or the distances;
2. a message whose ``distance_m`` exceeds ``range_m`` is lost (`dropped_range`);
3. otherwise it is lost if ``u < drop_rate`` (`dropped_random`);
4. otherwise it is due at ``t + delay_s`` and `deliver(t_now)` hands it over
   at the first ``t_now >= t + delay_s`` (within `TIME_TOL_S`).

`deliver` returns the due messages in order of send time (ties: send order).
The link stores payloads by reference: send a copy if you mean to keep
changing the object. Its counters, in `stats()`::

    sent, dropped_random, dropped_range, lost (= the two drops), delivered,
    in_flight, lost_fraction, mean_delay_s (send to deliver call; None while
    nothing was delivered)

Config (e.g. under ``link:`` in a run config; unknown keys refused)::

    link: {drop_rate: 0.2, delay_s: 1.0, range_m: 8.0}   # range_m: .inf or null = unlimited

Raises `cslam.errors.InputError` naming the field, e.g.
``run.yaml: link.drop_rate: must be in [0, 1], got 1.5``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from cslam.errors import InputError

#: Tolerance of the due-time comparison (s).
TIME_TOL_S = 1e-9


@dataclass(frozen=True)
class LinkConfig:
    """Link parameters.

    Attributes:
        drop_rate: probability that an in-range message is lost, in [0, 1].
        delay_s: latency from send to earliest delivery, >= 0 and finite.
        range_m: largest distance between robots that still connects, > 0
            (inf = unlimited).

    Raises:
        InputError: a value out of range or not a number.
    """

    drop_rate: float = 0.0
    delay_s: float = 0.0
    range_m: float = math.inf

    def __post_init__(self) -> None:
        for name, value in _checked("LinkConfig", self.drop_rate, self.delay_s, self.range_m).items():
            object.__setattr__(self, name, value)

    @classmethod
    def from_config(cls, cfg: dict | None, source: str = "link") -> "LinkConfig":
        """Build from a mapping (None or {} = a perfect link).

        Args:
            cfg: keys drop_rate, delay_s, range_m (null range_m = unlimited).
            source: prefix of error messages, e.g. ``"run.yaml: link"``.

        Raises:
            InputError: not a mapping, an unknown key, a bad value.
        """
        if cfg is None:
            return cls()
        if not isinstance(cfg, dict):
            raise InputError(f"{source}: expected a mapping, got {type(cfg).__name__}")
        known = [f.name for f in fields(cls)]
        bad = sorted(str(k) for k in cfg if k not in known)
        if bad:
            raise InputError(f"{source}: unknown keys {bad}; known {known}")
        values = {f.name: f.default for f in fields(cls)} | dict(cfg)
        if values["range_m"] is None:
            values["range_m"] = math.inf
        return cls(**_checked(source, values["drop_rate"], values["delay_s"], values["range_m"]))


def _checked(source: str, drop_rate: Any, delay_s: Any, range_m: Any) -> dict[str, float]:
    rate = _real(f"{source}.drop_rate", drop_rate)
    if not 0.0 <= rate <= 1.0:
        raise InputError(f"{source}.drop_rate: must be in [0, 1], got {rate}")
    delay = _real(f"{source}.delay_s", delay_s)
    if not (math.isfinite(delay) and delay >= 0.0):
        raise InputError(f"{source}.delay_s: must be a finite number >= 0 s, got {delay}")
    reach = _real(f"{source}.range_m", range_m)
    if not reach > 0.0:
        raise InputError(f"{source}.range_m: must be > 0 m (inf = unlimited), got {reach}")
    return {"drop_rate": rate, "delay_s": delay, "range_m": reach}


def _real(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if math.isnan(value):
        raise InputError(f"{where}: must not be NaN")
    return value


class Link:
    """Messages between robots with loss, latency and limited range.

    Args:
        config: the link parameters.
        rng: the link's generator (or a seed).
    """

    def __init__(self, config: LinkConfig | None = None, rng: np.random.Generator | int | None = None) -> None:
        self.config = config if config is not None else LinkConfig()
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        # (t_due, t_sent, seq, src, dst, payload); seq breaks ties in send order.
        self._queue: list[tuple[float, float, int, str, str, Any]] = []
        self._seq = 0
        self.sent = 0
        self.dropped_random = 0
        self.dropped_range = 0
        self.delivered = 0
        self._delay_sum_s = 0.0

    @property
    def in_flight(self) -> int:
        """Messages sent and not yet delivered."""
        return len(self._queue)

    def send(self, t: float, src: str, dst: str, payload: Any, distance_m: float) -> bool:
        """Offer a message to the link.

        Args:
            t: send time (s).
            src, dst: sender and receiver names (must differ).
            payload: any object (kept by reference).
            distance_m: distance between sender and receiver now (m).

        Returns:
            True if the message will be delivered, False if it was lost.

        Raises:
            InputError: a non-finite t, a negative or NaN distance, src == dst.
        """
        if not math.isfinite(t):
            raise InputError(f"link.send: t must be finite, got {t}")
        if not (distance_m >= 0.0):  # also refuses NaN
            raise InputError(f"link.send: distance_m must be >= 0 m, got {distance_m}")
        if src == dst:
            raise InputError(f"link.send: src and dst are both {src!r}")
        u = self._rng.random()
        self.sent += 1
        if distance_m > self.config.range_m:
            self.dropped_range += 1
            return False
        if u < self.config.drop_rate:
            self.dropped_random += 1
            return False
        heapq.heappush(self._queue, (t + self.config.delay_s, float(t), self._seq, src, dst, payload))
        self._seq += 1
        return True

    def deliver(self, t: float) -> list[tuple[str, str, Any, float]]:
        """Hand over every message due by `t`.

        Returns:
            [(src, dst, payload, t_sent), ...] in order of send time.
        """
        due = []
        while self._queue and self._queue[0][0] <= t + TIME_TOL_S:
            due.append(heapq.heappop(self._queue))
        # With one constant delay due order is send order; sort anyway so the
        # contract holds whatever order the sends came in.
        due.sort(key=lambda m: (m[1], m[2]))
        self.delivered += len(due)
        self._delay_sum_s += sum(t - m[1] for m in due)
        return [(m[3], m[4], m[5], m[1]) for m in due]

    def stats(self) -> dict[str, Any]:
        """The counters, JSON-ready (see the module docstring)."""
        lost = self.dropped_random + self.dropped_range
        return {
            "sent": self.sent,
            "dropped_random": self.dropped_random,
            "dropped_range": self.dropped_range,
            "lost": lost,
            "delivered": self.delivered,
            "in_flight": self.in_flight,
            "lost_fraction": lost / self.sent if self.sent else 0.0,
            "mean_delay_s": self._delay_sum_s / self.delivered if self.delivered else None,
        }

    _STATE_FIELDS = ("_seq", "sent", "dropped_random", "dropped_range", "delivered", "_delay_sum_s")

    def state(self) -> dict[str, Any]:
        """The link's counters, generator and messages in flight (payloads by reference),
        so that `load_state` on a link of the same config continues exactly as this one."""
        return {"rng": self._rng.bit_generator.state, "queue": [list(m) for m in self._queue],
                **{name: getattr(self, name) for name in self._STATE_FIELDS}}

    def load_state(self, state: dict[str, Any]) -> None:
        """Take what `state` returned.

        Raises:
            ValueError: a state of another generator kind, or without a field.
        """
        if state["rng"].get("bit_generator") != type(self._rng.bit_generator).__name__:
            raise ValueError(f"link state: generator {state['rng'].get('bit_generator')!r}, "
                             f"this link {type(self._rng.bit_generator).__name__!r}")
        self._rng.bit_generator.state = state["rng"]
        # Already a heap: saved in heap order.
        self._queue = [(float(m[0]), float(m[1]), int(m[2]), str(m[3]), str(m[4]), m[5]) for m in state["queue"]]
        for name in self._STATE_FIELDS:
            setattr(self, name, type(getattr(self, name))(state[name]))
