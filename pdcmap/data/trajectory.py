"""Camera trajectories through a scene: smooth, collision-free walks with yaw sweeps.

The planner rasterises the scene's walkable floor and the footprints of everything a
camera carrier could bump into (a robot, or a person holding the camera) into a 2D grid,
keeps the cells at least ``clearance`` from any obstacle, and links random goals (chosen
to explore the scene) with cost-weighted shortest paths that prefer the middle of free
space. The path is smoothed (Gaussian smoothing, then a cubic spline through it) as long
as it keeps the clearance, walked at a varying speed, and sampled at the frame rate. The
view heading follows the path with a sinusoidal yaw sweep; hand-held walks add pitch,
roll and a step bob.

Poses are camera-to-world ``T_WC`` in the OpenCV camera convention (x right, y down,
z forward) over the scene's z-up world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.interpolate import make_interp_spline
from skimage.graph import MCP_Geometric

from pdcmap.data.raycast import make_caster
from pdcmap.data.scenes import Scene

# Camera axes in the world for yaw = pitch = roll = 0: looking along +x, x_c = -y, y_c = -z.
_R_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass
class TrajectoryConfig:
    """Settings of the synthetic camera walks.

    Attributes
    ----------
    mode : str
        ``robot`` (camera at 0.4-0.6 m), ``handheld`` (1.2-1.6 m), or ``auto`` (a seeded
        choice per sequence).
    robot_height, handheld_height : (float, float)
        Ranges of the camera height in metres.
    speed : (float, float)
        Range of the mean walking speed in m/s.
    clearance : float
        Minimum horizontal distance in metres from the camera to any obstacle.
    grid_resolution : float
        Cell size of the free-space grid in metres.
    smoothing_m : float
        Gaussian smoothing length of the planned path (reduced where the clearance
        would be violated).
    yaw_sweep_deg, yaw_sweep_period_s : (float, float)
        Ranges of the amplitude and period of the sinusoidal yaw sweep about the
        heading.
    robot_pitch_deg, handheld_pitch_deg : (float, float)
        Ranges of the mean pitch (negative looks down).
    handheld_roll_deg : float
        Amplitude of the hand-held roll wobble.
    handheld_bob_m : float
        Amplitude of the hand-held vertical step bob.
    min_goal_distance : float
        Goals are at least this far (metres) from the current position.
    look_at_open_space : bool
        Turn the view from the walking direction towards long sight lines (up to
        ``look_around_deg``), as people and robots look into a room, not at a wall.
    max_yaw_rate_deg : float
        The view turns at most this fast (deg/s), e.g. when the path turns back.
    """

    mode: str = "auto"
    robot_height: tuple[float, float] = (0.4, 0.6)
    handheld_height: tuple[float, float] = (1.2, 1.6)
    speed: tuple[float, float] = (0.35, 0.6)
    clearance: float = 0.3
    grid_resolution: float = 0.05
    smoothing_m: float = 0.6
    yaw_sweep_deg: tuple[float, float] = (10.0, 30.0)
    yaw_sweep_period_s: tuple[float, float] = (5.0, 10.0)
    robot_pitch_deg: tuple[float, float] = (-6.0, 4.0)
    handheld_pitch_deg: tuple[float, float] = (-20.0, -4.0)
    handheld_roll_deg: float = 2.0
    handheld_bob_m: float = 0.012
    min_goal_distance: float = 2.0
    look_at_open_space: bool = True
    look_around_deg: float = 70.0
    max_yaw_rate_deg: float = 90.0


@dataclass
class Trajectory:
    """A sampled camera trajectory.

    Attributes
    ----------
    poses : ndarray, (N, 4, 4) float64
        Camera-to-world poses.
    timestamps : ndarray, (N,) float64
        Seconds.
    mode : str
        ``robot`` or ``handheld``.
    height : float
        Nominal camera height in metres.
    """

    poses: np.ndarray
    timestamps: np.ndarray
    mode: str
    height: float

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in metres."""
        return self.poses[:, :3, 3]

    @property
    def length(self) -> float:
        """Path length in metres."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum()) if len(self.poses) > 1 else 0.0


@dataclass
class FreeSpaceGrid:
    """A 2D grid over the floor: cell ``(i, j)`` has its centre at ``origin + (i + 0.5, j + 0.5) * resolution``.

    Attributes
    ----------
    free : ndarray, (NX, NY) bool
        Walkable cells not covered by any obstacle in the height band.
    distance : ndarray, (NX, NY) float64
        Conservative distance in metres from each cell centre to the nearest blocked
        cell (0 on blocked cells).
    origin : ndarray, (2,)
    resolution : float
    """

    free: np.ndarray
    distance: np.ndarray
    origin: np.ndarray
    resolution: float

    def cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices (N, 2) of world points (N, 2)."""
        return np.floor((np.asarray(xy) - self.origin) / self.resolution).astype(np.int64)

    def centre(self, ij: np.ndarray) -> np.ndarray:
        """World coordinates (N, 2) of cell centres (N, 2)."""
        return self.origin + (np.asarray(ij, dtype=np.float64) + 0.5) * self.resolution

    def distance_at(self, xy: np.ndarray) -> np.ndarray:
        """Bilinearly interpolated :attr:`distance` at world points (N, 2); 0 outside the grid."""
        g = (np.asarray(xy, dtype=np.float64).reshape(-1, 2) - self.origin) / self.resolution - 0.5
        return ndimage.map_coordinates(self.distance, g.T, order=1, mode="constant", cval=0.0)


