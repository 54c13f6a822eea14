"""``pdcmap synth``: writes a readable sequence; bad arguments are clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.cli import main


def test_synth_writes_a_sequence(tmp_path, capsys):
    from pdcmap.data.layout import read_layout

    out = tmp_path / "kitchen"
    rc = main(["synth", "--scene", "kitchen", "--seed", "4", "--frames", "3", "--size", "64x48", "--out", str(out),
               "--mode", "robot", "--no-progress"])
    assert rc == 0
    assert "wrote 3 frames" in capsys.readouterr().out
    seq = read_layout(out)
    assert len(seq) == 3 and seq.intrinsics.shape == (48, 64)
    f = seq[2]
    assert f.depth_gt is not None and f.hole_cause is not None and f.normals_gt is not None
    assert seq.meta["trajectory"]["mode"] == "robot"
    assert 0.4 <= f.T_WC[2, 3] <= 0.6
    assert (out / "scene.ply").is_file()
    assert np.array_equal(f.depth > 0, f.hole_cause == 0)


def test_synth_refuses_to_overwrite_without_the_flag(tmp_path, capsys):
    out = tmp_path / "seq"
    args = ["synth", "--scene", "bedroom", "--frames", "1", "--size", "32x24", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    assert main(args) == 2
    assert "already holds" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0


def test_synth_reads_a_yaml_config(tmp_path):
    from pdcmap.data.layout import read_layout

    cfg = tmp_path / "synth.yaml"
    cfg.write_text("degradation:\n  max_range: 3.0\ntrajectory:\n  mode: handheld\n")
    out = tmp_path / "seq"
    assert main(["synth", "--scene", "hall", "--frames", "2", "--size", "40x30", "--out", str(out),
                 "--config", str(cfg), "--no-progress"]) == 0
    f = read_layout(out)[1]
    assert f.depth.max() <= 3.0 + 0.05 and f.T_WC[2, 3] > 1.1
    bad = tmp_path / "bad.yaml"
    bad.write_text("degradation:\n  max_rnage: 3.0\n")
    assert main(["synth", "--scene", "hall", "--frames", "1", "--size", "40x30", "--out", str(tmp_path / "x"),
                 "--config", str(bad), "--no-progress"]) == 2


@pytest.mark.parametrize("args", [["--size", "64by48"], ["--size", "4x4"], ["--scene", "castle"]])
def test_synth_rejects_bad_arguments(tmp_path, args):
    base = {"--scene": "kitchen", "--size": "64x48"}
    base.update(dict(zip(args[::2], args[1::2])))
    argv = ["synth", "--out", str(tmp_path / "o"), "--frames", "1"] + [x for kv in base.items() for x in kv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_synth_rejects_zero_frames(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:  # refused by the parser
        main(["synth", "--scene", "kitchen", "--frames", "0", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "argument --frames: must be at least 1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_synth_writes_a_heldout_sequence(tmp_path, capsys):
    from pdcmap.data.layout import read_layout

    out = tmp_path / "gallery"
    rc = main(["synth", "--style", "heldout", "--scene", "gallery", "--seed", "2", "--frames", "2", "--size", "48x36",
               "--mode", "rover", "--out", str(out), "--no-progress"])
    assert rc == 0
    assert "wrote 2 frames of gallery (heldout style)" in capsys.readouterr().out
    seq = read_layout(out)
    assert seq.meta["style"] == "heldout" and seq.meta["trajectory"]["mode"] == "rover"
    f = seq[1]
    assert f.depth_gt is not None and f.hole_cause is not None and f.normals_gt is not None
    assert f.boundary_gt is not None and f.material is not None
    assert 0.25 <= f.T_WC[2, 3] <= 0.6
    assert (out / "scene.ply").is_file()


@pytest.mark.parametrize("args,message", [
    (["--scene", "atrium"], "not a family of the training style"),
    (["--style", "heldout", "--scene", "office"], "not a family of the heldout style"),
    (["--style", "heldout", "--scene", "loft", "--mode", "handheld"], "not a camera mode of the heldout style"),
    (["--scene", "office", "--mode", "orbit"], "not a camera mode of the training style"),
])
def test_synth_scene_and_mode_choices_depend_on_the_style(tmp_path, capsys, args, message):
    argv = ["synth", "--out", str(tmp_path / "o"), "--frames", "1", "--size", "32x24", "--no-progress"] + args
    assert main(argv) == 2
    assert message in capsys.readouterr().err
