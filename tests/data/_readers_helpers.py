"""Helpers for the reader tests: tiny TUM RGB-D folders written on the fly."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pdcmap.data.poses import matrix_to_quat


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def write_tum_folder(root: Path, n: int = 4, width: int = 64, height: int = 48, depth_m: float = 2.0,
                     scale: float = 5000.0, rgb_offset: float = 0.003, pose_rate: float = 100.0,
                     intrinsics_line: str | None = "55 55 31.5 23.5 {w} {h} {s}") -> dict:
    """Write a TUM-style folder with ``n`` frames at 10 Hz and poses at ``pose_rate`` Hz.

    The camera moves along x at 1 m/s and yaws at 0.5 rad/s, so poses at any time are
    known in closed form (returned as ``truth(t) -> T_WC``). Depth is a plane at
    ``depth_m`` with a small per-frame ramp so frames differ.
    """
    root.mkdir(parents=True, exist_ok=True)
    (root / "rgb").mkdir(exist_ok=True)
    (root / "depth").mkdir(exist_ok=True)
    t0 = 1000.0
    depth_t = t0 + 0.1 * np.arange(n)
    rgb_lines, depth_lines = ["# color images", "# timestamp filename"], ["# depth maps", "# timestamp filename"]
    rng = np.random.default_rng(0)
    for i, t in enumerate(depth_t):
        ts_d, ts_c = f"{t:.6f}", f"{t + rgb_offset:.6f}"
        depth = np.full((height, width), depth_m, np.float64) + 0.01 * i + np.linspace(0, 0.1, width)[None, :]
        cv2.imwrite(str(root / "depth" / f"{ts_d}.png"), np.rint(depth * scale).astype(np.uint16))
        rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
        cv2.imwrite(str(root / "rgb" / f"{ts_c}.png"), rgb)
        depth_lines.append(f"{ts_d} depth/{ts_d}.png")
        rgb_lines.append(f"{ts_c} rgb/{ts_c}.png")
    (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_lines) + "\n")

    def truth(t: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = rotation_z(0.5 * (t - t0))
        T[:3, 3] = [1.0 * (t - t0), 0.2, 1.5]
        return T

    pose_t = np.arange(t0 - 0.01, depth_t[-1] + 0.02, 1.0 / pose_rate)
    lines = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for t in pose_t:
        T = truth(t)
        q = matrix_to_quat(T[:3, :3])
        lines.append(f"{t:.4f} " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *q)))
    (root / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    if intrinsics_line is not None:
        (root / "intrinsics.txt").write_text(
            "# fx fy cx cy width height depth_scale\n" + intrinsics_line.format(w=width, h=height, s=scale) + "\n")
    return {"depth_t": depth_t, "truth": truth, "root": root}
