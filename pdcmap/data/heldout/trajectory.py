"""The held-out style's camera planner: rover legs, orbits and scanning walks.

Its own rules (the training planner walks smoothed spline paths at 0.35-0.6 m/s with a
sinusoidal yaw sweep turned towards long sight lines, at 0.4-0.6 m or 1.2-1.6 m):

``rover``
    A ground robot, camera 0.25-0.6 m high: straight legs between open-space goals,
    driven with a trapezoidal speed profile (0.3-0.7 m/s, 0.5 m/s^2), turning in place
    at each corner (25-50 deg/s), sometimes pausing; fixed camera pitch -4..+10 deg with
    a little vibration.
``orbit``
    A slow circle (5-14 deg/s, radius 1.5-4 m, breathing by +-12 %) around a landmark
    (a table, a tank, a column, a plinth), camera 0.9-1.7 m high looking at it, with
    the pitch that looks at the landmark and a slow nod.
``scan``
    A person, camera 1.1-1.8 m high: straight legs walked at 0.6-1.0 m/s with a step
    bob, stopping at stations to pan 30-60 deg each way (at most 45 deg/s) and tilt
    between -25 and +15 deg.

Every position keeps ``clearance`` (0.35 m) from the walls and from everything whose
vertical extent overlaps the camera's height band: legs are straight lines checked on a
5 cm free-space raster of the room polygon, orbits are checked along the whole circle.
Poses are camera-to-world in the OpenCV convention (:func:`pdcmap.data.trajectory.camera_pose`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from pdcmap.data.heldout.builder import HeldoutScene
from pdcmap.data.heldout.geometry import points_in_polygon
from pdcmap.data.trajectory import FreeSpaceGrid, Trajectory, camera_pose

HELDOUT_MODES = ("rover", "orbit", "scan")


@dataclass
class HeldoutTrajectoryConfig:
    """Settings of the held-out camera planner (see the module docstring).

    Attributes
    ----------
    mode : str
        ``rover``, ``orbit``, ``scan`` or ``auto`` (drawn with ``mode_weights``).
    mode_weights : (float, float, float)
        Chances of rover, orbit and scan under ``auto``.
    clearance : float
        Minimum horizontal distance in metres to walls and obstacles.
    grid_resolution : float
        Cell size of the free-space raster in metres.
    rover_height, rover_speed, rover_accel, rover_turn_rate_deg, rover_pitch_deg
        Camera height (m), cruise speed (m/s), acceleration (m/s^2), turn-in-place rate
        (deg/s) and camera pitch (deg, positive looks up) of the rover.
    orbit_height, orbit_radius, orbit_rate_deg
        Camera height (m), circle radius (m) and angular speed (deg/s) of orbits.
    scan_height, scan_speed, scan_dwell_s, scan_pan_deg, scan_pan_rate_deg, scan_pitch_deg
        Camera height (m), walking speed (m/s), least time at a station (s), pan
        amplitude (deg), peak pan rate (deg/s) and tilt range (deg) of scanning walks.
    """

    mode: str = "auto"
    mode_weights: tuple[float, float, float] = (0.45, 0.25, 0.30)
    clearance: float = 0.35
    grid_resolution: float = 0.05
    rover_height: tuple[float, float] = (0.25, 0.6)
    rover_speed: tuple[float, float] = (0.3, 0.7)
    rover_accel: float = 0.5
    rover_turn_rate_deg: tuple[float, float] = (25.0, 50.0)
    rover_pitch_deg: tuple[float, float] = (-4.0, 10.0)
    orbit_height: tuple[float, float] = (0.9, 1.7)
    orbit_radius: tuple[float, float] = (1.5, 4.0)
    orbit_rate_deg: tuple[float, float] = (5.0, 14.0)
    scan_height: tuple[float, float] = (1.1, 1.8)
    scan_speed: tuple[float, float] = (0.6, 1.0)
    scan_dwell_s: tuple[float, float] = (2.0, 4.0)
    scan_pan_deg: tuple[float, float] = (30.0, 60.0)
    scan_pan_rate_deg: float = 45.0
    scan_pitch_deg: tuple[float, float] = (-25.0, 15.0)


def free_raster(scene: HeldoutScene, z_band: tuple[float, float], resolution: float = 0.05) -> FreeSpaceGrid:
    """Rasterise the room polygon minus the footprints of obstacles overlapping ``z_band``."""
    lo = scene.outline.min(axis=0) - 2 * resolution
    hi = scene.outline.max(axis=0) + 2 * resolution
    shape = np.ceil((hi - lo) / resolution).astype(int)
    xs = lo[0] + (np.arange(shape[0]) + 0.5) * resolution
    ys = lo[1] + (np.arange(shape[1]) + 0.5) * resolution
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    free = points_in_polygon(scene.outline, np.column_stack([gx.ravel(), gy.ravel()])).reshape(shape)
    pad = resolution * math.sqrt(0.5)  # a cell is blocked when its square may touch a footprint
    for ob in scene.obstacles:
        if ob.z_max <= z_band[0] or ob.z_min >= z_band[1]:
            continue
        poly = np.asarray(ob.polygon, dtype=np.float64)
        i0, j0 = np.maximum(np.floor((poly.min(axis=0) - pad - lo) / resolution).astype(int), 0)
        i1, j1 = np.minimum(np.ceil((poly.max(axis=0) + pad - lo) / resolution).astype(int), shape)
        if i0 >= i1 or j0 >= j1:
            continue
        px, py = gx[i0:i1, j0:j1].ravel(), gy[i0:i1, j0:j1].ravel()
        inside = np.ones(len(px), bool)
        if np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]) < 0:
            poly = poly[::-1]
        for (ax, ay), (bx, by) in zip(poly, np.roll(poly, -1, axis=0)):
            length = math.hypot(bx - ax, by - ay)
            if length > 1e-12:
                inside &= ((px - ax) * (by - ay) - (py - ay) * (bx - ax)) / length <= pad
        free[i0:i1, j0:j1] &= ~inside.reshape(i1 - i0, j1 - j0)
    distance = np.maximum(ndimage.distance_transform_edt(free) * resolution - pad, 0.0) * free
    return FreeSpaceGrid(free, distance, lo, resolution)


# ---- motion primitives (sampled at the frame rate) -------------------------------------------


def trapezoid(distance: float, v_max: float, accel: float, fps: float) -> np.ndarray:
    """Distance covered at each frame (excluding t = 0, ending at ``distance``) of a
    rest-to-rest trapezoidal (or triangular) speed profile."""
    distance = abs(float(distance))
    if distance < 1e-9:
        return np.zeros(0)
    t_acc = v_max / accel
    if distance < v_max * t_acc:  # triangular: never reaches v_max
        t_acc = math.sqrt(distance / accel)
        v_peak = accel * t_acc
        total = 2 * t_acc
    else:
        v_peak = v_max
        total = 2 * t_acc + (distance - v_max * t_acc) / v_max
    n = max(1, int(math.ceil(total * fps)))
    t = np.arange(1, n + 1) * (total / n)
    s = np.where(t < t_acc, 0.5 * accel * t ** 2,
                 np.where(t < total - t_acc, 0.5 * accel * t_acc ** 2 + v_peak * (t - t_acc),
                          distance - 0.5 * accel * (total - t) ** 2))
    return np.clip(s, 0.0, distance)


def _line_of_sight(safe: np.ndarray, grid: FreeSpaceGrid, a: np.ndarray, b: np.ndarray) -> bool:
    n = max(2, int(np.linalg.norm(b - a) / (0.5 * grid.resolution)) + 1)
    pts = a + (b - a) * np.linspace(0, 1, n)[:, None]
    ij = grid.cell(pts)
    ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < safe.shape[0]) & (ij[:, 1] < safe.shape[1])
    return bool(ok.all() and safe[ij[:, 0], ij[:, 1]].all())


def _straight_legs(path: np.ndarray, safe: np.ndarray, grid: FreeSpaceGrid) -> np.ndarray:
    """Corner points of a grid path reduced to straight, collision-free legs."""
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = i + 1
        while j + 1 < len(path) and _line_of_sight(safe, grid, path[i], path[j + 1]):
            j += 1
        out.append(path[j])
        i = j
    return np.array(out)


def _next_goal(grid: FreeSpaceGrid, safe: np.ndarray, open_cells: np.ndarray, current: np.ndarray,
               visited: list[np.ndarray], rng: np.random.Generator, min_leg: float) -> np.ndarray | None:
    """An open-space goal: weight ~ sqrt(distance from here) x distance from past goals x openness."""
    if len(open_cells) == 0:
        return None
    pts = grid.centre(open_cells)
    d_cur = np.linalg.norm(pts - current, axis=1)
    d_vis = np.min(np.stack([np.linalg.norm(pts - v, axis=1) for v in visited]), axis=0)
    openness = np.minimum(grid.distance[open_cells[:, 0], open_cells[:, 1]], 2.0)
    w = np.sqrt(d_cur) * (0.3 + np.minimum(d_vis, 6.0)) * openness * (d_cur >= min_leg)
    if w.sum() <= 0:
        return None
    return pts[rng.choice(len(pts), p=w / w.sum())]


def _route(grid: FreeSpaceGrid, safe: np.ndarray, cost: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Straight legs from ``a`` to ``b`` (world points) through the safe cells."""
    mcp = MCP_Geometric(cost)
    ia, ib = tuple(grid.cell(a[None])[0]), tuple(grid.cell(b[None])[0])
    mcp.find_costs([ia], [ib])
    cells = np.array(mcp.traceback(ib))
    pts = grid.centre(cells)
    pts[0], pts[-1] = a, b
    return _straight_legs(pts, safe, grid)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Motion:
    """Frames accumulated as arrays of x, y, yaw and an extra pitch."""

    def __init__(self, fps: float, xy: np.ndarray, yaw: float):
        self.fps = fps
        self.xy = [np.asarray(xy, dtype=np.float64)[None]]
        self.yaw = [np.array([yaw])]
        self.pitch = [np.zeros(1)]
        self.moving = [np.zeros(1, bool)]
        self.n = 1

    @property
    def here(self) -> np.ndarray:
        return self.xy[-1][-1]

    @property
    def heading(self) -> float:
        return float(self.yaw[-1][-1])

    def _append(self, xy, yaw, pitch, moving) -> None:
        self.xy.append(xy)
        self.yaw.append(yaw)
        self.pitch.append(pitch)
        self.moving.append(moving)
        self.n += len(yaw)

    def turn_to(self, target: float, rate: float, accel: float) -> None:
        delta = _wrap(target - self.heading)
        s = trapezoid(delta, rate, accel, self.fps) * (1 if delta >= 0 else -1)
        if len(s):
            self._append(np.repeat(self.here[None], len(s), 0), self.heading + s, np.zeros(len(s)),
                         np.zeros(len(s), bool))

    def drive_to(self, goal: np.ndarray, speed: float, accel: float) -> None:
        a = self.here
        L = float(np.linalg.norm(goal - a))
        s = trapezoid(L, speed, accel, self.fps)
        if len(s):
            self._append(a + (goal - a) * (s / L)[:, None], np.full(len(s), self.heading), np.zeros(len(s)),
                         np.ones(len(s), bool))

    def dwell(self, seconds: float, yaw_offset=None, pitch=None) -> None:
        n = max(1, int(round(seconds * self.fps)))
        t = np.arange(1, n + 1) / self.fps
        yaw = self.heading + (yaw_offset(t) if yaw_offset is not None else 0.0)
        self._append(np.repeat(self.here[None], n, 0), np.broadcast_to(yaw, (n,)).astype(np.float64),
                     pitch(t) if pitch is not None else np.zeros(n), np.zeros(n, bool))
        # Pans end where they began: keep the heading.

    def arrays(self, n_frames: int):
        xy = np.concatenate(self.xy)[:n_frames]
        yaw = np.concatenate(self.yaw)[:n_frames]
        pitch = np.concatenate(self.pitch)[:n_frames]
        moving = np.concatenate(self.moving)[:n_frames]
        if len(yaw) < n_frames:  # the plan ran out: hold the last pose
            k = n_frames - len(yaw)
            xy = np.concatenate([xy, np.repeat(xy[-1:], k, 0)])
            yaw = np.concatenate([yaw, np.full(k, yaw[-1])])
            pitch = np.concatenate([pitch, np.full(k, pitch[-1])])
            moving = np.concatenate([moving, np.zeros(k, bool)])
        return xy, yaw, pitch, moving