def free_space_grid(scene: Scene, z_range: tuple[float, float] = (0.02, 1.9),
                    resolution: float = 0.05) -> FreeSpaceGrid:
    """Rasterise the walkable floor minus obstacle footprints in a height band.

    Parameters
    ----------
    scene : Scene
    z_range : (float, float)
        Obstacles whose vertical extent overlaps this band (metres) block their cells.
    resolution : float
        Cell size in metres.

    Returns
    -------
    FreeSpaceGrid
        Footprints are rasterised conservatively: a cell is blocked when its square may
        touch an obstacle.
    """
    rects = np.array(scene.walkable, dtype=np.float64).reshape(-1, 4)
    lo = rects[:, :2].min(axis=0) - 2 * resolution
    hi = rects[:, 2:].max(axis=0) + 2 * resolution
    shape = np.ceil((hi - lo) / resolution).astype(int)
    xs = lo[0] + (np.arange(shape[0]) + 0.5) * resolution
    ys = lo[1] + (np.arange(shape[1]) + 0.5) * resolution
    free = np.zeros(shape, dtype=bool)
    for x0, y0, x1, y1 in rects:
        free[np.ix_((xs >= x0) & (xs <= x1), (ys >= y0) & (ys <= y1))] = True
    inflate = resolution * math.sqrt(0.5)
    z0, z1 = z_range
    for ob in scene.obstacles:
        if ob.z_max <= z0 or ob.z_min >= z1:
            continue
        poly = np.asarray(ob.polygon, dtype=np.float64)
        pmin, pmax = poly.min(axis=0) - inflate, poly.max(axis=0) + inflate
        i0, j0 = np.maximum(np.floor((pmin - lo) / resolution).astype(int), 0)
        i1, j1 = np.minimum(np.ceil((pmax - lo) / resolution).astype(int), shape)
        if i0 >= i1 or j0 >= j1:
            continue
        gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
        inside = _inside_convex(poly, gx.ravel(), gy.ravel(), inflate).reshape(gx.shape)
        free[i0:i1, j0:j1] &= ~inside
    edt = ndimage.distance_transform_edt(free)
    distance = np.maximum(edt * resolution - inflate, 0.0) * free
    return FreeSpaceGrid(free, distance, lo, resolution)


