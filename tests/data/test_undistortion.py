"""Undistortion moves a known point to its pinhole pixel (TUM fr1 / fr2, intrinsics.txt,
ROS plumb_bob and rational_polynomial camera info).

Known 3-D points are projected with the distortion model (OpenCV's ``projectPoints``
with the published coefficients); a marker is drawn there in the distorted image (a
Gaussian blob in colour, a disc of nearer depth in depth). After the reader undistorts
the frame, each marker's centroid must sit at the point's pinhole projection ``K X / z``,
while in the raw image it sits several pixels away: colour (bilinear) to 0.2 px; depth
(nearest neighbour, which can only move whole pixels) to 0.6 px per axis, half a pixel
of rounding plus 0.1 px from drawing the disc on the pixel grid, with no shift common to
all markers (mean error under 0.25 px per axis).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from pdcmap.data.imageio import DataWarning
from pdcmap.data.poses import write_tum_trajectory
from pdcmap.data.rosbag import read_rosbag
from pdcmap.data.tum import read_tum

from _readers_helpers import write_tum_folder

COLOUR_TOLERANCE_PX = 0.2
DEPTH_TOLERANCE_PX = 0.6  # per axis
DEPTH_BIAS_PX = 0.25  # per axis, mean over the markers
BACKGROUND_M, MARKER_M = 3.0, 1.5
DEPTH_DISC_PX = 5.0
BLOB_SIGMA_PX = 1.5


def pinhole_targets(width: int, height: int) -> np.ndarray:
    """Pinhole pixels of the test points: near the four corners, off-centre, and centre."""
    fx, fy = np.array([0.14, 0.86]), np.array([0.16, 0.84])
    corners = [(x * width, y * height) for x in fx for y in fy]
    return np.array(corners + [(0.35 * width, 0.62 * height), (0.5 * width, 0.5 * height)])


def distorted_pixels(targets: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """Where the points seen at the pinhole pixels ``targets`` land in the distorted image."""
    z = 2.0
    rays = np.linalg.solve(K, np.c_[targets, np.ones(len(targets))].T).T  # (x/z, y/z, 1)
    points = rays * z
    projected, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K,
                                     np.asarray(dist, np.float64))
    return projected.reshape(-1, 2)


def marker_images(centres: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Distorted RGB (red Gaussian blobs on black) and depth (discs at MARKER_M on BACKGROUND_M)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    red = np.zeros((height, width))
    depth = np.full((height, width), BACKGROUND_M)
    for cu, cv in centres:
        r2 = (u - cu) ** 2 + (v - cv) ** 2
        red += 250.0 * np.exp(-r2 / (2 * BLOB_SIGMA_PX**2))
        depth[r2 <= DEPTH_DISC_PX**2] = MARKER_M
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[..., 0] = np.clip(np.rint(red), 0, 255).astype(np.uint8)
    return rgb, depth


def marker_centroids(rgb: np.ndarray, depth: np.ndarray, near: np.ndarray, radius: int = 12):
    """Intensity-weighted blob centroid and depth-disc centroid in a window around each ``near``."""
    blobs, discs = [], []
    for cu, cv in near:
        u0, v0 = int(round(cu)) - radius, int(round(cv)) - radius
        win = np.s_[v0:v0 + 2 * radius + 1, u0:u0 + 2 * radius + 1]
        vv, uu = np.mgrid[v0:v0 + 2 * radius + 1, u0:u0 + 2 * radius + 1]
        w = rgb[win][..., 0].astype(np.float64)
        blobs.append(((w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()))
        disc = np.isclose(depth[win], MARKER_M, atol=1e-3)
        assert disc.sum() > 20, "depth marker lost"
        discs.append((uu[disc].mean(), vv[disc].mean()))
    return np.array(blobs), np.array(discs)


def check_markers(frame_rgb, frame_depth, targets):
    """Each marker of an undistorted frame at its pinhole pixel (see the module docstring)."""
    blobs, discs = marker_centroids(frame_rgb, frame_depth, targets)
    np.testing.assert_array_less(np.linalg.norm(blobs - targets, axis=1), COLOUR_TOLERANCE_PX)
    np.testing.assert_array_less(np.abs(discs - targets), DEPTH_TOLERANCE_PX)
    np.testing.assert_array_less(np.abs((discs - targets).mean(axis=0)), DEPTH_BIAS_PX)
    return blobs, discs


def write_marker_tum(root, K, dist, width, height, intrinsics_line=None):
    info = write_tum_folder(root, n=1, width=width, height=height, intrinsics_line=intrinsics_line)
    targets = pinhole_targets(width, height)
    distorted = distorted_pixels(targets, K, dist)
    rgb, depth = marker_images(distorted, width, height)
    cv2.imwrite(str(next((root / "rgb").glob("*.png"))), rgb[:, :, ::-1])  # OpenCV writes BGR
    cv2.imwrite(str(next((root / "depth").glob("*.png"))), np.rint(depth * 5000).astype(np.uint16))
    return info, targets, distorted


# The TUM RGB-D colour cameras as published (vision.in.tum.de, "file formats": fx fy cx
# cy, d0..d4 = k1 k2 p1 p2 k3), written out here so that a typo in the reader's table fails.
PUBLISHED = {
    "fr1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
}


@pytest.mark.parametrize("camera", ["fr1", "fr2"])
def test_tum_freiburg_undistortion_moves_points_to_their_pinhole_pixels(tmp_path, camera):
    (fx, fy, cx, cy), dist = PUBLISHED[camera]
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    root = tmp_path / f"rgbd_dataset_freiburg{camera[-1]}_markers"
    _, targets, distorted = write_marker_tum(root, K, dist, 640, 480)
    # The published distortion moves the corner points by several pixels: a real test.
    shift = np.linalg.norm(distorted - targets, axis=1)
    assert shift[:4].min() > 3.0
    seq = read_tum(root)
    assert seq.intrinsics.as_tuple() == (fx, fy, cx, cy)  # the undistorted image keeps K
    frame = seq[0]
    check_markers(frame.rgb, frame.depth, targets)
    # Read without undistortion, the markers stay where the lens put them.
    with pytest.warns(DataWarning, match="not undistorted"):
        raw = read_tum(root, undistort=False)[0]
    blobs, _ = marker_centroids(raw.rgb, raw.depth, distorted)
    np.testing.assert_array_less(np.linalg.norm(blobs - distorted, axis=1), COLOUR_TOLERANCE_PX)


def test_intrinsics_file_distortion_is_undistorted(tmp_path):
    # A small barrel-distorted camera given by intrinsics.txt (k1 k2 p1 p2 k3).
    width, height = 160, 120
    K = np.array([[140.0, 0, 79.5], [0, 138.0, 61.0], [0, 0, 1]])
    dist = (-0.28, 0.09, 0.0012, -0.0018, -0.01)
    line = f"140 138 79.5 61 {width} {height} 5000 " + " ".join(str(d) for d in dist)
    _, targets, distorted = write_marker_tum(tmp_path / "barrel", K, dist, width, height, intrinsics_line=line)
    assert np.linalg.norm(distorted - targets, axis=1)[:4].min() > 3.0
    frame = read_tum(tmp_path / "barrel")[0]
    check_markers(frame.rgb, frame.depth, targets)


# --- ROS bags ---------------------------------------------------------------------------

T0 = 1700000000.0


def write_ros2_marker_bag(path, K, dist, model, rgb, depth_m):
    """One ROS 2 frame: rgb8 colour, 32FC1 depth (m) and a camera info with ``dist``."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    stamp = T["builtin_interfaces/msg/Time"](sec=int(T0), nanosec=0)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam_optical")
    h, w = depth_m.shape

    def image(array, encoding):
        flat = np.ascontiguousarray(array).view(np.uint8).reshape(-1)
        return T["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding, is_bigendian=0,
                                          step=flat.size // h, data=flat)

    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    P = np.c_[K, np.zeros(3)].reshape(-1)
    info = T["sensor_msgs/msg/CameraInfo"](header=header, height=h, width=w, distortion_model=model,
                                           d=np.asarray(dist, np.float64), k=K.reshape(-1), r=np.eye(3).reshape(-1),
                                           p=P, binning_x=0, binning_y=0, roi=roi)
    with Writer(path, version=9) as writer:
        c_rgb = writer.add_connection("/cam/color/image_raw", "sensor_msgs/msg/Image", typestore=store)
        c_depth = writer.add_connection("/cam/depth/image_raw", "sensor_msgs/msg/Image", typestore=store)
        c_info = writer.add_connection("/cam/color/camera_info", "sensor_msgs/msg/CameraInfo", typestore=store)
        t = int(T0 * 1e9)
        writer.write(c_info, t, store.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
        writer.write(c_rgb, t, store.serialize_cdr(image(rgb, "rgb8"), "sensor_msgs/msg/Image"))
        writer.write(c_depth, t, store.serialize_cdr(image(depth_m.astype(np.float32), "32FC1"),
                                                     "sensor_msgs/msg/Image"))


@pytest.mark.parametrize("model, dist", [
    ("plumb_bob", (0.3, -0.2, 0.0011, -0.0016, 0.05)),  # k1 k2 p1 p2 k3: pincushion
    ("rational_polynomial", (-0.3, 0.1, 0.001, 0.0005, 0.0, 0.02, 0.01, 0.0)),  # + k4 k5 k6
])
def test_ros_camera_info_undistortion_moves_points_to_their_pinhole_pixels(tmp_path, model, dist):
    width, height = 160, 120
    K = np.array([[150.0, 0, 80.5], [0, 148.0, 58.5], [0, 0, 1]])
    targets = pinhole_targets(width, height)
    distorted = distorted_pixels(targets, K, dist)
    assert np.linalg.norm(distorted - targets, axis=1)[:4].min() > 3.0
    rgb, depth = marker_images(distorted, width, height)
    bag = tmp_path / "markers"
    write_ros2_marker_bag(bag, K, dist, model, rgb, depth)
    traj = tmp_path / "poses.txt"
    write_tum_trajectory(traj, [T0], [np.eye(4)])
    with read_rosbag(bag, trajectory=traj) as seq:
        assert seq.intrinsics.as_tuple() == (150.0, 148.0, 80.5, 58.5)  # the undistorted image keeps K
        frame = seq[0]
    check_markers(frame.rgb, frame.depth, targets)