def _legs_motion(grid, safe, rng, n_frames, fps, speed, accel, turn_rate, min_leg, dwell) -> _Motion:
    """Straight legs between open-space goals, turning in place at the corners;
    ``dwell(motion)`` is called at each goal (pauses, pans)."""
    cells = np.argwhere(safe)
    open_thr = min(max(1.0, float(np.percentile(grid.distance[safe], 60))), 2.0)
    open_cells = np.argwhere(safe & (grid.distance >= open_thr))
    if len(open_cells) < 10:
        open_cells = cells
    cost = np.where(safe, 1.0 + 2.0 * np.exp(-grid.distance / 0.5), np.inf)
    start = grid.centre(open_cells[rng.integers(len(open_cells))])
    m = _Motion(fps, start, float(rng.uniform(-math.pi, math.pi)))
    visited = [start]
    for _ in range(200):
        if m.n >= n_frames:
            break
        goal = _next_goal(grid, safe, open_cells, m.here, visited, rng, min_leg)
        if goal is None:
            m.turn_to(m.heading + math.pi, turn_rate, 2 * turn_rate)
            m.dwell(1.0)
            continue
        for corner in _route(grid, safe, cost, m.here, goal)[1:]:
            if np.linalg.norm(corner - m.here) < 1e-6:
                continue
            heading = math.atan2(corner[1] - m.here[1], corner[0] - m.here[0])
            if m.n == 1:  # start facing the first leg, not a random wall
                m.yaw[0] = np.array([heading])
            m.turn_to(heading, turn_rate, 2 * turn_rate)
            m.drive_to(corner, speed, accel)
        visited.append(goal)
        dwell(m)
    return m


