"""Scheduled faults of a run: robots that die, sensors that degrade, wheels that spin.

Pure numpy; no pybullet. The env builds one `FaultSchedule` from its config and
asks it, each step, what the faults do to each agent. With no fault configured
every method is the identity (the inputs come back as they are) at the cost of
one dict lookup.

Config (the value of the ``faults:`` key; every section optional, unknown keys
refused; times are sim seconds; each sensor / wheel_slip entry may also be a
list of such mappings, for several windows)::

    faults:
      robot_failures: {robot_1: 30.0}     # robot_1 is terminated at t = 30 s
      sensor:
        robot_0:
          t_start: 20.0                   # default 0
          t_end: null                     # default null = until the end
          dropout_rate: 0.3               # P(a return becomes 0.0), default 0
          stuck_sector_deg: [90, 120]     # default null = none
          stuck_value_m: 0.0              # default 0.0 = dead sector
      wheel_slip:
        robot_1: {t_start: 15, t_end: 25, wheel: left, slip_factor: 0.5}

Semantics:
- Windows are half-open, ``t_start <= t < t_end``; a robot has failed from
  ``t >= t_fail`` on. Times compare with a tolerance of `TIME_TOL_S`, so a time
  on a step boundary is hit even when the env accumulates t in floats.
- Sensor: each beam that is a return (non-zero) becomes 0.0, range and
  intensity, with probability ``dropout_rate``, independently per beam and
  scan, on top of the sensor's own dropouts. Then every beam whose bearing lies
  in the stuck sector reads ``stuck_value_m``, whatever it saw (intensity 0
  when the value is 0.0, unchanged otherwise). The sector ``[a, b]`` (degrees,
  ``a <= b``, ``b - a <= 360``) runs CCW from a to b, ends included:
  ``[350, 370]`` and ``[-10, 10]`` straddle the forward beam. Bearings come
  from ``scan_angles_rad`` (pass ``env.scan_angles_rad``), else beam i of n is
  at ``360 i / n`` degrees. Several active entries: dropout probabilities
  combine as independent causes, later stuck sectors overwrite earlier ones.
- Wheel slip: the named wheel ("left", "right" or "both") spins: of its
  rotation only the fraction ``1 - slip_factor`` becomes ground motion (the
  tyre slip ratio), so its encoder counts ``1 / (1 - slip_factor)`` times the
  rotation that moved the robot. The robot moves as the simulator says; only
  the encoder is fooled. ``slip_factor`` is in [0, 1); 0.5 counts double.
  The env feeds the increments between its wheel angle readings through
  `encoder_increments` and accumulates them into the absolute angles it gives
  `sim.odometry.WheelOdometry.update`.

Random dropouts use the caller's Generator (the robot's own), and draw only
while a dropout is active, so runs without faults draw exactly what they did.

Raises `SimInputError` naming the field, e.g.
``run.yaml: faults.sensor.robot_0.dropout_rate: must be in [0, 1], got 1.5``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from sim.errors import SimInputError

#: Tolerance of every time comparison (s).
TIME_TOL_S = 1e-9

_SECTIONS = ("robot_failures", "sensor", "wheel_slip")
_SENSOR_KEYS = ("t_start", "t_end", "dropout_rate", "stuck_sector_deg", "stuck_value_m")
_SLIP_KEYS = ("t_start", "t_end", "wheel", "slip_factor")
_WHEELS = ("left", "right", "both")


@dataclass(frozen=True)
class SensorFault:
    """A degraded laser over a time window (see the module docstring)."""

    t_start: float = 0.0
    t_end: float | None = None
    dropout_rate: float = 0.0
    stuck_sector_deg: tuple[float, float] | None = None
    stuck_value_m: float = 0.0

    def active(self, t: float) -> bool:
        return _in_window(t, self.t_start, self.t_end)

    def stuck_mask(self, angles_rad: np.ndarray) -> np.ndarray:
        """Beams whose bearing lies in the stuck sector (all False without one)."""
        if self.stuck_sector_deg is None:
            return np.zeros(angles_rad.shape, dtype=bool)
        a, b = self.stuck_sector_deg
        offset_deg = np.mod(np.degrees(angles_rad) - a, 360.0)
        # A bearing a hair below `a` wraps to ~360: count it as on the edge.
        offset_deg = np.where(offset_deg > 360.0 - 1e-9, 0.0, offset_deg)
        return offset_deg <= (b - a) + 1e-9


@dataclass(frozen=True)
class WheelSlip:
    """A spinning wheel over a time window (see the module docstring)."""

    t_start: float = 0.0
    t_end: float | None = None
    wheel: str = "both"
    slip_factor: float = 0.0

    def active(self, t: float) -> bool:
        return _in_window(t, self.t_start, self.t_end)

    @property
    def count_factor(self) -> float:
        """Encoder counts per unit of ground rotation of the slipping wheel."""
        return 1.0 / (1.0 - self.slip_factor)


def _in_window(t: float, t_start: float, t_end: float | None) -> bool:
    return t >= t_start - TIME_TOL_S and (t_end is None or t < t_end - TIME_TOL_S)


class FaultSchedule:
    """What the configured faults do to each agent at each time.

    Build it with `FaultSchedule.from_config`; `FaultSchedule.none()` is the
    empty schedule. Immutable apart from the `events` cursor.
    """

    def __init__(
        self,
        agents: Iterable[str],
        robot_failures: dict[str, float] | None = None,
        sensor: dict[str, list[SensorFault]] | None = None,
        wheel_slip: dict[str, list[WheelSlip]] | None = None,
        *,
        scan_angles_rad: np.ndarray | None = None,
    ) -> None:
        self.agents: tuple[str, ...] = tuple(agents)
        self._failures = dict(robot_failures or {})
        self._sensor = {a: list(v) for a, v in (sensor or {}).items() if v}
        self._slip = {a: list(v) for a, v in (wheel_slip or {}).items() if v}
        self._angles_rad = None if scan_angles_rad is None else np.asarray(scan_angles_rad, dtype=np.float64).ravel()
        self._masks: dict[tuple[str, int, int], np.ndarray] = {}
        self._timeline = self._build_timeline()
        self._events_t_prev = -math.inf

    # construction ---------------------------------------------------------

    @classmethod
    def none(cls, agents: Iterable[str] = ()) -> "FaultSchedule":
        """The schedule without faults."""
        return cls(agents)

    @classmethod
    def from_config(
        cls,
        cfg: dict | None,
        agents: list[str],
        source: str = "faults",
        *,
        scan_angles_rad: np.ndarray | None = None,
    ) -> "FaultSchedule":
        """Validate a ``faults:`` section and build the schedule.

        Args:
            cfg: the mapping under ``faults:`` (None or {} = no faults).
            agents: the agent names the config may refer to.
            source: prefix of error messages (e.g. ``"run.yaml: faults"``).
            scan_angles_rad: beam bearings (laser frame, CCW) for stuck sectors;
                None = beam i of n at 360 i / n degrees.

        Returns:
            The schedule.

        Raises:
            SimInputError: unknown section, key or agent; a wrong type; a
                negative or non-finite time; t_end <= t_start; a rate outside
                [0, 1]; slip_factor outside [0, 1); a bad sector.
        """
        agents = list(agents)
        if cfg is None:
            return cls(agents, scan_angles_rad=scan_angles_rad)
        if not isinstance(cfg, dict):
            raise SimInputError(f"{source}: expected a mapping, got {type(cfg).__name__}")
        _no_unknown(source, cfg, _SECTIONS)
        failures: dict[str, float] = {}
        for agent, value in _per_agent(f"{source}.robot_failures", cfg.get("robot_failures"), agents).items():
            failures[agent] = _time(f"{source}.robot_failures.{agent}", value)
        sensor = {
            agent: [_sensor_fault(where, entry) for where, entry in entries]
            for agent, entries in _entries(f"{source}.sensor", cfg.get("sensor"), agents).items()
        }
        slip = {
            agent: [_wheel_slip(where, entry) for where, entry in entries]
            for agent, entries in _entries(f"{source}.wheel_slip", cfg.get("wheel_slip"), agents).items()
        }
        if scan_angles_rad is not None:
            angles = np.asarray(scan_angles_rad, dtype=np.float64)
            if angles.ndim != 1 or angles.size == 0 or not np.all(np.isfinite(angles)):
                raise SimInputError(f"{source}: scan_angles_rad must be a non-empty 1-D array of finite angles")
        return cls(agents, failures, sensor, slip, scan_angles_rad=scan_angles_rad)

    # queries --------------------------------------------------------------

    @property
    def empty(self) -> bool:
        """True when no fault is configured."""
        return not (self._failures or self._sensor or self._slip)

    def failure_time(self, agent: str) -> float | None:
        """When `agent` fails (s), None if never."""
        return self._failures.get(agent)

    def failed(self, agent: str, t: float) -> bool:
        """True once `agent` has failed (t >= its failure time)."""
        t_fail = self._failures.get(agent)
        return t_fail is not None and t >= t_fail - TIME_TOL_S

    def apply_scan(
        self,
        agent: str,
        t: float,
        ranges_m: np.ndarray,
        intensity: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The scan a faulty sensor reports.

        Args:
            agent: the robot.
            t: sim time of the scan (s).
            ranges_m: (n,) ranges, 0.0 = no return.
            intensity: (n,) intensities.
            rng: the robot's generator (drawn from only while a dropout is active).

        Returns:
            (ranges_m, intensity): new arrays of the input dtypes while a sensor
            fault is active, otherwise the inputs themselves. Inputs are never
            modified.

        Raises:
            SimInputError: shapes that differ or do not match scan_angles_rad.
        """
        entries = self._sensor.get(agent)
        if not entries:
            return ranges_m, intensity
        active = [(i, e) for i, e in enumerate(entries) if e.active(t)]
        if not active:
            return ranges_m, intensity
        if np.ndim(ranges_m) != 1 or np.shape(ranges_m) != np.shape(intensity):
            raise SimInputError(f"faults: {agent} scan: ranges_m {np.shape(ranges_m)} and intensity "
                                f"{np.shape(intensity)} must be 1-D and of equal shape")
        ranges_m = np.array(ranges_m, copy=True)
        intensity = np.array(intensity, copy=True)
        n = ranges_m.shape[0]
        keep_p = 1.0
        for _, e in active:
            keep_p *= 1.0 - e.dropout_rate
        if keep_p < 1.0:
            drop = (rng.random(n) >= keep_p) & (ranges_m != 0.0)
            ranges_m[drop] = 0.0
            intensity[drop] = 0
        for i, e in active:
            if e.stuck_sector_deg is None:
                continue
            mask = self._stuck_mask(agent, i, e, n)
            ranges_m[mask] = e.stuck_value_m
            if e.stuck_value_m == 0.0:
                intensity[mask] = 0
        return ranges_m, intensity

    def encoder_increments(self, agent: str, t: float, d_left_rad: float, d_right_rad: float) -> tuple[float, float]:
        """What the encoders count for wheel rotations that moved the robot.

        Args:
            agent: the robot.
            t: sim time of the increment (s).
            d_left_rad, d_right_rad: wheel rotations since the last reading, as
                the simulator moved the wheels on the ground.

        Returns:
            (d_left_rad, d_right_rad) as the encoders report them: a slipping
            wheel's increment times 1 / (1 - slip_factor); the inputs otherwise.
        """
        entries = self._slip.get(agent)
        if not entries:
            return d_left_rad, d_right_rad
        for e in entries:
            if e.active(t):
                if e.wheel != "right":
                    d_left_rad = d_left_rad * e.count_factor
                if e.wheel != "left":
                    d_right_rad = d_right_rad * e.count_factor
        return d_left_rad, d_right_rad

    def events(self, t: float, t_prev: float | None = None) -> list[str]:
        """Log lines of the faults that start, end or strike in (t_prev, t].

        Args:
            t: now (s).
            t_prev: start of the interval; None = the `t` of the previous call
                (or -inf on the first call and after `reset_events`).

        Returns:
            Lines like ``"t=30.000 s robot_1: failed"``, in time order.
        """
        lo = self._events_t_prev if t_prev is None else t_prev
        if t_prev is None:
            self._events_t_prev = t
        # The same tolerance as `failed`: an event is reported at the first t that sees it.
        return [line for when, line in self._timeline if lo + TIME_TOL_S < when <= t + TIME_TOL_S]

    def reset_events(self) -> None:
        """Rewind the `events` cursor (call on env reset)."""
        self._events_t_prev = -math.inf

    def to_dict(self) -> dict[str, Any]:
        """The validated config as plain data (for metrics.json / run echo)."""
        out: dict[str, Any] = {}
        if self._failures:
            out["robot_failures"] = dict(self._failures)
        if self._sensor:
            out["sensor"] = {a: [_fault_dict(e) for e in v] for a, v in self._sensor.items()}
        if self._slip:
            out["wheel_slip"] = {a: [_fault_dict(e) for e in v] for a, v in self._slip.items()}
        return out

    # internals ------------------------------------------------------------

    def _stuck_mask(self, agent: str, index: int, fault: SensorFault, n: int) -> np.ndarray:
        key = (agent, index, n)
        mask = self._masks.get(key)
        if mask is None:
            if self._angles_rad is not None:
                if self._angles_rad.size != n:
                    raise SimInputError(
                        f"faults: {agent} scan has {n} beams, scan_angles_rad has {self._angles_rad.size}")
                angles = self._angles_rad
            else:
                angles = 2.0 * math.pi * np.arange(n) / n
            mask = fault.stuck_mask(angles)
            self._masks[key] = mask
        return mask

    def _build_timeline(self) -> list[tuple[float, str]]:
        timeline = [(t, f"t={t:.3f} s {a}: failed") for a, t in self._failures.items()]
        for kind, table in (("sensor fault", self._sensor), ("wheel slip", self._slip)):
            for agent, entries in table.items():
                for e in entries:
                    timeline.append((e.t_start, f"t={e.t_start:.3f} s {agent}: {kind} starts ({_describe(e)})"))
                    if e.t_end is not None:
                        timeline.append((e.t_end, f"t={e.t_end:.3f} s {agent}: {kind} ends"))
        timeline.sort(key=lambda item: item[0])
        return timeline


