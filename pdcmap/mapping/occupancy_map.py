"""The multi-resolution occupancy map: :class:`OccupancyMap`, and map files.

Ties together the storage (:mod:`~pdcmap.mapping.octree`), the integrator
(:mod:`~pdcmap.mapping.integrator`) and the queries (:mod:`~pdcmap.mapping.queries`).
Outputs (meshes, cross-sections, OctoMap export) live in their own modules and are
reached through thin methods here. :func:`save_map` and :func:`load_map` write and read
a map's state in the file format of :mod:`~pdcmap.mapping.io`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pdcmap.config import from_dict, to_dict
from pdcmap.errors import MapFileError
from pdcmap.mapping import cross_section as sections
from pdcmap.mapping import io as map_io
from pdcmap.mapping import octomap_export
from pdcmap.mapping import queries as q
from pdcmap.mapping.camera import Camera, intrinsics_tuple, pose_world_to_camera
from pdcmap.mapping.config import MapConfig
from pdcmap.mapping.integrator import integrate_frame
from pdcmap.mapping.mesh import mesh_map
from pdcmap.mapping.octree import Octree
from pdcmap.mapping.sensor_model import SENSOR_FREE_MARGIN, probability_to_log_odds, sensor_free_threshold_line
from pdcmap.mapping.volumes import ABOVE, BELOW, VolumeCounter

STATE_FORMAT = "pdcmap.OccupancyMap"
STATE_VERSION = 2
#: Versions :meth:`OccupancyMap.from_state_dict` reads (1: before free-only counts; they load as 0).
READABLE_STATE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class Leaves:
    """Leaves of the map: cells at the coarsest level that holds data there.

    Attributes
    ----------
    coords : (N, 3) int64
        Minimum corner in finest-voxel units (map frame: voxel (0, 0, 0) starts at the
        map origin).
    size : (N,) int64
        Edge in voxels (a power of two).
    log_odds : (N,) float32
        o = L w (0 where unobserved).
    observed : (N,) bool
    voxel_size : float
        Edge of a finest voxel (m).
    origin : (3,) float64
        World coordinates (m) of the map's minimum corner.
    """

    coords: np.ndarray
    size: np.ndarray
    log_odds: np.ndarray
    observed: np.ndarray
    voxel_size: float
    origin: np.ndarray

    def __len__(self) -> int:
        return int(self.size.shape[0])

    @property
    def centres_m(self) -> np.ndarray:
        """(N, 3) float64 world coordinates of the leaf centres (m)."""
        return self.origin + (self.coords + 0.5 * self.size[:, None]) * self.voxel_size

    @property
    def size_m(self) -> np.ndarray:
        """(N,) float64 edge of each leaf (m)."""
        return self.size * self.voxel_size

    @property
    def volume_m3(self) -> np.ndarray:
        """(N,) float64 volume of each leaf (m^3)."""
        return self.size_m ** 3


class OccupancyMap:
    """Probabilistic occupancy map with MultiresOFusion semantics (DESIGN.md §3).

    Parameters
    ----------
    config : MapConfig, optional
        Voxel size, cube, sensor model, ... (default: the paper's 15 m map at 0.0146 m).

    Examples
    --------
    >>> m = OccupancyMap(MapConfig(voxel_size=0.05, map_size=8.0))
    >>> m.integrate(depth, T_WC, (fx, fy, cx, cy))            # doctest: +SKIP
    >>> m.classify(points)                                    # doctest: +SKIP
    """

    def __init__(self, config: MapConfig | None = None):
        self.config = config if config is not None else MapConfig()
        self._tree = Octree(self.config.size_voxels, free_only_cap=self.config.sensor.free_only_cap)
        self._volume_counters: dict[tuple[int, float], VolumeCounter] = {}
        self.frames_integrated = 0
        self.last_stats: dict = {}
        #: Set to a dict to collect (wall s, CPU s) per integration stage.
        self.timings: dict | None = None

    # ---------------------------------------------------------------- geometry
    @property
    def voxel_size(self) -> float:
        """Edge of a finest voxel (m)."""
        return float(self.config.voxel_size)

    @property
    def origin(self) -> np.ndarray:
        """World coordinates (m) of the cube's minimum corner, (3,) float64."""
        return self.config.origin_m

    @property
    def size_voxels(self) -> int:
        """Edge of the cube in finest voxels (2^k)."""
        return self._tree.size_voxels

    @property
    def n_blocks(self) -> int:
        """Live 8^3-voxel blocks."""
        return self._tree.n_blocks

    @property
    def n_nodes(self) -> int:
        """Live octree nodes (levels 3 and above)."""
        return self._tree.n_nodes

    def memory_bytes(self, live: bool = False) -> int:
        """Bytes of the map's arrays: pool capacity (default), or only live nodes and blocks.

        Pools double when full; pages of unused capacity are not resident until written.
        """
        return self._tree.nbytes(live=live)

    # ---------------------------------------------------------------- integration
    def integrate(self, depth: np.ndarray, T_WC: np.ndarray, intrinsics, sigma: np.ndarray | None = None,
                  free_only: np.ndarray | None = None) -> dict:
        """Integrate one depth frame (DESIGN.md §3.2-3.4).

        Parameters
        ----------
        depth : (H, W) float array
            Depth z in metres; 0 or NaN (or outside the near/far planes) = no measurement.
        T_WC : (4, 4) array
            Camera-to-world pose (OpenCV camera axes).
        intrinsics : (fx, fy, cx, cy) or object with those attributes
            Pinhole intrinsics in pixels (pixel centres at integer coordinates).
        sigma : (H, W) float array, optional
            Per-pixel depth uncertainty (m); default sigma(z) of the sensor config.
        free_only : (H, W) bool array, optional
            Pixels integrated as free space only (only negative updates).

        Returns
        -------
        dict
            Diagnostics of this frame (valid pixels, bulk-free octants, voxel blocks, ...).
        """
        stats = integrate_frame(self._tree, self.config, depth, T_WC, intrinsics, sigma, free_only,
                                timings=self.timings)
        self.frames_integrated += 1
        self.last_stats = stats
        return stats

    # ---------------------------------------------------------------- point queries
    def _lookup(self, points) -> tuple[np.ndarray, np.ndarray]:
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        o = np.empty(pts.shape[0], np.float32)
        w = np.empty(pts.shape[0], np.uint8)
        q.lookup_points(self._tree.arrays(), pts, self.origin, self.voxel_size, o, w)
        return o, w

    def log_odds(self, points) -> np.ndarray:
        """o = L w at world points (N, 3) (finest level holding data; 0 where unobserved)."""
        return self._lookup(points)[0]

    def weights(self, points) -> np.ndarray:
        """Observation count w (uint8, capped) at world points (N, 3)."""
        return self._lookup(points)[1]

    def observed(self, points) -> np.ndarray:
        """Whether each world point (N, 3) lies in observed space."""
        return self._lookup(points)[1] > 0

    def classify(self, points, free_threshold_log_odds: float = 0.0) -> np.ndarray:
        """Classes of world points (N, 3): 0 unknown, 1 free, 2 occupied (int8).

        Free means observed with o < ``free_threshold_log_odds`` (e.g. -7.82 for
        p < 0.0004); occupied means o > 0; anything else (never observed, or o between
        the threshold and 0) is unknown.
        """
        o, w = self._lookup(points)
        out = np.zeros(o.shape[0], np.int8)
        obs = w > 0
        out[obs & (o < free_threshold_log_odds)] = 1
        out[obs & (o > 0)] = 2
        return out

    # ---------------------------------------------------------------- region queries
    def _voxel_box(self, lo, hi) -> tuple[np.ndarray, np.ndarray, bool]:
        lo = np.asarray(lo, np.float64).reshape(3)
        hi = np.asarray(hi, np.float64).reshape(3)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or (hi < lo).any():
            raise ValueError(f"invalid box lo={lo}, hi={hi}")
        a = np.floor((lo - self.origin) / self.voxel_size).astype(np.int64)
        b = np.ceil((hi - self.origin) / self.voxel_size).astype(np.int64)
        b = np.maximum(b, a + 1)
        n = self.size_voxels
        outside = bool((a < 0).any() or (b > n).any())
        return np.clip(a, 0, n), np.clip(b, 0, n), outside

    def max_log_odds_in_box(self, lo, hi) -> float:
        """Maximum o over every voxel touching the world box [lo, hi] (m).

        Unobserved space (and space outside the map) counts as o = 0, so a result < 0
        means the whole box is observed free: a conservative answer for planners.
        """
        a, b, outside = self._voxel_box(lo, hi)
        best = 0.0 if outside else -np.inf
        if (b > a).all():
            best = max(best, float(q.max_in_box(self._tree.arrays(), a, b)))
        return best

    def is_segment_free(self, a, b, threshold: float = 0.0) -> bool:
        """Whether every voxel the segment a -> b (world, m) crosses is observed with o < threshold."""
        return bool(self.segments_free(np.reshape(a, (1, 3)), np.reshape(b, (1, 3)), threshold)[0])

    def segments_free(self, a, b, threshold: float = 0.0) -> np.ndarray:
        """:meth:`is_segment_free` for many segments a[i] -> b[i], (N, 3) each; (N,) bool."""
        a, b = _segment_ends(a, b)
        out = np.empty(a.shape[0], np.bool_)
        q.segments_free(self._tree.arrays(), a, b, self.origin, self.voxel_size, float(threshold), 0.0, out)
        return out

    def segments_sensor_free(self, a, b, margin: float = SENSOR_FREE_MARGIN) -> np.ndarray:
        """Whether the *sensor* has seen every voxel of segments a[i] -> b[i] free.

        A map with a free-only cap K (``SensorConfig.free_only_cap``) counts, per
        voxel, the c <= K updates it took from free-space-only pixels; a voxel passes
        when its log-odds are below what those alone can give
        (:func:`~pdcmap.mapping.sensor_model.sensor_free_threshold`). Where the count is
        unknown (a voxel closed by an occupied sensor update, or a coarse value merged
        from such) c is taken as K. Unobserved voxels and space outside the map fail.

        Parameters
        ----------
        a, b : (N, 3) float arrays
            Segment ends (world, m).
        margin : float
            Relative margin (> 0) of the threshold.

        Returns
        -------
        ndarray, (N,) bool

        Raises
        ------
        ValueError
            If the map has no free-only cap (it then cannot tell sensor evidence from
            free-space-only evidence), for mismatched ends, or a margin <= 0.
        """
        sensor = self.config.sensor
        if sensor.free_only_cap <= 0:
            raise ValueError("this map has no free-only counts (free_only_cap 0): it cannot tell sensor "
                             "evidence from free-space-only evidence")
        if not (np.isfinite(margin) and margin > 0):
            raise ValueError(f"margin must be finite and > 0, got {margin}")
        a, b = _segment_ends(a, b)
        out = np.empty(a.shape[0], np.bool_)
        base, per_count = sensor_free_threshold_line(float(sensor.log_odds_min), margin)
        q.segments_free(self._tree.arrays(), a, b, self.origin, self.voxel_size, base, per_count, out)
        return out

    def first_occupied_depth(self, T_WC: np.ndarray, intrinsics, mask: np.ndarray,
                             z_max: np.ndarray, threshold: float = 0.0, z_min: float | None = None) -> np.ndarray:
        """Depth (m) of the first occupied voxel the map already holds along pixel rays.

        Used to keep free-space-only updates from carving through surfaces the map has
        already seen: a ray is marched from ``z_min`` to its ``z_max`` one voxel at a
        time and stops at the first observed voxel with o > ``threshold``.

        Parameters
        ----------
        T_WC : (4, 4) array
            Camera-to-world pose.
        intrinsics : (fx, fy, cx, cy) or object with those attributes
        mask : (H, W) bool array
            Pixels to cast.
        z_max : (H, W) float array
            Camera depth (m) up to which each pixel's ray is searched.
        threshold : float
            Log-odds above which a voxel blocks the ray (0: more likely occupied than free).
        z_min : float, optional
            Start depth (m); default the map's near plane.

        Returns
        -------
        (H, W) float32 array
            Camera depth z (m) of the first blocking voxel; inf where the ray is clear or
            the pixel is not in ``mask``.
        """
        mask = np.asarray(mask, dtype=bool)
        z_max = np.asarray(z_max, dtype=np.float64)
        if mask.ndim != 2 or z_max.shape != mask.shape:
            raise ValueError(f"mask {mask.shape} and z_max {z_max.shape} must be the same 2-D shape")
        R_CW, t_CW = pose_world_to_camera(T_WC)
        intr = intrinsics_tuple(intrinsics)
        rows, cols = np.nonzero(mask & np.isfinite(z_max))
        out = np.full(mask.shape, np.inf, np.float32)
        if rows.size == 0:
            return out
        hits = np.empty(rows.size, np.float64)
        camera = Camera.from_pose(R_CW, t_CW, intr, mask.shape[1], mask.shape[0])
        q.first_occupied_depth(self._tree.arrays(), camera, rows.astype(np.float64), cols.astype(np.float64),
                               np.ascontiguousarray(z_max[rows, cols]), np.asarray(self.origin, np.float64),
                               float(self.voxel_size), float(self.config.near_plane if z_min is None else z_min),
                               float(threshold), hits)
        out[rows, cols] = hits.astype(np.float32)
        return out

    def volume_voxels(self, mode: int, threshold: float) -> int:
        """Finest voxels of observed cells with o < ``threshold`` (``mode`` BELOW) or
        o > ``threshold`` (ABOVE), counted exactly.

        The count is kept up to date incrementally (:mod:`~pdcmap.mapping.volumes`):
        the first call for a (mode, threshold) scans the map, later calls recount only
        the parts that changed since, so asking after every frame is cheap.
        """
        key = (int(mode), float(threshold))
        counter = self._volume_counters.get(key)
        if counter is None or counter.trees[0] is not self._tree:
            counter = self._volume_counters[key] = VolumeCounter(self._tree, *key)
        return counter.voxels()

    def free_volume(self, prob_threshold: float = 0.5) -> float:
        """Observed volume (m^3) with occupancy probability below ``prob_threshold``.

        Coarse cells count at their true size. DESIGN §3.7 uses 0.0004 (evaluated maps)
        and 0.03 (reference maps). Incremental: see :meth:`volume_voxels`.
        """
        if not 0.0 < prob_threshold < 1.0:
            raise ValueError(f"prob_threshold must be in (0, 1), got {prob_threshold}")
        thr = probability_to_log_odds(prob_threshold)
        return self.volume_voxels(BELOW, thr) * self.voxel_size ** 3

    def occupied_volume(self) -> float:
        """Observed volume (m^3) with o > 0."""
        return self.volume_voxels(ABOVE, 0.0) * self.voxel_size ** 3

    def observed_volume(self) -> float:
        """Volume (m^3) of all observed space."""
        return self.volume_voxels(BELOW, np.inf) * self.voxel_size ** 3

    @property
    def change_stamp(self) -> int:
        """Counter of the map's changes: incremented by every :meth:`integrate`."""
        return self._tree.change_stamp

    def changed_tiles(self, since: int) -> np.ndarray:
        """Ids of the tiles (aligned cubes of 2^5 voxels) changed after ``change_stamp``
        ``since`` (-1: all); see :class:`~pdcmap.mapping.octree.Changes`."""
        return self._tree.changed_tiles(since)

    # ---------------------------------------------------------------- bulk outputs
    def leaves(self, observed_only: bool = True, lo=None, hi=None, merge: bool = True) -> Leaves:
        """The map's leaves (optionally only those touching the world box [lo, hi]).

        With ``observed_only`` (default) the leaves partition the observed space;
        otherwise every stored cell is listed, unobserved ones with ``observed`` False.
        With ``merge`` (default), aligned cubes of a block's cells holding one value
        (typically saturated free space) are listed as one leaf; the field is the same.
        For bounds only, :meth:`observed_bounds` is much cheaper.
        """
        if lo is None and hi is None:
            a = np.zeros(3, np.int64)
            b = np.full(3, self.size_voxels, np.int64)
        else:
            lo = self.origin if lo is None else lo
            hi = self.origin + self.size_voxels * self.voxel_size if hi is None else hi
            a, b, _ = self._voxel_box(lo, hi)
        coords, size, log_odds, observed = q.leaves_arrays(self._tree.arrays(), observed_only, a, b, merge)
        return Leaves(coords, size, log_odds, observed, self.voxel_size, self.origin.copy())

    def occupied_leaves(self) -> Leaves:
        """The observed leaves with o > 0 (cells of blocks, not merged): the part of
        :meth:`leaves` a mesh can be made of, much cheaper to list."""
        coords, size, log_odds = q.occupied_leaves(self._tree.arrays())
        return Leaves(coords, size, log_odds, np.ones(size.shape[0], np.bool_), self.voxel_size, self.origin.copy())

    def observed_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) world box (m) of the observed space, or None if nothing is observed."""
        a, b = q.observed_bounds(self._tree.arrays())
        if (a >= b).any():
            return None
        return self.origin + a * self.voxel_size, self.origin + b * self.voxel_size

    def dense_grid(self, lo=None, hi=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The map resampled to finest voxels over a world box.

        Parameters
        ----------
        lo, hi : (3,) array_like, optional
            World box (m); default the bounding box of the observed space. The grid
            covers every map voxel touching the box, clipped to the cube.

        Returns
        -------
        o : (X, Y, Z) float32
            o = L w per voxel (0 where unobserved).
        observed : (X, Y, Z) bool
        origin_m : (3,) float64
            World coordinates (m) of the grid's minimum corner; voxel (i, j, k) has its
            centre at ``origin_m + (i + 0.5, j + 0.5, k + 0.5) * voxel_size``.
        """
        if lo is None and hi is None:
            a, b = q.observed_bounds(self._tree.arrays())
            if (a >= b).any():
                return (np.zeros((0, 0, 0), np.float32), np.zeros((0, 0, 0), bool), self.origin.copy())
        else:
            bounds = self.observed_bounds() if lo is None or hi is None else None
            if lo is None:
                lo = bounds[0] if bounds else self.origin
            if hi is None:
                hi = bounds[1] if bounds else self.origin + self.voxel_size
            a, b, _ = self._voxel_box(lo, hi)
        shape = tuple(int(v) for v in np.maximum(b - a, 0))
        o = np.zeros(shape, np.float32)
        obs = np.zeros(shape, np.bool_)
        if all(shape):
            q.fill_dense(self._tree.arrays(), a.astype(np.int64), o, obs)
        return o, obs, self.origin + a * self.voxel_size

    # ---------------------------------------------------------------- state
    def state_dict(self, band_blocks: int | None = None) -> dict:
        """The map's full state as arrays and scalars (exact round trip).

        Keys: ``format``, ``version``, ``config`` (JSON), ``frames_integrated``,
        ``size_voxels`` and the octree arrays ``tree.*`` (nodes sorted by level and
        coordinates, blocks in node order, unused cells zeroed), so equal maps give
        equal states. With ``band_blocks``, the cell arrays come as bands of that many
        blocks (:class:`~pdcmap.mapping.io.RowChunks`, for :func:`save_map`).
        """
        state: dict = {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "config": json.dumps(to_dict(self.config), sort_keys=True),
            "frames_integrated": int(self.frames_integrated),
            "size_voxels": int(self.size_voxels),
        }
        for key, value in self._tree.export(band_blocks).items():
            state[f"tree.{key}"] = value
        return state

    @classmethod
    def from_state_dict(cls, state: dict) -> "OccupancyMap":
        """Rebuild a map from :meth:`state_dict` output.

        Raises
        ------
        ValueError
            If the state is of another format or version, or inconsistent.
        """
        if state.get("format") != STATE_FORMAT:
            raise ValueError(f"not an OccupancyMap state (format {state.get('format')!r})")
        if int(state.get("version", -1)) not in READABLE_STATE_VERSIONS:
            raise ValueError(f"unsupported OccupancyMap state version {state.get('version')!r}")
        try:
            config = from_dict(MapConfig, json.loads(str(state["config"])), where="config")
        except (KeyError, json.JSONDecodeError) as exc:
            raise ValueError(f"map state has no valid config: {exc}") from None
        if int(state["size_voxels"]) != config.size_voxels:
            raise ValueError(f"map state size {state['size_voxels']} does not match its config "
                             f"({config.size_voxels} voxels)")
        arrays = {}
        for key in ("node_f", "node_u", "node_i", "block_o", "block_w", "block_f", "block_i"):
            if f"tree.{key}" not in state:
                raise ValueError(f"map state lacks tree.{key}")
            arrays[key] = np.asarray(state[f"tree.{key}"])
        if "tree.block_c" in state:  # the free-only counts (version 2, free_only_cap > 0)
            arrays["block_c"] = np.asarray(state["tree.block_c"])
        m = cls(config)
        m._tree = Octree.from_export(config.size_voxels, arrays, free_only_cap=config.sensor.free_only_cap)
        m.frames_integrated = int(state["frames_integrated"])
        return m

    # ---------------------------------------------------------------- outputs (other modules)
    def mesh(self, *args, **kwargs):
        """Marching-cubes mesh at o = 0 (DESIGN §3.5): (vertices, faces); see
        :func:`pdcmap.mapping.mesh.mesh_map`."""
        return mesh_map(self, *args, **kwargs)

    def cross_section(self, axis, value, *args, **kwargs):
        """Occupancy cross-section image; see :func:`pdcmap.mapping.cross_section.cross_section`."""
        return sections.cross_section(self, axis, value, *args, **kwargs)

    def save(self, path: str | Path) -> Path:
        """Write the map to ``path`` (versioned, checksummed, atomic); see :func:`save_map`."""
        return save_map(self, path)

    @classmethod
    def load(cls, path: str | Path) -> "OccupancyMap":
        """Read a map written by :meth:`save`."""
        return load_map(path, cls)

    def export_octomap(self, path: str | Path, *args, **kwargs):
        """Write an OctoMap ``.bt`` file; see :mod:`pdcmap.mapping.octomap_export`."""
        return octomap_export.export_octomap(self, path, *args, **kwargs)

    def __repr__(self) -> str:
        c = self.config
        return (f"OccupancyMap({self.size_voxels}^3 voxels of {c.voxel_size} m, "
                f"{self.n_blocks} blocks, {self.n_nodes} nodes, {self.frames_integrated} frames)")