def _rover(grid, safe, rng, n_frames, fps, cfg: HeldoutTrajectoryConfig):
    speed = float(rng.uniform(*cfg.rover_speed))
    turn = math.radians(float(rng.uniform(*cfg.rover_turn_rate_deg)))

    def pause(m: _Motion) -> None:
        if rng.random() < 0.3:
            m.dwell(float(rng.uniform(0.5, 1.5)))

    m = _legs_motion(grid, safe, rng, n_frames, fps, speed, cfg.rover_accel, turn, 1.5, pause)
    xy, yaw, extra, moving = m.arrays(n_frames)
    t = np.arange(n_frames) / fps
    pitch0 = math.radians(float(rng.uniform(*cfg.rover_pitch_deg)))
    # Vibration while driving: filtered noise of ~0.3 deg and a few millimetres.
    shake = ndimage.gaussian_filter1d(rng.standard_normal((n_frames, 3)), 1.5, axis=0)
    shake /= max(float(shake.std()), 1e-9)
    drive = ndimage.gaussian_filter1d(moving.astype(float), 3.0)
    pitch = pitch0 + math.radians(0.3) * shake[:, 0] * drive
    roll = math.radians(0.3) * shake[:, 1] * drive
    height = float(rng.uniform(*cfg.rover_height))
    z = height + 0.003 * shake[:, 2] * drive
    return xy, z, yaw, pitch, roll, height, t


