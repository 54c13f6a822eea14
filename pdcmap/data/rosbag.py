"""RGB-D sequences from ROS 1 and ROS 2 bags, read with the ``rosbags`` library.

A bag supplies colour images, depth images and camera info (``sensor_msgs/Image`` or
``CompressedImage``, ``sensor_msgs/CameraInfo``); poses come from ``/tf`` (and
``/tf_static``), composed along the transform tree from a world frame to the camera
frame, or from a TUM trajectory file. Each depth message becomes one frame at its
header time stamp; the colour image with the nearest stamp within ``tolerance`` is
paired with it, and the pose is interpolated at the stamp (frames without either are
skipped with a :class:`~pdcmap.data.imageio.DataWarning` and counted).

Conventions (REP 103/118): the camera frame is the optical frame of the image header
(x right, y down, z forward), so the composed ``world -> camera`` transform is
``T_WC``; ``16UC1`` depth is millimetres, ``32FC1`` depth is metres. Depth is assumed
registered to the colour camera (same size and intrinsics).

Opening a bag reads its index and message headers once; image pixels are decoded only
when a frame is asked for.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pdcmap.data.frame import Frame, Intrinsics, Sequence, path_name
from pdcmap.data.imageio import (DataWarning, SaturatedDepthWarner, Undistorter, check_depth_scale, decode_depth,
                                 decode_image)
from pdcmap.data.poses import Trajectory, pose_from_tq, read_tum_trajectory, validate_quaternion
from pdcmap.data.tum import DEFAULT_TOLERANCE, associate
from pdcmap.errors import DataError

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
MILLIMETRE_DEPTH_SCALE = 1000.0


def is_rosbag(path: str | Path) -> bool:
    """Whether ``path`` is a ROS 1 bag file or a ROS 2 bag folder (``metadata.yaml``)."""
    path = Path(path)
    if path.is_file():
        return path.suffix == ".bag" or (path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file())
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _bag_path(path: Path) -> Path:
    if path.is_file() and path.suffix in (".db3", ".mcap"):
        return path.parent
    return path


def _stamp(header) -> float:
    s = header.stamp
    return float(s.sec) + float(s.nanosec) * 1e-9


def _field(msg, *names):
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise AttributeError(names[0])


def _frame_id(name: str) -> str:
    return name.lstrip("/")


@dataclass
class _MessageRef:
    """Where one image message lies in the bag, and its header stamp."""

    stamp: float
    bag_time: int  # ns, the bag's record time (for random access)
    connection: object


class RosbagSequence(Sequence):
    """RGB-D frames from a ROS 1 bag file or a ROS 2 bag folder.

    Parameters
    ----------
    path : str or Path
        A ``.bag`` file (ROS 1) or a bag folder with ``metadata.yaml`` (ROS 2).
    rgb_topic, depth_topic, camera_info_topic : str, optional
        Chosen automatically when the bag holds one obvious candidate each (depth: an
        image topic with "depth" in its name; camera info: the one beside the colour
        topic).
    trajectory : str or Path, optional
        A TUM trajectory file with camera-to-world poses of the camera; used instead
        of ``/tf``.
    world_frame : str, optional
        Fixed frame of the poses from ``/tf`` (default: the root of the tree above the
        camera frame).
    camera_frame : str, optional
        Optical frame of the camera (default: the depth images' ``header.frame_id``).
    tolerance : float
        Seconds, for pairing colour with depth and for the pose look-up (0.02).
    depth_scale : float, optional
        Units per metre of ``16UC1`` depth (default 1000, millimetres).
    intrinsics : Intrinsics, optional
        Overrides the camera-info topic (then no distortion is assumed).
    undistort : bool
        Undistort images whose camera info has non-zero distortion (default); with
        ``False`` they are read as they are, with a warning.

    Attributes
    ----------
    skipped_no_pose, skipped_no_rgb : int
    rgb_topic, depth_topic, camera_info_topic : str
    """

    def __init__(self, path: str | Path, rgb_topic: str | None = None, depth_topic: str | None = None,
                 camera_info_topic: str | None = None, trajectory: str | Path | None = None,
                 world_frame: str | None = None, camera_frame: str | None = None,
                 tolerance: float = DEFAULT_TOLERANCE, depth_scale: float | None = None,
                 intrinsics: Intrinsics | None = None, undistort: bool = True):
        self.path = Path(path)
        if not self.path.exists():
            raise DataError(self.path, "ROS bag does not exist")
        self.name = Path(path_name(self.path)).stem if self.path.is_file() else path_name(self.path)
        self.tolerance = float(tolerance)
        self.depth_scale = float(depth_scale) if depth_scale is not None else MILLIMETRE_DEPTH_SCALE
        self.skipped_no_pose = 0
        self.skipped_no_rgb = 0
        self._reader = None
        self.world_frame: str | None = None
        self._scale_checked = False
        #: Counts (and warns once about) saturated 16-bit depth pixels of this bag.
        self.saturation = SaturatedDepthWarner()
        self.undistorter: Undistorter | None = None

        reader = self._open()
        topics = reader.topics
        self.rgb_topic, self.depth_topic = self._choose_image_topics(topics, rgb_topic, depth_topic)
        depth_refs, depth_frame = self._index_images(reader, self.depth_topic)
        rgb_refs, _ = self._index_images(reader, self.rgb_topic)
        if not depth_refs:
            raise DataError(self.path, f"depth topic {self.depth_topic} holds no messages")

        if intrinsics is not None:
            self.camera_info_topic = None
            self._intrinsics = intrinsics
            distortion = np.zeros(5)
        else:
            self.camera_info_topic = self._choose_camera_info(topics, camera_info_topic)
            self._intrinsics, distortion = self._read_camera_info(reader, self.camera_info_topic)
        if np.any(np.abs(distortion) > 0):
            if undistort:
                self.undistorter = Undistorter(self._intrinsics.K, distortion,
                                               (self._intrinsics.width, self._intrinsics.height))
            else:
                warnings.warn(f"{self.path}: camera info {self.camera_info_topic} has distortion "
                              f"{np.round(distortion, 4).tolist()}; images are read without undistortion",
                              DataWarning, stacklevel=2)

        self.camera_frame = _frame_id(camera_frame or depth_frame or "")
        if trajectory is not None:
            traj = read_tum_trajectory(trajectory)
            pose_at = lambda t: traj.interpolate(t, self.tolerance)  # noqa: E731
            self.pose_source = str(trajectory)
        else:
            tree = _TfTree.from_bag(reader, self.path)
            self.world_frame = _frame_id(world_frame) if world_frame else tree.root_of(self.camera_frame)
            if not self.camera_frame or not tree.connects(self.world_frame, self.camera_frame):
                raise DataError(self.path, f"no pose source: /tf holds no transforms from "
                                           f"{self.world_frame or 'a world frame'!r} to the camera frame "
                                           f"{self.camera_frame!r}; pass trajectory=FILE (TUM format)")
            pose_at = lambda t: tree.lookup(self.world_frame, self.camera_frame, t, self.tolerance)  # noqa: E731
            self.pose_source = f"/tf ({self.world_frame} -> {self.camera_frame})"

        rgb_idx = associate(np.array([r.stamp for r in depth_refs]), np.array([r.stamp for r in rgb_refs]),
                            self.tolerance)
        self._frames: list[tuple[_MessageRef, _MessageRef, np.ndarray]] = []
        no_rgb, no_pose = [], []
        for ref, j in zip(depth_refs, rgb_idx):
            if j < 0:
                no_rgb.append(ref.stamp)
                continue
            T = pose_at(ref.stamp)
            if T is None:
                no_pose.append(ref.stamp)
                continue
            self._frames.append((ref, rgb_refs[j], T))
        self.skipped_no_rgb, self.skipped_no_pose = len(no_rgb), len(no_pose)
        for what, stamps in (("colour image", no_rgb), ("pose", no_pose)):
            if stamps:
                warnings.warn(f"{self.path}: {len(stamps)} depth frame(s) have no {what} within "
                              f"{self.tolerance:g} s and were skipped (first at t={stamps[0]:.6f})",
                              DataWarning, stacklevel=2)
        if not self._frames:
            raise DataError(self.path, "no depth message has both a colour image and a pose within "
                                       f"{self.tolerance:g} s")

    # ------------------------------------------------------------------ bag access
    def _open(self):
        # Imported when a bag is first opened: rosbags is slow to import and only bags need it.
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        if self._reader is not None:
            return self._reader
        bag = _bag_path(self.path)
        store = get_typestore(Stores.ROS1_NOETIC if bag.suffix == ".bag" else Stores.ROS2_HUMBLE)
        try:
            reader = AnyReader([bag], default_typestore=store)
            reader.open()
        except Exception as exc:  # rosbags raises its own error types, plus OSError etc.
            raise DataError(self.path, f"cannot open ROS bag ({type(exc).__name__}: {exc})") from None
        self._reader = reader
        return reader

    def close(self) -> None:
        """Close the bag (it is reopened if a frame is asked for again)."""
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    def __enter__(self) -> "RosbagSequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:
            pass

    def __getstate__(self):
        # An open bag cannot be pickled (DataLoader workers): drop it and reopen lazily.
        state = self.__dict__.copy()
        state["_reader"] = None
        state["_frames"] = [(self._plain_ref(d), self._plain_ref(r), T) for d, r, T in self._frames]
        return state

    @staticmethod
    def _plain_ref(ref: _MessageRef) -> _MessageRef:
        conn = ref.connection
        return _MessageRef(ref.stamp, ref.bag_time, conn if isinstance(conn, str) else conn.topic)

    def _connection(self, reader, conn):
        if not isinstance(conn, str):
            return conn
        matches = [c for c in reader.connections if c.topic == conn]
        if not matches:
            raise DataError(self.path, f"topic {conn} disappeared from the bag")
        return matches[0]

    def _choose_image_topics(self, topics: dict, rgb_topic: str | None, depth_topic: str | None) -> tuple[str, str]:
        images = {name: info for name, info in topics.items() if info.msgtype in IMAGE_TYPES}
        listing = ", ".join(f"{n} ({i.msgtype})" for n, i in sorted(topics.items())) or "none"
        for given in (rgb_topic, depth_topic):
            if given is not None and given not in images:
                raise DataError(self.path, f"topic {given} is not an image topic of the bag; topics: {listing}")
        if depth_topic is None:
            cands = [n for n in images if "depth" in n.lower() and "compresseddepth" not in n.lower()
                     and images[n].msgtype == "sensor_msgs/msg/Image"]
            if len(cands) != 1:
                raise DataError(self.path, f"cannot tell the depth topic ({len(cands)} candidates); pass "
                                           f"depth_topic=...; topics: {listing}")
            depth_topic = cands[0]
        if rgb_topic is None:
            cands = [n for n in images if n != depth_topic and "depth" not in n.lower()]
            if len(cands) > 1:
                preferred = [n for n in cands if any(k in n.lower() for k in ("rgb", "color", "colour"))]
                cands = preferred if len(preferred) == 1 else cands
            if len(cands) != 1:
                raise DataError(self.path, f"cannot tell the colour topic ({len(cands)} candidates); pass "
                                           f"rgb_topic=...; topics: {listing}")
            rgb_topic = cands[0]
        return rgb_topic, depth_topic

    def _choose_camera_info(self, topics: dict, given: str | None) -> str:
        infos = [n for n, i in topics.items() if i.msgtype == CAMERA_INFO_TYPE]
        if given is not None:
            if given not in infos:
                raise DataError(self.path, f"topic {given} is not a camera-info topic of the bag")
            return given
        if not infos:
            raise DataError(self.path, "the bag has no sensor_msgs/CameraInfo topic; pass intrinsics=...")
        if len(infos) == 1:
            return infos[0]
        rgb_ns = self.rgb_topic.rsplit("/", 1)[0]
        beside = [n for n in infos if n.rsplit("/", 1)[0] == rgb_ns]
        if len(beside) == 1:
            return beside[0]
        raise DataError(self.path, f"cannot tell which camera-info topic belongs to {self.rgb_topic} "
                                   f"({', '.join(sorted(infos))}); pass camera_info_topic=...")

    def _index_images(self, reader, topic: str) -> tuple[list[_MessageRef], str | None]:
        conns = [c for c in reader.connections if c.topic == topic]
        refs: list[_MessageRef] = []
        frame_id = None
        try:
            for conn, bag_time, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                refs.append(_MessageRef(_stamp(msg.header), bag_time, conn))
                frame_id = frame_id or msg.header.frame_id
        except Exception as exc:
            raise DataError(self.path, f"cannot read messages of {topic} ({type(exc).__name__}: {exc})") from None
        refs.sort(key=lambda r: r.stamp)
        # Drop duplicated stamps (keep the first): association needs increasing times.
        unique = [r for i, r in enumerate(refs) if i == 0 or r.stamp > refs[i - 1].stamp]
        return unique, frame_id

    def _read_camera_info(self, reader, topic: str) -> tuple[Intrinsics, np.ndarray]:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            K = np.asarray(_field(msg, "k", "K"), dtype=np.float64).reshape(-1)
            D = np.asarray(_field(msg, "d", "D"), dtype=np.float64).reshape(-1)
            model = str(getattr(msg, "distortion_model", "") or "")
            if D.size and model not in ("", "plumb_bob", "rational_polynomial"):
                raise DataError(self.path, f"{topic}: unsupported distortion model {model!r}")
            try:
                intr = Intrinsics(float(K[0]), float(K[4]), float(K[2]), float(K[5]), int(msg.width), int(msg.height))
            except (ValueError, IndexError) as exc:
                raise DataError(self.path, f"{topic}: invalid camera info ({exc})") from None
            return intr, D
        raise DataError(self.path, f"camera-info topic {topic} holds no messages")

    def _read_message(self, ref: _MessageRef):
        reader = self._open()
        conn = self._connection(reader, ref.connection)
        for c, _, raw in reader.messages(connections=[conn], start=ref.bag_time, stop=ref.bag_time + 1):
            msg = reader.deserialize(raw, c.msgtype)
            if abs(_stamp(msg.header) - ref.stamp) < 1e-9:
                return msg
        raise DataError(self.path, f"message of {conn.topic} at t={ref.stamp:.6f} not found")

    # -------------------------------------------------------------------- Sequence
    @property
    def intrinsics(self) -> Intrinsics:
        return self._intrinsics

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([d.stamp for d, _, _ in self._frames])

    @property
    def poses(self) -> np.ndarray:
        return np.stack([T for _, _, T in self._frames])

    def load(self, index: int) -> Frame:
        dref, rref, T = self._frames[index]
        depth = self._decode_depth(self._read_message(dref), dref)
        rgb = self._decode_rgb(self._read_message(rref), rref)
        shape = self._intrinsics.shape
        if depth.shape != shape:
            raise DataError(self.path, f"{self.depth_topic} at t={dref.stamp:.6f}: depth image is "
                                       f"{depth.shape[1]}x{depth.shape[0]}, camera info says {shape[1]}x{shape[0]}")
        if rgb.shape[:2] != depth.shape:
            raise DataError(self.path, f"{self.rgb_topic} at t={rref.stamp:.6f}: colour image is "
                                       f"{rgb.shape[1]}x{rgb.shape[0]} but the depth image is "
                                       f"{depth.shape[1]}x{depth.shape[0]}")
        if not self._scale_checked and np.any(depth > 0):  # (checked once, on the first frame with depth)
            self._scale_checked = True
            check_depth_scale(depth, f"{self.path} ({self.depth_topic})", self.depth_scale)
        if self.undistorter is not None:
            rgb, depth = self.undistorter.rgb(rgb), self.undistorter.depth(depth)
        return Frame(rgb=rgb, depth=depth, T_WC=T.copy(), timestamp=dref.stamp, intrinsics=self._intrinsics,
                     index=index)

    def _pixels(self, msg, ref: _MessageRef, dtype, channels: int) -> np.ndarray:
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        itemsize = np.dtype(dtype).itemsize
        data = np.asarray(msg.data, dtype=np.uint8)
        row = w * channels * itemsize
        if step < row or data.size < step * h:
            topic = ref.connection if isinstance(ref.connection, str) else ref.connection.topic
            raise DataError(self.path, f"{topic} at t={ref.stamp:.6f}: image data is truncated ({data.size} "
                                       f"bytes for {w}x{h}, step {step})")
        rows = data[: step * h].reshape(h, step)[:, :row]
        dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
        arr = np.ascontiguousarray(rows).view(dt).reshape(h, w, channels) if channels > 1 else \
            np.ascontiguousarray(rows).view(dt).reshape(h, w)
        return arr.astype(np.dtype(dtype).newbyteorder("="))

    def _decode_depth(self, msg, ref: _MessageRef) -> np.ndarray:
        if not hasattr(msg, "encoding"):
            raise DataError(self.path, f"{self.depth_topic}: compressed depth images are not supported")
        enc = msg.encoding.lower()
        if enc in ("16uc1", "mono16"):
            raw = self._pixels(msg, ref, np.uint16, 1)
            self.saturation.check(raw, f"{self.path} ({self.depth_topic} at t={ref.stamp:.6f})")
            return decode_depth(raw, self.depth_scale)
        if enc == "32fc1":
            d = self._pixels(msg, ref, np.float32, 1).astype(np.float32)
            d[~np.isfinite(d) | (d < 0)] = 0.0
            return d
        if enc in ("8uc1", "mono8"):
            raise DataError(self.path, f"{self.depth_topic} at t={ref.stamp:.6f}: depth image is 8-bit ({msg.encoding});"
                                       " it must be 16UC1 (mm) or 32FC1 (m)")
        raise DataError(self.path, f"{self.depth_topic}: unsupported depth encoding {msg.encoding!r}")

    def _decode_rgb(self, msg, ref: _MessageRef) -> np.ndarray:
        if not hasattr(msg, "encoding"):  # CompressedImage
            img = decode_image(bytes(np.asarray(msg.data, dtype=np.uint8)), f"{self.path} ({self.rgb_topic})")
            if img.dtype != np.uint8:
                raise DataError(self.path, f"{self.rgb_topic}: compressed colour image is not 8-bit")
            if img.ndim == 2:
                img = np.repeat(img[:, :, None], 3, axis=2)
            return np.ascontiguousarray(img[:, :, :3])
        enc = msg.encoding.lower()
        if enc in ("rgb8", "bgr8"):
            img = self._pixels(msg, ref, np.uint8, 3)
            return np.ascontiguousarray(img[:, :, ::-1]) if enc == "bgr8" else img
        if enc in ("rgba8", "bgra8"):
            img = self._pixels(msg, ref, np.uint8, 4)[:, :, :3]
            return np.ascontiguousarray(img[:, :, ::-1] if enc == "bgra8" else img)
        if enc in ("mono8", "8uc1"):
            return np.repeat(self._pixels(msg, ref, np.uint8, 1)[:, :, None], 3, axis=2)
        raise DataError(self.path, f"{self.rgb_topic}: unsupported colour encoding {msg.encoding!r}")


class _TfTree:
    """Transforms from ``/tf`` and ``/tf_static``: parent -> child edges, static or timed."""

    def __init__(self, source: Path):
        self.source = source
        self.parent: dict[str, str] = {}
        self.static: dict[str, np.ndarray] = {}  # child -> T_parent_child
        self.dynamic: dict[str, Trajectory] = {}

    @classmethod
    def from_bag(cls, reader, source: Path) -> "_TfTree":
        tree = cls(source)
        samples: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {}
        conns = [c for c in reader.connections if c.msgtype in TF_TYPES]
        if not conns:  # (an empty connection list would make rosbags yield every message)
            return tree
        for conn, _, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise DataError(source, f"cannot read {conn.topic} ({type(exc).__name__}: {exc})") from None
            static = conn.topic.rstrip("/").endswith("tf_static")
            for tf in msg.transforms:
                parent, child = _frame_id(tf.header.frame_id), _frame_id(tf.child_frame_id)
                if tree.parent.setdefault(child, parent) != parent:
                    raise DataError(source, f"{conn.topic}: frame {child!r} has two parents "
                                            f"({tree.parent[child]!r} and {parent!r})")
                tr, rot = tf.transform.translation, tf.transform.rotation
                q = validate_quaternion([rot.x, rot.y, rot.z, rot.w], source)
                t = np.array([tr.x, tr.y, tr.z], dtype=np.float64)
                if not np.all(np.isfinite(t)):
                    raise DataError(source, f"{conn.topic}: translation of {parent} -> {child} is not finite")
                if static:
                    tree.static[child] = pose_from_tq(t, q)
                else:
                    samples.setdefault(child, []).append((_stamp(tf.header), t, q))
        for child, s in samples.items():
            s.sort(key=lambda x: x[0])
            s = [x for i, x in enumerate(s) if i == 0 or x[0] > s[i - 1][0]]
            tree.dynamic[child] = Trajectory(np.array([x[0] for x in s]), np.array([x[1] for x in s]),
                                             np.array([x[2] for x in s]), source)
        return tree

    def chain(self, frame: str) -> list[str]:
        """Frames from ``frame`` up to its root (``frame`` first)."""
        out = [frame]
        while out[-1] in self.parent:
            out.append(self.parent[out[-1]])
            if len(out) > 1000:
                raise DataError(self.source, "the /tf tree has a cycle")
        return out

    def root_of(self, frame: str) -> str:
        return self.chain(frame)[-1]

    def connects(self, world: str, frame: str) -> bool:
        return world != frame and world in self.chain(frame)

    def lookup(self, world: str, frame: str, t: float, tolerance: float) -> np.ndarray | None:
        """``T_world_frame`` at time ``t``, or ``None`` if a timed edge has no sample near ``t``."""
        T = np.eye(4)
        for child in self.chain(frame):
            if child == world:
                return T
            if child in self.static:
                edge = self.static[child]
            else:
                edge = self.dynamic[child].interpolate(t, tolerance)
                if edge is None:
                    return None
            T = edge @ T
        return None


def read_rosbag(path: str | Path, **kwargs) -> RosbagSequence:
    """Open a ROS 1 bag file or ROS 2 bag folder (see :class:`RosbagSequence`)."""
    return RosbagSequence(path, **kwargs)
