"""Render the README's occupancy cross-section (docs/cross_section.png).

A procedural room (``pdcmap.data.scenes``; default living room, seed 1) is ray-cast with exact depth from
a camera walking down the room and looking around; the frames are integrated into an
OccupancyMap at 2 cm and a horizontal slice is drawn. Also writes the map's mesh.

    .venv/bin/python docs/make_cross_section.py [--out docs/cross_section.png] [--z 0.5]
        [--ply mesh.ply] [--map room.pdcmap]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pdcmap._open3d import open3d
from pdcmap.data.scenes import SceneConfig, make_scene
from pdcmap.mapping import MapConfig, OccupancyMap
from pdcmap.mapping.cross_section import cross_section, save_cross_section_png
from pdcmap.mapping.mesh import mesh_map, write_ply

WIDTH, HEIGHT = 320, 240
INTRINSICS = (262.5, 262.5, 159.5, 119.5)  # the Kinect-like default, halved


def camera_pose(position: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """Camera-to-world pose, OpenCV axes (x right, y down, z forward), world z up."""
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, np.cross(forward, right), forward], axis=1)
    T[:3, 3] = position
    return T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("cross_section.png"))
    parser.add_argument("--ply", type=Path, default=None, help="also write the map's mesh here")
    parser.add_argument("--family", default="living_room")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--voxel-size", type=float, default=0.02)
    parser.add_argument("--z", type=float, default=0.5, help="height of the slice (m)")
    parser.add_argument("--map", type=Path, default=None, help="also save the map here")
    args = parser.parse_args()

    scene = make_scene(args.family, args.seed, SceneConfig(backdrop=False))
    o3d = open3d()
    raycaster = o3d.t.geometry.RaycastingScene()
    raycaster.add_triangles(o3d.core.Tensor(scene.vertices.astype(np.float32)),
                            o3d.core.Tensor(scene.faces.astype(np.uint32)))
    x0, y0, x1, y1 = scene.rooms[0].rect
    fx, fy, cx, cy = INTRINSICS
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    rays_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)

    occupancy = OccupancyMap(MapConfig(voxel_size=args.voxel_size, map_size=15.0))
    start = time.perf_counter()
    for i in range(args.frames):
        s = i / max(args.frames - 1, 1)
        position = np.array([x0 + 1.0 + s * (x1 - x0 - 2.0), 0.5 * (y0 + y1) + 0.4 * np.sin(5 * s), 1.35])
        T = camera_pose(position, yaw=2 * np.pi * 2.0 * s, pitch=-0.3 + 0.25 * np.sin(9 * s))
        directions = rays_cam @ T[:3, :3].T  # scaled so the camera-frame z is 1
        rays = np.concatenate([np.broadcast_to(position, directions.shape), directions], axis=1)
        hit = raycaster.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        depth = np.where(np.isfinite(hit), hit, 0.0).reshape(HEIGHT, WIDTH).astype(np.float32)
        occupancy.integrate(depth, T, INTRINSICS)
    print(f"integrated {args.frames} frames in {time.perf_counter() - start:.1f} s: {occupancy}")

    margin = 0.4
    section = cross_section(occupancy, "z", args.z, extent=(x0 - margin, x1 + margin, y0 - margin, y1 + margin))
    family = args.family.replace("_", " ")
    title = (f"Occupancy at z = {args.z:.2f} m: procedural {family}, {args.frames} frames, "
             f"{args.voxel_size * 100:.0f} cm voxels")
    save_cross_section_png(section, args.out, title=title)
    print(f"wrote {args.out}")
    if args.map is not None:
        occupancy.save(args.map)
        print(f"wrote {args.map}")
    if args.ply is not None:
        vertices, faces = mesh_map(occupancy)
        write_ply(args.ply, vertices, faces)
        print(f"wrote {args.ply}: {len(vertices)} vertices, {len(faces)} faces")


if __name__ == "__main__":
    main()
