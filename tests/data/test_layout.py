"""The pdcmap folder layout: LayoutWriter -> read_layout round trip, atomicity, detection."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.data.frame import Frame, Intrinsics
from pdcmap.data.imageio import decode_depth, encode_depth
from pdcmap.data.layout import LayoutSequence, LayoutWriter, is_layout, read_layout, write_layout
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.data.poses import pose_from_tq
from pdcmap.errors import DataError

K = Intrinsics(fx=55.0, fy=55.0, cx=31.5, cy=23.5, width=64, height=48)


def make_frames(n: int = 3, seed: int = 0, ground_truth: bool = True) -> list[Frame]:
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        q = rng.normal(size=4)
        normals = rng.normal(size=(48, 64, 3))
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        normals[:5, :5] = 0.0  # no surface
        depth = rng.uniform(0.5, 12.0, (48, 64)).astype(np.float32)
        depth[10:20, 10:20] = 0.0  # a hole
        depth[0, :3] = np.nan
        frame = Frame(rgb=rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), depth=depth,
                      T_WC=pose_from_tq(rng.normal(size=3), q / np.linalg.norm(q)),
                      timestamp=100.0 + i / 30.0, intrinsics=K, index=i)
        if ground_truth:
            frame.depth_gt = rng.uniform(0.5, 30.0, (48, 64)).astype(np.float32)
            frame.normals_gt = normals.astype(np.float32)
            frame.boundary_gt = rng.integers(0, 3, (48, 64)).astype(np.uint8)
            frame.material = rng.integers(-1, 40, (48, 64)).astype(np.int32)
            frame.hole_cause = rng.integers(0, 7, (48, 64)).astype(np.uint8)
        frames.append(frame)
    return frames


def test_round_trip_is_exact_to_the_quantisation(tmp_path):
    frames = make_frames()
    scale = 2000.0
    with LayoutWriter(tmp_path / "seq", K, depth_scale=scale) as writer:
        for f in frames:
            writer.write(f)
    seq = read_layout(tmp_path / "seq")
    assert isinstance(seq, LayoutSequence)
    assert len(seq) == 3 and seq.intrinsics == K and seq.depth_scale == scale
    assert seq.has_ground_truth
    assert np.allclose(seq.timestamps, [f.timestamp for f in frames], atol=1e-6)
    for f, g in zip(frames, seq):
        assert np.array_equal(g.rgb, f.rgb)
        # Depth: exactly the quantised value (NaN and holes read back as 0).
        assert np.array_equal(g.depth, decode_depth(encode_depth(f.depth, scale), scale))
        assert np.nanmax(np.abs(g.depth - np.nan_to_num(f.depth))) <= 0.5 / scale + 1e-6
        assert g.depth[0, 0] == 0.0 and np.all(g.depth[10:20, 10:20] == 0)
        assert np.array_equal(g.depth_gt, decode_depth(encode_depth(f.depth_gt, scale), scale))
        # Normals to the 16-bit quantisation (half a step of 2 / 65535); no-surface stays 0.
        assert np.abs(g.normals_gt - f.normals_gt).max() <= 1.0 / 65535 + 1e-7
        assert np.all(g.normals_gt[:5, :5] == 0)
        assert np.array_equal(g.boundary_gt, f.boundary_gt)
        assert np.array_equal(g.material, f.material) and g.material.dtype == np.int32
        assert np.array_equal(g.hole_cause, f.hole_cause)
        assert np.abs(g.T_WC - f.T_WC).max() < 1e-14
    assert not list((tmp_path / "seq").rglob("*.tmp"))


def test_frames_without_ground_truth(tmp_path):
    n = write_layout(tmp_path / "seq", make_frames(2, ground_truth=False), K)
    assert n == 2
    seq = read_layout(tmp_path / "seq")
    assert not seq.has_ground_truth
    f = seq[1]
    assert f.depth_gt is None and f.normals_gt is None and f.material is None and f.hole_cause is None
    assert not (tmp_path / "seq" / "depth_gt.txt").exists()


def test_frame_without_colour_is_skipped_and_ground_truth_stays_with_its_frame(tmp_path):
    from pdcmap.data.imageio import DataWarning

    frames = make_frames(4)
    write_layout(tmp_path / "seq", frames, K)
    rgb_index = tmp_path / "seq" / "rgb.txt"
    lines = rgb_index.read_text().splitlines(keepends=True)
    comments = [ln for ln in lines if ln.startswith("#")]
    entries = [ln for ln in lines if not ln.startswith("#")]
    rgb_index.write_text("".join(comments + entries[:1] + entries[2:]))  # drop frame 1's colour image
    with pytest.warns(DataWarning, match="1 depth frame.* no colour image"):
        seq = read_layout(tmp_path / "seq")
    assert len(seq) == 3 and seq.skipped_no_rgb == 1 and seq.skipped_no_pose == 0
    for g, f in zip(seq, [frames[0], frames[2], frames[3]]):
        assert g.timestamp == pytest.approx(f.timestamp, abs=1e-6)
        assert np.array_equal(g.depth_gt, decode_depth(encode_depth(f.depth_gt, 5000.0), 5000.0))


def test_scene_mesh_and_meta(tmp_path):
    rng = np.random.default_rng(1)
    vertices, faces = rng.normal(size=(12, 3)), rng.integers(0, 12, (7, 3))
    with LayoutWriter(tmp_path / "seq", K) as writer:
        writer.write(make_frames(1)[0])
        writer.write_scene_mesh(vertices, faces)
        writer.write_meta({"family": "office", "seed": np.int64(7), "size": (640, 480), "rates": np.array([0.5])})
    seq = read_layout(tmp_path / "seq")
    v, f = seq.scene_mesh()
    assert np.allclose(v, vertices) and np.array_equal(f, faces)
    assert seq.meta == {"family": "office", "seed": 7, "size": [640, 480], "rates": [0.5]}
    assert seq.scene_mesh_path.name == "scene.ply"


def test_existing_layout_needs_overwrite_and_leaves_no_stale_frames(tmp_path):
    out = tmp_path / "seq"
    write_layout(out, make_frames(3), K)
    with pytest.raises(DataError, match="overwrite"):
        LayoutWriter(out, K)
    write_layout(out, make_frames(1, seed=5, ground_truth=False), K, overwrite=True)
    seq = read_layout(out)
    assert len(seq) == 1 and not seq.has_ground_truth
    assert len(list((out / "rgb").glob("*.png"))) == 1
    assert not list((out / "normals_gt").glob("*.png"))


def test_interrupted_writing_leaves_no_index(tmp_path):
    out = tmp_path / "seq"
    with pytest.raises(RuntimeError):
        with LayoutWriter(out, K) as writer:
            writer.write(make_frames(1)[0])
            raise RuntimeError("killed")
    assert not (out / "depth.txt").exists()
    with pytest.raises(DataError, match="depth.txt"):
        read_layout(out)


def test_writer_rejects_bad_frames_before_writing(tmp_path):
    writer = LayoutWriter(tmp_path / "seq", K)
    good = make_frames(2)
    writer.write(good[1])
    with pytest.raises(ValueError, match="not after"):
        writer.write(good[0])  # earlier timestamp
    bad = make_frames(1, seed=2)[0]
    bad.timestamp = 200.0
    bad.material[0, 0] = 70000
    with pytest.raises(ValueError, match="material"):
        writer.write(bad)
    assert not (tmp_path / "seq" / "rgb" / "200.000000.png").exists()  # nothing half-written
    bad = make_frames(1)[0]
    bad.timestamp, bad.depth = 300.0, np.zeros((10, 10), np.float32)
    with pytest.raises(ValueError, match="depth is"):
        writer.write(bad)
    bad = make_frames(1)[0]
    bad.timestamp, bad.T_WC = 400.0, np.full((4, 4), np.nan)
    with pytest.raises(ValueError, match="NaN"):
        writer.write(bad)
    writer.close()
    assert len(read_layout(tmp_path / "seq")) == 1


def test_detection_layout_versus_tum(tmp_path, teddy_path):
    write_layout(tmp_path / "plain", make_frames(2, ground_truth=False), K)
    write_layout(tmp_path / "gt", make_frames(2), K)
    assert is_layout(tmp_path / "plain") and is_layout(tmp_path / "gt")
    assert detect_kind(tmp_path / "gt") == "layout"
    assert isinstance(open_sequence(tmp_path / "plain"), LayoutSequence)
    # The teddy folder has intrinsics.txt too, but 100 Hz ground truth: TUM, not a layout.
    assert not is_layout(teddy_path)


def test_layout_converts_a_tum_sequence(tmp_path, teddy_path):
    tum = open_sequence(teddy_path)
    frames = tum[:3]
    write_layout(tmp_path / "teddy3", frames, tum.intrinsics, depth_scale=tum.depth_scale)
    seq = read_layout(tmp_path / "teddy3")
    assert len(seq) == 3
    for a, b in zip(frames, seq):
        assert np.array_equal(a.depth, b.depth)  # 5000 -> 5000: bit-exact
        assert np.array_equal(a.rgb, b.rgb)
        assert np.abs(a.T_WC - b.T_WC).max() < 1e-12