# validation helpers -------------------------------------------------------


def _no_unknown(where: str, mapping: dict, known: tuple[str, ...]) -> None:
    bad = sorted(str(k) for k in mapping if k not in known)
    if bad:
        raise SimInputError(f"{where}: unknown keys {bad}; known {list(known)}")


def _per_agent(where: str, value: Any, agents: list[str]) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise SimInputError(f"{where}: expected a mapping of agent name to value, got {type(value).__name__}")
    for agent in value:
        if agent not in agents:
            raise SimInputError(f"{where}.{agent}: unknown agent; agents are {agents}")
    return value


def _entries(where: str, value: Any, agents: list[str]) -> dict[str, list[tuple[str, Any]]]:
    out = {}
    for agent, entry in _per_agent(where, value, agents).items():
        if isinstance(entry, list):
            out[agent] = [(f"{where}.{agent}[{i}]", e) for i, e in enumerate(entry)]
        else:
            out[agent] = [(f"{where}.{agent}", entry)]
    return out


def _real(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise SimInputError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SimInputError(f"{where}: must be finite, got {value}")
    return value


def _time(where: str, value: Any) -> float:
    value = _real(where, value)
    if value < 0.0:
        raise SimInputError(f"{where}: a time must be >= 0 s, got {value}")
    return value


def _window(where: str, entry: dict) -> tuple[float, float | None]:
    t_start = _time(f"{where}.t_start", entry.get("t_start", 0.0))
    t_end = entry.get("t_end")
    if t_end is not None:
        t_end = _time(f"{where}.t_end", t_end)
        if t_end <= t_start:
            raise SimInputError(f"{where}.t_end: must be > t_start ({t_start}), got {t_end}")
    return t_start, t_end


def _sensor_fault(where: str, entry: Any) -> SensorFault:
    if not isinstance(entry, dict):
        raise SimInputError(f"{where}: expected a mapping with keys {list(_SENSOR_KEYS)}, got {type(entry).__name__}")
    _no_unknown(where, entry, _SENSOR_KEYS)
    t_start, t_end = _window(where, entry)
    rate = _real(f"{where}.dropout_rate", entry.get("dropout_rate", 0.0))
    if not 0.0 <= rate <= 1.0:
        raise SimInputError(f"{where}.dropout_rate: must be in [0, 1], got {rate}")
    sector = entry.get("stuck_sector_deg")
    if sector is not None:
        if not isinstance(sector, (list, tuple)) or len(sector) != 2:
            raise SimInputError(f"{where}.stuck_sector_deg: expected [from_deg, to_deg], got {sector!r}")
        a = _real(f"{where}.stuck_sector_deg[0]", sector[0])
        b = _real(f"{where}.stuck_sector_deg[1]", sector[1])
        if not (-360.0 <= a <= 360.0 and -360.0 <= b <= 720.0):
            raise SimInputError(f"{where}.stuck_sector_deg: angles must lie in [-360, 720] deg, got {[a, b]}")
        if not 0.0 <= b - a <= 360.0:
            raise SimInputError(
                f"{where}.stuck_sector_deg: need from <= to and to - from <= 360 (CCW from 'from' to 'to'), got {[a, b]}")
        sector = (a, b)
    stuck_value = _real(f"{where}.stuck_value_m", entry.get("stuck_value_m", 0.0))
    if stuck_value < 0.0:
        raise SimInputError(f"{where}.stuck_value_m: must be >= 0 m (0.0 = no return), got {stuck_value}")
    return SensorFault(t_start, t_end, rate, sector, stuck_value)


def _wheel_slip(where: str, entry: Any) -> WheelSlip:
    if not isinstance(entry, dict):
        raise SimInputError(f"{where}: expected a mapping with keys {list(_SLIP_KEYS)}, got {type(entry).__name__}")
    _no_unknown(where, entry, _SLIP_KEYS)
    t_start, t_end = _window(where, entry)
    wheel = entry.get("wheel", "both")
    if wheel not in _WHEELS:
        raise SimInputError(f"{where}.wheel: must be one of {list(_WHEELS)}, got {wheel!r}")
    if "slip_factor" not in entry:
        raise SimInputError(f"{where}.slip_factor: missing (fraction of wheel rotation lost to spin, in [0, 1))")
    slip = _real(f"{where}.slip_factor", entry["slip_factor"])
    if not 0.0 <= slip < 1.0:
        raise SimInputError(f"{where}.slip_factor: must be in [0, 1) (0.5 = encoder counts double), got {slip}")
    return WheelSlip(t_start, t_end, wheel, slip)


def _describe(fault: SensorFault | WheelSlip) -> str:
    if isinstance(fault, WheelSlip):
        return f"{fault.wheel} wheel, slip_factor {fault.slip_factor:g}"
    parts = [f"dropout_rate {fault.dropout_rate:g}"]
    if fault.stuck_sector_deg is not None:
        a, b = fault.stuck_sector_deg
        parts.append(f"stuck sector [{a:g}, {b:g}] deg at {fault.stuck_value_m:g} m")
    return ", ".join(parts)


def _fault_dict(fault: SensorFault | WheelSlip) -> dict[str, Any]:
    d = dict(fault.__dict__)
    if isinstance(fault, SensorFault) and fault.stuck_sector_deg is not None:
        d["stuck_sector_deg"] = list(fault.stuck_sector_deg)
    return d