def _inside_convex(poly: np.ndarray, x: np.ndarray, y: np.ndarray, inflate: float) -> np.ndarray:
    """Points within ``inflate`` of a convex polygon (by its edge half-planes)."""
    # Orient counter-clockwise.
    area = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area < 0:
        poly = poly[::-1]
    inside = np.ones(len(x), dtype=bool)
    nxt = np.roll(poly, -1, axis=0)
    for (ax, ay), (bx, by) in zip(poly, nxt):
        ex, ey = bx - ax, by - ay
        length = math.hypot(ex, ey)
        if length < 1e-12:
            continue
        # Outward normal of a counter-clockwise edge is (ey, -ex).
        signed = ((x - ax) * ey - (y - ay) * ex) / length
        inside &= signed <= inflate
    return inside


def camera_rotation(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation (3, 3) of a camera heading ``yaw`` (radians about world z,
    0 = looking along +x), tilted up by ``pitch`` and rolled by ``roll`` about its optical axis."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    Rroll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ _R_LEVEL @ Rx @ Rroll


def camera_pose(position, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world pose (4, 4) at ``position`` (3,) with :func:`camera_rotation`."""
    T = np.eye(4)
    T[:3, :3] = camera_rotation(yaw, pitch, roll)
    T[:3, 3] = position
    return T


def _explore_goal(grid: FreeSpaceGrid, safe: np.ndarray, visited: np.ndarray, current: np.ndarray,
                  rng: np.random.Generator, min_dist: float) -> np.ndarray | None:
    """A safe cell far from the visited ones (probability ~ squared distance), or None."""
    cells = np.argwhere(safe)
    if len(cells) == 0:
        return None
    d_cur = np.linalg.norm((cells - current) * grid.resolution, axis=1)
    far = d_cur >= min(min_dist, d_cur.max() * 0.7)
    if not far.any():
        return None
    d_vis = ndimage.distance_transform_edt(~visited)[cells[:, 0], cells[:, 1]] * grid.resolution
    w = (d_vis + 0.2) ** 2 * far
    if w.sum() <= 0:
        return None
    return cells[rng.choice(len(cells), p=w / w.sum())]


def _plan_polyline(grid: FreeSpaceGrid, safe: np.ndarray, clearance: float, length: float,
                   rng: np.random.Generator, min_goal_distance: float) -> np.ndarray:
    """Chain of shortest paths between exploring goals, (K, 2) world points, >= ``length`` long."""
    cost = np.where(safe, 1.0 + 3.0 * np.exp(-(grid.distance - clearance) / 0.4), np.inf)
    cells = np.argwhere(safe)
    current = cells[rng.integers(len(cells))]
    visited = np.zeros_like(safe)
    visited[tuple(current)] = True
    path = [current[None, :]]
    total = 0.0
    for _ in range(64):
        if total >= length:
            break
        goal = _explore_goal(grid, safe, visited, current, rng, min_goal_distance)
        if goal is None:
            break
        mcp = MCP_Geometric(cost)
        mcp.find_costs([tuple(current)], [tuple(goal)])
        seg = np.array(mcp.traceback(tuple(goal)))
        if len(seg) < 2:
            break
        path.append(seg[1:])
        visited[seg[:, 0], seg[:, 1]] = True
        total += float(np.linalg.norm(np.diff(seg, axis=0), axis=1).sum()) * grid.resolution
        current = goal
    return grid.centre(np.concatenate(path))


def _resample(points: np.ndarray, step: float) -> np.ndarray:
    """Points along a polyline at constant arc-length ``step``."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return points[:1]
    q = np.linspace(0, s[-1], max(2, int(math.ceil(s[-1] / step)) + 1))
    return np.column_stack([np.interp(q, s, points[:, k]) for k in range(points.shape[1])])


def _smooth_path(points: np.ndarray, grid: FreeSpaceGrid, clearance: float, smoothing_m: float,
                 step: float = 0.05) -> np.ndarray:
    """Smooth a polyline as much as the clearance allows; returns dense points (step spacing)."""
    dense = _resample(points, step)
    tol = 0.25 * grid.resolution
    sigma = smoothing_m / step
    while sigma >= 1.0:
        sm = ndimage.gaussian_filter1d(dense, sigma, axis=0, mode="nearest")
        knots = _resample(sm, 0.25)
        if len(knots) >= 4:
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
            spline = make_interp_spline(s, knots, k=3)
            sm = spline(np.linspace(0, s[-1], max(4, int(s[-1] / step) + 1)))
        if np.all(grid.distance_at(sm) >= clearance - tol):
            return sm
        sigma /= 2
    return dense


def _limit_rate(x: np.ndarray, max_step: float) -> np.ndarray:
    """Follow ``x`` with steps of at most ``max_step`` (a slew-rate limiter)."""
    out = np.empty_like(x)
    if len(x):
        out[0] = x[0]
    for k in range(1, len(x)):
        out[k] = out[k - 1] + np.clip(x[k] - out[k - 1], -max_step, max_step)
    return out


def sight_distances(scene: Scene, positions: np.ndarray, yaws: np.ndarray, max_range: float = 12.0,
                    backend: str = "auto") -> np.ndarray:
    """Horizontal free sight from each position along its own set of yaws, by ray casting.

    Parameters
    ----------
    scene : Scene
    positions : ndarray, (N, 3)
    yaws : ndarray, (N, K)
        World yaw angles in radians (0 = +x).
    max_range : float
        Cap in metres (also where a ray escapes).
    backend : str
        Ray-casting backend (:func:`pdcmap.data.raycast.make_caster`).

    Returns
    -------
    ndarray, (N, K)
        Distance in metres to the first surface.
    """
    caster = make_caster(scene.vertices, scene.faces, backend)
    yaws = np.asarray(yaws, dtype=np.float64)
    n, k = yaws.shape
    dirs = np.stack([np.cos(yaws), np.sin(yaws), np.zeros_like(yaws)], axis=-1).reshape(-1, 3)
    rays = np.concatenate([np.repeat(np.asarray(positions, np.float64), k, axis=0), dirs], axis=1)
    t = caster.cast(rays.astype(np.float32))[0].reshape(n, k)
    return np.minimum(t, max_range)


def _open_space_offset(scene: Scene, xy: np.ndarray, height: float, heading: np.ndarray, fps: float,
                       cfg: TrajectoryConfig) -> np.ndarray:
    """Smooth yaw offsets (radians, within +-``look_around_deg``) that turn the view from the
    walking direction towards the longest sight lines."""
    lim = math.radians(cfg.look_around_deg)
    offsets = np.linspace(-lim, lim, 2 * int(cfg.look_around_deg // 5) + 1)
    stride = max(1, int(round(fps / 5)))  # evaluate five times per second
    idx = np.arange(0, len(xy), stride)
    pos = np.column_stack([xy[idx], np.full(len(idx), height)])
    sight = sight_distances(scene, pos, heading[idx, None] + offsets[None, :])
    # Prefer open views (over a ~25 deg field), but not at the price of turning far from
    # the walking direction.
    score = np.log1p(ndimage.uniform_filter1d(sight, 5, axis=1, mode="nearest")) + 0.35 * np.cos(offsets)
    best = offsets[np.argmax(score, axis=1)]
    full = np.interp(np.arange(len(xy)), idx, best)
    return ndimage.gaussian_filter1d(full, sigma=1.0 * fps, mode="nearest")


def plan_trajectory(scene: Scene, n_frames: int, fps: float, rng: np.random.Generator,
                    config: TrajectoryConfig | None = None, start_time: float = 0.0) -> Trajectory:
    """Plan a smooth, collision-free camera walk of ``n_frames`` poses at ``fps``.

    Parameters
    ----------
    scene : Scene
    n_frames : int
    fps : float
        Frame rate in Hz.
    rng : numpy.random.Generator
        Source of all randomness (the same state gives the same trajectory).
    config : TrajectoryConfig, optional
    start_time : float
        Timestamp of the first pose in seconds.

    Returns
    -------
    Trajectory

    Raises
    ------
    ValueError
        If the scene leaves no free space with the requested clearance.
    """
    cfg = config or TrajectoryConfig()
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    mode = cfg.mode
    if mode == "auto":
        mode = "robot" if rng.random() < 0.5 else "handheld"
    if mode not in ("robot", "handheld"):
        raise ValueError(f"trajectory mode must be robot, handheld or auto, got {cfg.mode!r}")
    height = float(rng.uniform(*(cfg.robot_height if mode == "robot" else cfg.handheld_height)))
    band = (0.02, max(height + 0.3, 1.0))
    grid = free_space_grid(scene, band, cfg.grid_resolution)
    margin = 0.5 * cfg.grid_resolution
    safe = grid.distance >= cfg.clearance + margin
    labels, n = ndimage.label(safe, structure=np.ones((3, 3)))
    if n == 0:
        raise ValueError(f"scene {scene.family}/{scene.seed} has no free space with clearance {cfg.clearance} m")
    sizes = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    safe = labels == (1 + int(np.argmax(sizes)))

    speed = float(rng.uniform(*cfg.speed))
    duration = (n_frames - 1) / fps
    need = duration * speed * 1.25 + 0.5
    poly = _plan_polyline(grid, safe, cfg.clearance, need, rng, cfg.min_goal_distance)
    path = _smooth_path(poly, grid, cfg.clearance, cfg.smoothing_m)

    # Arc length walked at each frame: mean speed with a slow modulation and a soft start.
    t = np.arange(n_frames) / fps
    phase = rng.uniform(0, 2 * math.pi)
    v = speed * (1 + 0.2 * np.sin(2 * math.pi * t / rng.uniform(6, 12) + phase)) * (1 - np.exp(-t / 0.5))
    s_walk = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fps)])
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    if s_path[-1] > 0 and s_walk[-1] > s_path[-1]:
        s_walk *= s_path[-1] / s_walk[-1]  # the walk cannot run past the planned path
    xy = np.column_stack([np.interp(s_walk, s_path, path[:, k]) for k in range(2)])

    # Heading: along the path, turned towards open space (long sight lines), smoothed,
    # plus a sinusoidal sweep.
    ahead = np.column_stack([np.interp(s_walk + 0.5, s_path, path[:, k]) for k in range(2)])
    d = ahead - xy
    if len(path) > 1:
        d[np.linalg.norm(d, axis=1) < 1e-6] = path[-1] - path[-2]
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    heading = ndimage.gaussian_filter1d(heading, sigma=0.5 * fps, mode="nearest")
    if cfg.look_at_open_space:
        heading = heading + _open_space_offset(scene, xy, height, heading, fps, cfg)
    amp = math.radians(rng.uniform(*cfg.yaw_sweep_deg))
    period = rng.uniform(*cfg.yaw_sweep_period_s)
    yaw = _limit_rate(heading + amp * np.sin(2 * math.pi * t / period + rng.uniform(0, 2 * math.pi)),
                      math.radians(cfg.max_yaw_rate_deg) / fps)
    yaw = ndimage.gaussian_filter1d(yaw, sigma=0.25 * fps, mode="nearest")

    if mode == "robot":
        pitch = math.radians(rng.uniform(*cfg.robot_pitch_deg)) + math.radians(1.5) * np.sin(
            2 * math.pi * t / rng.uniform(8, 14) + rng.uniform(0, 2 * math.pi))
        roll = np.zeros(n_frames)
        z = np.full(n_frames, height)
    else:
        pitch = math.radians(rng.uniform(*cfg.handheld_pitch_deg)) + math.radians(4.0) * np.sin(
            2 * math.pi * t / rng.uniform(5, 9) + rng.uniform(0, 2 * math.pi))
        roll = math.radians(cfg.handheld_roll_deg) * np.sin(2 * math.pi * t / rng.uniform(2.5, 4.0)
                                                            + rng.uniform(0, 2 * math.pi))
        step_hz = rng.uniform(1.6, 2.0)
        z = height + cfg.handheld_bob_m * np.sin(2 * math.pi * step_hz * t) * (1 - np.exp(-t / 0.5))

    poses = np.stack([camera_pose((xy[k, 0], xy[k, 1], z[k]), yaw[k], pitch[k], roll[k]) for k in range(n_frames)])
    return Trajectory(poses=poses, timestamps=start_time + t, mode=mode, height=height)