# ---------------------------------------------------------------- map files

#: Blocks per band when a map is saved (4096 blocks: 10 MB of cells).
SAVE_BAND_BLOCKS = 4096


def save_map(occupancy_map: Any, path: str | Path) -> Path:
    """Write ``occupancy_map`` to ``path`` atomically (format: :mod:`pdcmap.mapping.io`).

    Parameters
    ----------
    occupancy_map : OccupancyMap
        Any object with ``state_dict()`` (a ``dict[str, ndarray | scalar]``) and
        ``config`` (a dataclass, stored as JSON metadata for people and tools).
    path : str or Path
        Destination file (conventionally ``*.pdcmap``); parent folders are created.

    Returns
    -------
    Path
        The written path.

    Raises
    ------
    MapFileError
        If the state holds a value this format cannot store (e.g. an object array).
    """
    # An OccupancyMap streams its cells a band of blocks at a time (a large map's cells
    # would otherwise be copied whole once more just to be written).
    state = (occupancy_map.state_dict(band_blocks=SAVE_BAND_BLOCKS) if isinstance(occupancy_map, OccupancyMap)
             else occupancy_map.state_dict())
    return map_io.save_state(state, path, type(occupancy_map).__name__, getattr(occupancy_map, "config", None))


def load_map(path: str | Path, map_class: Callable[..., Any] | None = None) -> Any:
    """Read a map written by :func:`save_map`.

    Parameters
    ----------
    path : str or Path
        The map file.
    map_class : type, optional
        Class whose ``from_state_dict(state)`` builds the map; default
        :class:`OccupancyMap`.

    Returns
    -------
    OccupancyMap
        The map, identical to the one saved.

    Raises
    ------
    MapFileError
        If the file is missing, not a pdcmap map, of an unknown version, truncated,
        or corrupt (checksum mismatch, malformed header).
    """
    state = map_io.load_state(path)
    if map_class is None:
        map_class = OccupancyMap
    try:
        return map_class.from_state_dict(state)
    except (KeyError, ValueError, TypeError) as exc:
        raise MapFileError(path, f"map state is inconsistent ({type(exc).__name__}: {exc})") from None


def _segment_ends(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Segment ends as two contiguous (N, 3) float64 arrays of the same shape."""
    a = np.ascontiguousarray(np.asarray(a, np.float64).reshape(-1, 3))
    b = np.ascontiguousarray(np.asarray(b, np.float64).reshape(-1, 3))
    if a.shape != b.shape:
        raise ValueError(f"segment ends have shapes {a.shape} and {b.shape}")
    return a, b
