"""ROS 1 and ROS 2 bags, written here with rosbags and read back."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from pdcmap.data.imageio import DataWarning
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.data.poses import matrix_to_quat, pose_from_tq, write_tum_trajectory
from pdcmap.data.rosbag import RosbagSequence, read_rosbag
from pdcmap.errors import DataError

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_typestore, get_types_from_msg  # noqa: E402

W, H = 32, 24
FX, FY, CX, CY = 30.0, 31.0, 15.5, 11.5
T0 = 1700000000.0


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def world_camera(t):
    """Ground truth T_world_camera at time t (for both bags)."""
    return pose_from_tq([0.5 * (t - T0), 1.0, 0.3], matrix_to_quat(rot_z(0.2 * (t - T0))))


# Fixed base -> optical-camera mount (optical frame: z forward = base x, x right = -base y).
BASE_CAMERA = np.array([[0.0, 0.0, 1.0, 0.1], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.2], [0, 0, 0, 1.0]])


def frame_images(i):
    rng = np.random.default_rng(i)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth_m = (1.0 + 0.1 * i + np.linspace(0, 0.5, W)[None, :] * np.ones((H, 1))).astype(np.float32)
    depth_m[0, 0] = 0.0
    return rgb, depth_m


def _time(store, t):
    Time = store.types["builtin_interfaces/msg/Time"]
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _header(store, t, frame_id, ros1):
    Header = store.types["std_msgs/msg/Header"]
    if ros1:
        return Header(seq=0, stamp=_time(store, t), frame_id=frame_id)
    return Header(stamp=_time(store, t), frame_id=frame_id)


def _image(store, t, frame_id, ros1, array, encoding):
    Image = store.types["sensor_msgs/msg/Image"]
    data = np.ascontiguousarray(array)
    h, w = data.shape[:2]
    flat = data.view(np.uint8).reshape(-1)
    return Image(header=_header(store, t, frame_id, ros1), height=h, width=w, encoding=encoding,
                 is_bigendian=0, step=flat.size // h, data=flat)


def _camera_info(store, t, frame_id, ros1, D=(0.0,) * 5):
    CameraInfo = store.types["sensor_msgs/msg/CameraInfo"]
    Roi = store.types["sensor_msgs/msg/RegionOfInterest"]
    K = np.array([FX, 0, CX, 0, FY, CY, 0, 0, 1.0])
    R = np.eye(3).reshape(-1)
    P = np.array([FX, 0, CX, 0, 0, FY, CY, 0, 0, 0, 1.0, 0])
    roi = Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    fields = dict(header=_header(store, t, frame_id, ros1), height=H, width=W, distortion_model="plumb_bob",
                  binning_x=0, binning_y=0, roi=roi)
    if ros1:
        fields.update(D=np.array(D), K=K, R=R, P=P)
    else:
        fields.update(d=np.array(D), k=K, r=R, p=P)
    return CameraInfo(**fields)


def _tf_message(store, t, parent, child, T, ros1):
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    Transform = store.types["geometry_msgs/msg/Transform"]
    TransformStamped = store.types["geometry_msgs/msg/TransformStamped"]
    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    q = matrix_to_quat(T[:3, :3])
    tf = TransformStamped(header=_header(store, t, parent, ros1), child_frame_id=child,
                          transform=Transform(translation=Vector3(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                              rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
    return TFMessage(transforms=[tf])


def write_ros1_bag(path, n=4, skip_tf_after=None, saturated_rows=0):
    """ROS 1: rgb8 colour, 16UC1 depth (mm), camera info, /tf world->base and static base->camera.

    With ``saturated_rows``, the top rows of every depth image hold 65535 (saturated)."""
    from rosbags.rosbag1 import Writer

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    with Writer(path) as w:
        c_rgb = w.add_connection("/camera/rgb/image_color", "sensor_msgs/msg/Image", typestore=store)
        c_depth = w.add_connection("/camera/depth/image", "sensor_msgs/msg/Image", typestore=store)
        c_info = w.add_connection("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo", typestore=store)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=store)
        c_static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=store, latching=1)
        ser = store.serialize_ros1
        w.write(c_static, int(T0 * 1e9), ser(_tf_message(store, T0, "/base_link", "camera_optical", BASE_CAMERA,
                                                         True), "tf2_msgs/msg/TFMessage"))
        # Poses at 50 Hz over the whole span.
        for k in range(int(0.1 * n * 50) + 3):
            t = T0 - 0.02 + k / 50.0
            if skip_tf_after is not None and t > skip_tf_after:
                break
            T_wb = world_camera(t) @ np.linalg.inv(BASE_CAMERA)
            w.write(c_tf, int(t * 1e9), ser(_tf_message(store, t, "world", "base_link", T_wb, True),
                                            "tf2_msgs/msg/TFMessage"))
        for i in range(n):
            t = T0 + 0.1 * i
            rgb, depth = frame_images(i)
            w.write(c_info, int(t * 1e9), ser(_camera_info(store, t, "camera_optical", True),
                                              "sensor_msgs/msg/CameraInfo"))
            w.write(c_rgb, int((t + 0.005) * 1e9),
                    ser(_image(store, t + 0.005, "camera_optical", True, rgb, "rgb8"), "sensor_msgs/msg/Image"))
            mm = np.rint(depth * 1000).astype(np.uint16)
            mm[:saturated_rows] = 65535
            w.write(c_depth, int(t * 1e9), ser(_image(store, t, "camera_optical", True, mm, "16UC1"),
                                               "sensor_msgs/msg/Image"))


def write_ros2_bag(path, n=3, distortion=(0.0,) * 5):
    """ROS 2: bgr8 colour, 32FC1 depth (m), camera info; no /tf (poses from a TUM file)."""
    from rosbags.rosbag2 import Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9) as w:
        c_rgb = w.add_connection("/cam/color/image_raw", "sensor_msgs/msg/Image", typestore=store)
        c_depth = w.add_connection("/cam/aligned_depth/image_raw", "sensor_msgs/msg/Image", typestore=store)
        c_info = w.add_connection("/cam/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=store)
        ser = store.serialize_cdr
        for i in range(n):
            t = T0 + 0.1 * i
            rgb, depth = frame_images(i)
            w.write(c_info, int(t * 1e9), ser(_camera_info(store, t, "cam_optical", False, distortion),
                                              "sensor_msgs/msg/CameraInfo"))
            w.write(c_rgb, int(t * 1e9), ser(_image(store, t, "cam_optical", False, rgb[:, :, ::-1], "bgr8"),
                                             "sensor_msgs/msg/Image"))
            w.write(c_depth, int(t * 1e9), ser(_image(store, t, "cam_optical", False, depth, "32FC1"),
                                               "sensor_msgs/msg/Image"))


def test_ros1_bag_with_tf_chain(tmp_path):
    bag = tmp_path / "rgbd.bag"
    write_ros1_bag(bag)
    assert detect_kind(bag) == "rosbag"
    seq = open_sequence(bag)
    assert isinstance(seq, RosbagSequence)
    assert len(seq) == 4
    assert seq.depth_topic == "/camera/depth/image" and seq.rgb_topic == "/camera/rgb/image_color"
    assert seq.intrinsics.as_tuple() == (FX, FY, CX, CY) and seq.intrinsics.shape == (H, W)
    assert seq.world_frame == "world" and seq.camera_frame == "camera_optical"
    for i, frame in enumerate(seq):
        rgb, depth = frame_images(i)
        assert frame.timestamp == pytest.approx(T0 + 0.1 * i, abs=1e-6)
        assert np.array_equal(frame.rgb, rgb)
        assert np.abs(frame.depth - depth).max() <= 0.0005 + 1e-6  # mm quantisation
        assert frame.depth[0, 0] == 0.0
        # world->base (interpolated at 50 Hz) composed with the static base->camera mount.
        assert np.allclose(frame.T_WC, world_camera(frame.timestamp), atol=1e-6)
    seq.close()


def test_ros2_bag_with_tum_trajectory(tmp_path):
    bag = tmp_path / "rgbd_ros2"
    write_ros2_bag(bag)
    traj = tmp_path / "poses.txt"
    stamps = T0 + np.arange(0, 0.35, 0.01)
    write_tum_trajectory(traj, stamps, np.stack([world_camera(t) for t in stamps]))
    with pytest.raises(DataError, match="no pose source"):
        read_rosbag(bag)
    assert detect_kind(bag) == "rosbag"
    with read_rosbag(bag, trajectory=traj) as seq:
        assert len(seq) == 3 and seq.depth_topic == "/cam/aligned_depth/image_raw"
        for i in range(3):
            frame = seq[i]
            rgb, depth = frame_images(i)
            assert np.array_equal(frame.rgb, rgb)  # bgr8 converted to RGB
            assert np.array_equal(frame.depth, depth)  # 32FC1 metres, exact
            assert np.allclose(frame.T_WC, world_camera(frame.timestamp), atol=1e-6)
        # Sequences go to DataLoader workers: they pickle and reopen the bag lazily.
        clone = pickle.loads(pickle.dumps(seq))
        assert np.array_equal(clone[2].depth, seq[2].depth)
        clone.close()


def test_frames_without_tf_are_skipped(tmp_path):
    bag = tmp_path / "short_tf.bag"
    write_ros1_bag(bag, n=4, skip_tf_after=T0 + 0.15)
    with pytest.warns(DataWarning, match="2 depth frame.*no pose"):
        seq = read_rosbag(bag)
    assert len(seq) == 2 and seq.skipped_no_pose == 2


def test_distorted_camera_info_is_undistorted_or_warned(tmp_path):
    bag = tmp_path / "distorted"
    write_ros2_bag(bag, n=1, distortion=(0.2, -0.1, 0.0, 0.0, 0.0))
    traj = tmp_path / "poses.txt"
    write_tum_trajectory(traj, [T0], [np.eye(4)])
    seq = read_rosbag(bag, trajectory=traj)
    assert seq.undistorter is not None
    _, depth = frame_images(0)
    out = seq[0].depth
    assert not np.array_equal(out, depth)
    assert set(np.unique(out)) <= set(np.unique(depth)) | {0.0}  # nearest neighbour only
    with pytest.warns(DataWarning, match="distortion"):
        raw = read_rosbag(bag, trajectory=traj, undistort=False)
    assert np.array_equal(raw[0].depth, depth)


def test_topic_errors(tmp_path):
    bag = tmp_path / "rgbd.bag"
    write_ros1_bag(bag, n=1)
    with pytest.raises(DataError, match="/nope is not an image topic"):
        read_rosbag(bag, depth_topic="/nope")
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\nnot really")
    with pytest.raises(DataError, match="cannot open ROS bag"):
        read_rosbag(tmp_path / "broken.bag")


def test_saturated_16bit_depth_is_no_measurement(tmp_path):
    bag = tmp_path / "saturated.bag"
    write_ros1_bag(bag, n=3, saturated_rows=6)  # 6 of 24 rows: 25 %
    seq = open_sequence(bag)
    with pytest.warns(DataWarning, match=r"25\.0 % of the depth pixels hold 65535") as caught:
        frames = list(seq)
    assert sum("65535" in str(w.message) for w in caught) == 1
    for frame in frames:
        assert np.all(frame.depth[:6] == 0) and np.all(frame.depth[6:, 1:] > 0)
    assert seq.saturation.frames == 3
    seq.close()