def _scan(grid, safe, rng, n_frames, fps, cfg: HeldoutTrajectoryConfig):
    speed = float(rng.uniform(*cfg.scan_speed))
    lo_p, hi_p = (math.radians(x) for x in cfg.scan_pitch_deg)

    def station(m: _Motion) -> None:
        amp = math.radians(float(rng.uniform(*cfg.scan_pan_deg)))
        # One pan left, right and back, no faster than the pan rate allows.
        T = max(float(rng.uniform(*cfg.scan_dwell_s)), 2 * math.pi * amp / math.radians(cfg.scan_pan_rate_deg))
        p_a, p_b = float(rng.uniform(lo_p, hi_p)), float(rng.uniform(lo_p, hi_p))
        m.dwell(T, yaw_offset=lambda t: amp * np.sin(2 * math.pi * t / T),
                pitch=lambda t: p_a + (p_b - p_a) * 0.5 * (1 - np.cos(2 * math.pi * t / T)))

    m = _legs_motion(grid, safe, rng, n_frames, fps, speed, 0.8, math.radians(70.0), 2.0, station)
    xy, yaw, extra, moving = m.arrays(n_frames)
    t = np.arange(n_frames) / fps
    walk_pitch = math.radians(float(rng.uniform(-12.0, 0.0)))
    walking = ndimage.gaussian_filter1d(moving.astype(float), 0.3 * fps)
    pitch = ndimage.gaussian_filter1d(np.where(moving, walk_pitch, extra), 0.2 * fps)
    step_hz = float(rng.uniform(1.7, 2.1))
    height = float(rng.uniform(*cfg.scan_height))
    z = height + 0.015 * np.sin(2 * math.pi * step_hz * t) * walking
    roll = math.radians(1.0) * np.sin(math.pi * step_hz * t) * walking
    yaw = ndimage.gaussian_filter1d(yaw, 0.1 * fps)
    return xy, z, yaw, pitch, roll, height, t


