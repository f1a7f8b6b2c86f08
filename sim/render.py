"""Top-down RGB image of a world, drawn with OpenCV on a numpy array.

No OpenGL: it runs headless anywhere. Image rows go down while world y goes
up, so y is flipped; `px_per_m` sets the scale, and a scale bar is drawn.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

# BGR is irrelevant here: the array is treated as RGB throughout.
_BACKGROUND = (255, 255, 255)
_OBSTACLE = (60, 60, 60)
_ROBOT_COLOURS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14),
                  (148, 103, 189), (140, 86, 75), (227, 119, 194), (23, 190, 207)]
_MAX_PIXELS = 4096 * 4096


def robot_colour(i: int) -> tuple[int, int, int]:
    """The RGB colour robot `i` is drawn in."""
    return _ROBOT_COLOURS[i % len(_ROBOT_COLOURS)]


class _Frame:
    """World metres to image pixels."""

    def __init__(self, bounds: Sequence[float], px_per_m: float, margin_m: float) -> None:
        xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        self.x0 = xmin - margin_m
        self.y1 = ymax + margin_m
        self.ppm = float(px_per_m)
        self.width = int(np.ceil((xmax - xmin + 2 * margin_m) * self.ppm))
        self.height = int(np.ceil((ymax - ymin + 2 * margin_m) * self.ppm))

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        cols = (xy[:, 0] - self.x0) * self.ppm
        rows = (self.y1 - xy[:, 1]) * self.ppm
        return np.round(np.stack([cols, rows], axis=1)).astype(np.int32)


def _box_corners(box) -> np.ndarray:
    hx, hy = 0.5 * float(box.sx), 0.5 * float(box.sy)
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([box.x, box.y])


def render_topdown(
    spec,
    *,
    robot_poses: np.ndarray | None = None,
    robot_radius_m: float | Sequence[float] = 0.1,
    beam_hits: Sequence[np.ndarray] | None = None,
    routes: Sequence[np.ndarray] | None = None,
    trails: Sequence[np.ndarray] | None = None,
    px_per_m: float = 80.0,
    margin_m: float = 0.25,
) -> np.ndarray:
    """Draw a world with its robots, their last beams, routes and trails.

    Args:
        spec: a `sim.worlds.WorldSpec` (uses `bounds`, `boxes`, `cylinders`).
        robot_poses: (R, 3) true poses x, y, yaw in the world frame.
        robot_radius_m: footprint radius, one for all or one per robot.
        beam_hits: per robot, (n, 2) world points where its beams hit.
        routes: per robot, (K, 2) waypoints (drawn thin).
        trails: per robot, (T, 2) driven positions (drawn thicker).
        px_per_m: image scale.
        margin_m: white border around the world bounds.

    Returns:
        (H, W, 3) uint8 RGB image.

    Raises:
        ValueError: if the image would be unreasonably large or the scale is not positive.
    """
    if not (np.isfinite(px_per_m) and px_per_m > 0):
        raise ValueError(f"render_topdown: px_per_m must be > 0, got {px_per_m}")
    fr = _Frame(spec.bounds, px_per_m, margin_m)
    if fr.width * fr.height > _MAX_PIXELS or fr.width <= 0 or fr.height <= 0:
        raise ValueError(f"render_topdown: image of {fr.width}x{fr.height} px; lower px_per_m")
    img = np.full((fr.height, fr.width, 3), _BACKGROUND, dtype=np.uint8)

    for box in spec.boxes:
        cv2.fillPoly(img, [fr.px(_box_corners(box))], _OBSTACLE, lineType=cv2.LINE_AA)
    for cyl in spec.cylinders:
        centre = fr.px([cyl.x, cyl.y])[0]
        cv2.circle(img, tuple(int(v) for v in centre), max(1, int(round(cyl.radius * fr.ppm))),
                   _OBSTACLE, thickness=-1, lineType=cv2.LINE_AA)

    for i, route in enumerate(routes or []):
        pts = fr.px(route)
        faded = tuple(int(255 - 0.7 * (255 - c)) for c in robot_colour(i))
        cv2.polylines(img, [pts], isClosed=False, color=faded, thickness=1, lineType=cv2.LINE_AA)
    for i, trail in enumerate(trails or []):
        if len(trail) >= 2:
            cv2.polylines(img, [fr.px(trail)], isClosed=False, color=robot_colour(i), thickness=2,
                          lineType=cv2.LINE_AA)

    poses = np.zeros((0, 3)) if robot_poses is None else np.asarray(robot_poses, dtype=np.float64).reshape(-1, 3)
    radii = np.broadcast_to(np.asarray(robot_radius_m, dtype=np.float64), (len(poses),))
    for i, hits in enumerate(beam_hits or []):
        hits = np.asarray(hits, dtype=np.float64).reshape(-1, 2)
        hits = hits[np.all(np.isfinite(hits), axis=1)]
        if i < len(poses) and len(hits):
            origin = tuple(int(v) for v in fr.px(poses[i, :2])[0])
            ray_colour = tuple(int(255 - 0.15 * (255 - c)) for c in robot_colour(i))
            for p in fr.px(hits):
                cv2.line(img, origin, (int(p[0]), int(p[1])), ray_colour, 1, cv2.LINE_4)
        for p in fr.px(hits):
            cv2.circle(img, (int(p[0]), int(p[1])), 2, robot_colour(i), -1, cv2.LINE_AA)

    for i, (pose, r) in enumerate(zip(poses, radii)):
        centre = tuple(int(v) for v in fr.px(pose[:2])[0])
        r_px = max(2, int(round(r * fr.ppm)))
        cv2.circle(img, centre, r_px, robot_colour(i), -1, cv2.LINE_AA)
        tip = pose[:2] + r * 1.6 * np.array([np.cos(pose[2]), np.sin(pose[2])])
        cv2.line(img, centre, tuple(int(v) for v in fr.px(tip)[0]), (0, 0, 0), 2, cv2.LINE_AA)

    _scale_bar(img, fr)
    return img


def _scale_bar(img: np.ndarray, fr: _Frame) -> None:
    """A bar of a round length (0.5, 1, 2, 5 m ...) in the lower-left corner."""
    target_m = 0.2 * fr.width / fr.ppm
    nice = [0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
    length_m = max([n for n in nice if n <= target_m] or [nice[0]])
    length_px = int(round(length_m * fr.ppm))
    x0, y0 = 8, img.shape[0] - 8
    cv2.rectangle(img, (x0, y0 - 4), (x0 + length_px, y0), (0, 0, 0), -1)
    label = f"{length_m:g} m"
    cv2.putText(img, label, (x0 + length_px + 4, y0), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)


def beam_hit_points(pose_world: np.ndarray, laser_offset: Sequence[float], angles_rad: np.ndarray,
                    ranges_m: np.ndarray) -> np.ndarray:
    """World (x, y) of each return of one scan; no-returns (0.0, NaN) dropped.

    Args:
        pose_world: (3,) robot pose.
        laser_offset: (x, y, [z,] yaw) of the laser in the base frame (last item is yaw).
        angles_rad: (n,) beam bearings in the laser frame.
        ranges_m: (n,) readings.

    Returns:
        (m, 2) points.
    """
    x, y, yaw = (float(v) for v in pose_world)
    off = list(laser_offset)
    lx, ly, lyaw = float(off[0]), float(off[1]), float(off[-1])
    c, s = np.cos(yaw), np.sin(yaw)
    ox, oy = x + c * lx - s * ly, y + s * lx + c * ly
    r = np.asarray(ranges_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(r) & (r > 0)
    a = yaw + lyaw + np.asarray(angles_rad, dtype=np.float64)[ok]
    return np.stack([ox + r[ok] * np.cos(a), oy + r[ok] * np.sin(a)], axis=1)
