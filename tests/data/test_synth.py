"""The synthetic generator end to end: frames with ground truth, determinism, layout, far walls."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.config import from_dict
from pdcmap.data.frame import HOLE_NONE
from pdcmap.data.render import RenderConfig, Renderer
from pdcmap.data.scenes import SCENE_FAMILIES
from pdcmap.data.synth import (
    SynthConfig,
    _prepare,
    default_intrinsics,
    generate_sequence,
    write_synthetic_sequence,
)

SMALL = dict(width=64, height=48)


def test_default_camera_is_kinect_like():
    k = default_intrinsics()
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (525.0, 525.0, 319.5, 239.5, 640, 480)
    s = default_intrinsics(320, 240)
    assert (s.fx, s.cx, s.cy) == (262.5, 159.5, 119.5)


@pytest.mark.parametrize("family", SCENE_FAMILIES)
def test_every_family_generates_frames_with_ground_truth(family):
    scene, frames = generate_sequence(family, 2, 3, SynthConfig(**SMALL))
    frames = list(frames)
    assert len(frames) == 3 and len(scene.faces) > 0
    for k, f in enumerate(frames):
        assert f.index == k and np.isclose(f.timestamp, k / 30.0)
        assert f.rgb.shape == (48, 64, 3) and f.rgb.dtype == np.uint8
        assert f.depth.dtype == np.float32 and f.depth_gt.dtype == np.float32
        assert f.normals_gt.shape == (48, 64, 3) and f.boundary_gt.dtype == np.uint8
        assert f.material.dtype == np.int32 and f.hole_cause.dtype == np.uint8
        assert (f.depth_gt > 0).all()  # rooms are closed
        assert np.allclose(np.linalg.norm(f.normals_gt, axis=-1), 1.0, atol=1e-4)
        valid = f.depth > 0
        assert np.array_equal(valid, f.hole_cause == HOLE_NONE)
        assert np.all((f.depth[valid] >= 0.8) & (f.depth[valid] <= 6.0))
        # Raw depth is ground truth plus centimetre noise (except through glass).
        transparent = scene.material_flags()[f.material, 2]
        ok = valid & ~transparent
        if ok.sum() > 20:
            assert np.median(np.abs(f.depth[ok] - f.depth_gt[ok])) < 0.02
        assert np.allclose(f.T_WC[:3, :3] @ f.T_WC[:3, :3].T, np.eye(3))


def test_generation_is_deterministic_and_frames_are_random_access():
    cfg = SynthConfig(**SMALL)
    a = list(generate_sequence("bedroom", 5, 4, cfg)[1])
    b = list(generate_sequence("bedroom", 5, 4, cfg)[1])
    for fa, fb in zip(a, b):
        for name in ("rgb", "depth", "depth_gt", "normals_gt", "boundary_gt", "material", "hole_cause", "T_WC"):
            assert np.array_equal(getattr(fa, name), getattr(fb, name)), name
    c = list(generate_sequence("bedroom", 6, 4, cfg)[1])
    assert not np.array_equal(a[0].depth_gt, c[0].depth_gt)
    # Sensor noise differs frame to frame even for a static view.
    assert not np.array_equal(a[0].hole_cause, a[1].hole_cause) or not np.array_equal(a[0].depth, a[1].depth)


def test_degradation_settings_leave_scene_and_trajectory_unchanged():
    a = list(generate_sequence("kitchen", 1, 2, SynthConfig(**SMALL))[1])
    cfg = SynthConfig(**SMALL)
    cfg.degradation.specular_dropout = 0.0
    b = list(generate_sequence("kitchen", 1, 2, cfg)[1])
    assert np.array_equal(a[1].T_WC, b[1].T_WC) and np.array_equal(a[1].depth_gt, b[1].depth_gt)


def test_written_sequence_reads_back(tmp_path):
    import trimesh

    from pdcmap.data.layout import read_layout

    cfg = SynthConfig(**SMALL)
    out = write_synthetic_sequence(tmp_path / "seq", "office", 3, 3, cfg, progress=False)
    scene, frames = generate_sequence("office", 3, 3, cfg)
    frames = list(frames)
    seq = read_layout(out)
    assert len(seq) == 3 and seq.intrinsics.width == 64
    for f, g in zip(frames, seq):
        np.testing.assert_allclose(g.depth, f.depth, atol=0.26e-3)  # depth scale 2000
        np.testing.assert_allclose(g.depth_gt, f.depth_gt, atol=0.26e-3)
        assert np.array_equal(g.rgb, f.rgb)
        assert np.array_equal(g.boundary_gt, f.boundary_gt) and np.array_equal(g.hole_cause, f.hole_cause)
        assert np.array_equal(g.material, f.material)
        np.testing.assert_allclose(g.normals_gt, f.normals_gt, atol=1e-4)
        np.testing.assert_allclose(g.T_WC, f.T_WC, atol=1e-9)
    mesh = trimesh.load(out / "scene.ply", process=False)
    assert len(mesh.faces) == len(scene.faces)
    meta = seq.meta
    assert meta["family"] == "office" and meta["seed"] == 3 and meta["frames"] == 3
    assert meta["config"]["depth_scale"] == 2000.0
    with pytest.raises(Exception, match="already holds"):
        write_synthetic_sequence(tmp_path / "seq", "office", 3, 3, cfg, progress=False)
    write_synthetic_sequence(tmp_path / "seq", "office", 3, 2, cfg, progress=False, overwrite=True)
    assert len(read_layout(out)) == 2


@pytest.mark.parametrize("family,min_share", [("hall", 0.5), ("apartment", 0.15)])
def test_far_walls_lie_beyond_the_sensor_range_in_many_frames(family, min_share):
    """The free-space gain needs surfaces beyond 6 m: count frames with >= 3 % such pixels."""
    cfg = SynthConfig(width=40, height=30)
    shares = []
    for seed in range(3):
        scene, traj = _prepare(family, seed, 450, cfg)
        renderer = Renderer(scene, RenderConfig(shadows=False))  # depth only: no shadow maps
        far = [(renderer.render(T, cfg.intrinsics).depth > 6.0).mean() for T in traj.poses[::30]]
        shares.append(np.mean(np.array(far) >= 0.03))
    assert np.mean(shares) >= min_share, shares


def test_config_loads_from_nested_dicts():
    cfg = from_dict(SynthConfig, {"width": 80, "height": 60, "degradation": {"max_range": 5.0},
                                  "trajectory": {"mode": "robot"}})
    assert cfg.degradation.max_range == 5.0 and cfg.trajectory.mode == "robot"
    assert cfg.intrinsics.width == 80
    with pytest.raises(ValueError):
        SynthConfig(width=2, height=2)
    with pytest.raises(ValueError, match="unknown scene family"):
        generate_sequence("garage", 0, 2)
    with pytest.raises(ValueError, match="n_frames"):
        generate_sequence("hall", 0, 0)


def test_the_default_style_writes_what_it_always_wrote(tmp_path):
    """Styles must not change the training generator: same seed streams, same files, no
    ``style`` key in its meta.yaml (checked against a direct call of its parts)."""
    from pdcmap.data.scenes import make_scene
    from pdcmap.data.synth import TrainingStyle
    from pdcmap.data.trajectory import plan_trajectory

    cfg = SynthConfig(**SMALL)
    dirs = [write_synthetic_sequence(tmp_path / name, "living_room", 2, 2, cfg, progress=False, style=style)
            for name, style in (("none", None), ("name", "training"), ("object", TrainingStyle()))]
    files = sorted(p.relative_to(dirs[0]) for p in dirs[0].rglob("*") if p.is_file())
    assert len(files) > 10
    for other in dirs[1:]:
        assert sorted(p.relative_to(other) for p in other.rglob("*") if p.is_file()) == files
        for rel in files:
            assert (dirs[0] / rel).read_bytes() == (other / rel).read_bytes(), rel
    from pdcmap.data.layout import read_layout

    meta = read_layout(dirs[0]).meta
    assert "style" not in meta and set(meta["config"]) == {"width", "height", "fps", "start_time", "depth_scale",
                                                           "degradation", "scene", "trajectory", "render"}
    # The seed streams are those of the generator before styles: [seed, family index, stream].
    scene, traj = _prepare("living_room", 2, 5, cfg)
    rng = np.random.default_rng(np.random.SeedSequence([2, SCENE_FAMILIES.index("living_room"), 1]))
    direct = plan_trajectory(make_scene("living_room", 2, cfg.scene), 5, cfg.fps, rng, cfg.trajectory)
    assert np.array_equal(traj.poses, direct.poses)


def test_a_heldout_sequence_is_written_with_its_style_named(tmp_path):
    from pdcmap.data.layout import read_layout

    cfg = SynthConfig(**SMALL)
    out = write_synthetic_sequence(tmp_path / "seq", "corridor", 3, 3, cfg, progress=False, style="heldout")
    scene, frames = generate_sequence("corridor", 3, 3, cfg, style="heldout")
    seq = read_layout(out)
    assert len(seq) == 3
    for f, g in zip(frames, seq):
        np.testing.assert_allclose(g.depth_gt, f.depth_gt, atol=0.26e-3)
        assert np.array_equal(g.rgb, f.rgb) and np.array_equal(g.hole_cause, f.hole_cause)
        assert np.array_equal(g.material, f.material) and np.array_equal(g.boundary_gt, f.boundary_gt)
    meta = seq.meta
    assert meta["style"] == "heldout" and meta["family"] == "corridor" and meta["seed"] == 3
    assert "scene" not in meta["config"] and "trajectory" not in meta["config"]
    assert meta["config"]["heldout"]["trajectory"]["clearance"] == 0.35
    assert meta["scene"]["style"] == "heldout" and len(meta["scene"]["bounds"]) == 2
    assert meta["trajectory"]["mode"] in ("rover", "orbit", "scan")
    assert (out / "scene.ply").is_file()