def _orbit(scene, grid, safe, rng, n_frames, fps, cfg: HeldoutTrajectoryConfig):
    """A circle around a landmark, entirely in the safe cells; None if none fits."""
    rate = math.radians(float(rng.uniform(*cfg.orbit_rate_deg))) * (1 if rng.random() < 0.5 else -1)
    t = np.arange(n_frames) / fps
    candidates = list(scene.landmarks)
    for _ in range(40):
        if candidates and rng.random() < 0.85:
            c = np.asarray(candidates[int(rng.integers(len(candidates)))], dtype=np.float64)
        else:
            cells = np.argwhere(safe)
            c = np.append(grid.centre(cells[rng.integers(len(cells))]), 1.0)
        r0 = float(rng.uniform(*cfg.orbit_radius))
        phase0, breathe = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(6.0, 12.0))
        angle = phase0 + rate * t
        r = r0 * (1 + 0.12 * np.sin(2 * math.pi * t / breathe + float(rng.uniform(0, 2 * math.pi))))
        xy = c[:2] + np.column_stack([np.cos(angle), np.sin(angle)]) * r[:, None]
        ij = grid.cell(xy)
        inb = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < safe.shape[0]) & (ij[:, 1] < safe.shape[1])
        if not inb.all() or not safe[ij[:, 0], ij[:, 1]].all():
            continue
        height = float(rng.uniform(*cfg.orbit_height))
        z = height + 0.08 * np.sin(2 * math.pi * t / float(rng.uniform(8.0, 15.0)))
        to_c = c[:2] - xy
        drift = math.radians(10.0) * np.sin(2 * math.pi * t / float(rng.uniform(7.0, 13.0)) + float(rng.uniform(0, 6)))
        yaw = np.unwrap(np.arctan2(to_c[:, 1], to_c[:, 0])) + drift
        pitch = np.arctan2(c[2] - z, np.linalg.norm(to_c, axis=1)) + math.radians(3.0) * np.sin(
            2 * math.pi * t / float(rng.uniform(5.0, 9.0)))
        roll = np.zeros(n_frames)
        return xy, z, yaw, pitch, roll, height, t
    return None


def plan_heldout_trajectory(scene: HeldoutScene, n_frames: int, fps: float, rng: np.random.Generator,
                            config: HeldoutTrajectoryConfig | None = None, start_time: float = 0.0) -> Trajectory:
    """Plan a collision-free camera path of ``n_frames`` poses at ``fps`` through a held-out scene.

    Parameters
    ----------
    scene : HeldoutScene
    n_frames : int
    fps : float
    rng : numpy.random.Generator
        Source of all randomness.
    config : HeldoutTrajectoryConfig, optional
    start_time : float
        Timestamp of the first pose in seconds.

    Returns
    -------
    Trajectory
        ``mode`` is ``rover``, ``orbit`` or ``scan`` (an orbit that finds no circle
        that fits falls back to a rover path).

    Raises
    ------
    ValueError
        Bad mode, ``n_frames < 1``, or no free space with the clearance.
    """
    cfg = config or HeldoutTrajectoryConfig()
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    mode = cfg.mode
    if mode == "auto":
        w = np.asarray(cfg.mode_weights, dtype=np.float64)
        mode = HELDOUT_MODES[int(rng.choice(3, p=w / w.sum()))]
    if mode not in HELDOUT_MODES:
        raise ValueError(f"held-out trajectory mode must be one of {', '.join(HELDOUT_MODES)} or auto, "
                         f"got {cfg.mode!r}")
    top = {"rover": cfg.rover_height, "orbit": cfg.orbit_height, "scan": cfg.scan_height}[mode][1]
    grid = free_raster(scene, (0.02, top + 0.35), cfg.grid_resolution)
    safe = grid.distance >= cfg.clearance + 0.5 * cfg.grid_resolution
    labels, n = ndimage.label(safe, structure=np.ones((3, 3)))
    if n == 0:
        raise ValueError(f"held-out scene {scene.family}/{scene.seed} has no free space with clearance "
                         f"{cfg.clearance} m")
    sizes = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    safe = labels == (1 + int(np.argmax(sizes)))
    out = None
    if mode == "orbit":
        out = _orbit(scene, grid, safe, rng, n_frames, fps, cfg)
        if out is None:
            mode = "rover"
    if mode == "rover":
        out = _rover(grid, safe, rng, n_frames, fps, cfg)
    elif mode == "scan":
        out = _scan(grid, safe, rng, n_frames, fps, cfg)
    xy, z, yaw, pitch, roll, height, t = out
    poses = np.stack([camera_pose((xy[k, 0], xy[k, 1], z[k]), yaw[k], pitch[k], roll[k]) for k in range(n_frames)])
    return Trajectory(poses=poses, timestamps=start_time + t, mode=mode, height=height)
