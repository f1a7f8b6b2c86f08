"""A scripted route follower: pure pursuit on the true pose.

It stands in for a human operator who drives each robot along its world's
route. It sees the *true* pose (from `infos["pose"]`), never what SLAM sees.

Progress along the polyline is tracked as an arc length that only moves
forward, so a route that crosses itself or returns to its start is followed
in order instead of jumping to the nearest segment.
"""

from __future__ import annotations

import numpy as np

from sim.errors import SimInputError


class PurePursuit:
    """Pure-pursuit controller along a waypoint polyline.

    Args:
        route: (K, 2) waypoints in the world frame, K >= 2.
        lookahead_m: distance along the route to the pursued point.
        v_max: top linear speed (m/s).
        w_max: top angular speed (rad/s).
        goal_tol_m: the route is done when the robot is this close to the last
            waypoint after having travelled (nearly) all of the route.

    Raises:
        SimInputError: on a bad route or non-positive parameters.
    """

    #: Heading error (rad) beyond which the robot turns in place.
    TURN_IN_PLACE_RAD = np.pi / 2
    #: Another robot ahead and closer than this triggers keep-right passing.
    AVOID_RADIUS_M = 0.9
    #: Lateral shift of the pursued point while passing.
    PASS_OFFSET_M = 0.3

    def __init__(
        self,
        route: np.ndarray,
        lookahead_m: float = 0.3,
        v_max: float = 0.22,
        w_max: float = 2.84,
        goal_tol_m: float = 0.05,
    ) -> None:
        pts = np.asarray(route, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise SimInputError(f"PurePursuit: route must be (K>=2, 2), got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise SimInputError("PurePursuit: route has NaN or inf waypoints")
        for name, val in (("lookahead_m", lookahead_m), ("v_max", v_max), ("w_max", w_max), ("goal_tol_m", goal_tol_m)):
            if not (np.isfinite(val) and val > 0):
                raise SimInputError(f"PurePursuit: {name} must be > 0, got {val}")
        # Drop repeated waypoints: zero-length segments have no direction.
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
        self.route = pts[keep]
        if self.route.shape[0] < 2:
            raise SimInputError("PurePursuit: route has fewer than 2 distinct waypoints")
        self.lookahead_m = float(lookahead_m)
        self.v_max = float(v_max)
        self.w_max = float(w_max)
        self.goal_tol_m = float(goal_tol_m)
        seg = np.diff(self.route, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        self._seg_dir = seg / self._seg_len[:, None]
        self._s_start = np.r_[0.0, np.cumsum(self._seg_len)[:-1]]
        self.length_m = float(self._seg_len.sum())
        self.progress_m = 0.0
        self.done = False

    def reset(self) -> None:
        """Start the route again from its first waypoint."""
        self.progress_m = 0.0
        self.done = False

    def _point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length_m)
        i = int(np.clip(np.searchsorted(self._s_start, s, side="right") - 1, 0, len(self._seg_len) - 1))
        return self.route[i] + self._seg_dir[i] * (s - self._s_start[i])

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the closest route point within a forward window."""
        rel = xy[None, :] - self.route[:-1]
        t = np.clip(np.einsum("ij,ij->i", rel, self._seg_dir), 0.0, self._seg_len)
        s_cand = self._s_start + t
        dist = np.linalg.norm(rel - self._seg_dir * t[:, None], axis=1)
        # Only look a little ahead of the current progress: a loop passes near
        # its own start, and the robot must not skip to the end.
        window = (s_cand >= self.progress_m - 1e-9) & (s_cand <= self.progress_m + 2.0 * self.lookahead_m)
        if not np.any(window):
            return self.progress_m
        idx = np.flatnonzero(window)
        best = idx[np.argmin(dist[idx])]
        return max(self.progress_m, float(s_cand[best]))

    def action(self, pose: np.ndarray, others_xy: np.ndarray | None = None) -> tuple[float, float]:
        """Command for the current true pose.

        Args:
            pose: (3,) x, y, yaw in the world frame.
            others_xy: (M, 2) positions of other robots. One ahead within
                `AVOID_RADIUS_M` makes this robot keep right (the pursued point
                moves `PASS_OFFSET_M` to its right) at reduced speed, so two
                robots meeting head-on pass each other as road traffic does.

        Returns:
            (v, w): linear (m/s) and angular (rad/s) speed, within the limits;
            (0, 0) once the route is done.
        """
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SimInputError(f"PurePursuit.action: pose must be 3 finite numbers, got {pose!r}")
        if self.done:
            return 0.0, 0.0
        xy, yaw = p[:2], p[2]
        self.progress_m = self._project(xy)
        goal = self.route[-1]
        dist_goal = float(np.linalg.norm(goal - xy))
        near_end = self.progress_m >= self.length_m - self.lookahead_m
        if near_end and dist_goal <= self.goal_tol_m:
            self.done = True
            return 0.0, 0.0
        target = goal if near_end else self._point_at(self.progress_m + self.lookahead_m)
        d = target - xy
        c, s = np.cos(yaw), np.sin(yaw)
        x_r, y_r = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        passing = False
        if others_xy is not None and len(others_xy):
            rel = np.asarray(others_xy, dtype=np.float64).reshape(-1, 2) - xy
            ox, oy = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
            dist = np.hypot(ox, oy)
            ahead = (dist < self.AVOID_RADIUS_M) & (ox > 0) & (np.abs(oy) < 0.5)
            if np.any(ahead):
                passing = True
                y_r -= self.PASS_OFFSET_M
        alpha = float(np.arctan2(y_r, x_r))
        if abs(alpha) > self.TURN_IN_PLACE_RAD:
            return 0.0, float(np.copysign(self.w_max, alpha))
        ld = max(float(np.hypot(x_r, y_r)), 1e-6)
        kappa = 2.0 * np.sin(alpha) / ld
        # Slow down for sharp turns (cos of the heading error) and near the goal,
        # then keep w = v * kappa within w_max.
        v = self.v_max * max(np.cos(alpha), 0.0) ** 2
        if near_end:
            v = min(v, max(dist_goal, 0.02) * 1.5)
        if passing:
            v *= 0.5
        if abs(kappa) * v > self.w_max:
            v = self.w_max / abs(kappa)
        w = float(np.clip(v * kappa, -self.w_max, self.w_max))
        return float(v), w
