"""Bad input gets a clear DataError (or DataWarning) naming the file and the problem."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest
from _readers_helpers import write_tum_folder

from pdcmap.data.imageio import DataWarning, read_depth_png, read_rgb
from pdcmap.data.frame import Frame, Intrinsics
from pdcmap.data.layout import LayoutWriter, read_layout
from pdcmap.data.open import open_sequence
from pdcmap.data.tum import read_tum
from pdcmap.errors import DataError


@pytest.fixture
def tum(tmp_path):
    return write_tum_folder(tmp_path / "seq", n=3)


def first(root, sub):
    return sorted((root / sub).glob("*.png"))[0]


def test_missing_file_listed_in_rgb_txt(tum):
    victim = first(tum["root"], "rgb")
    victim.unlink()
    with pytest.raises(DataError) as err:
        read_tum(tum["root"])
    msg = str(err.value)
    assert victim.name in msg and "rgb.txt" in msg and "does not exist" in msg
    assert "line 3" in msg  # two header comments, then the first entry


def test_corrupt_png(tum):
    victim = first(tum["root"], "depth")
    data = bytearray(victim.read_bytes())
    data[60:400] = bytes(340)  # clobber the compressed pixel data, keep the structure
    victim.write_bytes(bytes(data))
    seq = read_tum(tum["root"])
    with pytest.raises(DataError) as err:
        seq[0]
    assert victim.name in str(err.value) and "corrupt" in str(err.value)


def test_truncated_png(tum):
    victim = first(tum["root"], "rgb")
    victim.write_bytes(victim.read_bytes()[:500])
    with pytest.raises(DataError) as err:
        read_tum(tum["root"])[0]
    assert victim.name in str(err.value) and "truncated" in str(err.value)


def test_not_an_image_and_empty_file(tmp_path):
    (tmp_path / "a.png").write_text("hello, I am text")
    with pytest.raises(DataError, match="not a PNG or JPEG"):
        read_rgb(tmp_path / "a.png")
    (tmp_path / "b.png").write_bytes(b"")
    with pytest.raises(DataError, match="empty"):
        read_rgb(tmp_path / "b.png")


def test_image_size_mismatch_between_rgb_and_depth(tum):
    victim = first(tum["root"], "rgb")
    cv2.imwrite(str(victim), np.zeros((24, 32, 3), np.uint8))
    with pytest.raises(DataError) as err:
        read_tum(tum["root"])[0]
    msg = str(err.value)
    assert victim.name in msg and "32x24" in msg and "64x48" in msg


def test_depth_size_differs_from_intrinsics(tum):
    victim = first(tum["root"], "depth")
    cv2.imwrite(str(victim), np.ones((24, 32), np.uint16))
    with pytest.raises(DataError, match="depth image is 32x24 pixels but the camera is 64x48"):
        read_tum(tum["root"])[0]


@pytest.mark.parametrize("quat, problem", [("0 0 0 0.5", "not a unit quaternion"),
                                           ("0 nan 0 1", "NaN")])
def test_bad_quaternion_in_groundtruth(tum, quat, problem):
    gt = tum["root"] / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    fields = lines[5].split()
    lines[5] = " ".join(fields[:4]) + " " + quat
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as err:
        read_tum(tum["root"])
    msg = str(err.value)
    assert "groundtruth.txt" in msg and "line 6" in msg and problem in msg


def test_depth_frame_without_pose_is_skipped_with_warning(tum):
    gt = tum["root"] / "groundtruth.txt"
    last_depth_t = tum["depth_t"][-1]
    kept = [ln for ln in gt.read_text().splitlines()
            if ln.startswith("#") or float(ln.split()[0]) < last_depth_t - 0.05]
    gt.write_text("\n".join(kept) + "\n")
    with pytest.warns(DataWarning, match="1 depth frame.*no pose within 0.02 s") as rec:
        seq = read_tum(tum["root"])
    assert str(tum["root"]) in str(rec[0].message)
    assert seq.skipped_no_pose == 1
    assert len(seq) == 2
    assert seq.timestamps[-1] == pytest.approx(tum["depth_t"][1])


def test_8bit_depth_png(tum):
    victim = first(tum["root"], "depth")
    cv2.imwrite(str(victim), np.full((48, 64), 100, np.uint8))
    with pytest.raises(DataError) as err:
        read_tum(tum["root"])[0]
    assert victim.name in str(err.value) and "8-bit" in str(err.value)
    with pytest.raises(DataError, match="8-bit"):
        read_depth_png(victim, 5000)


@pytest.mark.parametrize("scale, hint", [(100.0, "too far"), (1e6, "too close")])
def test_implausible_depth_scale_warns(tum, scale, hint):
    # The images hold metres * 5000 (median ~2 m); another scale gives 100 m or 0.01 m.
    seq = read_tum(tum["root"], depth_scale=scale)
    with pytest.warns(DataWarning, match="depth scale") as rec:
        seq[0]
    msg = str(rec[0].message)
    assert hint in msg and first(tum["root"], "depth").name in msg
    # Only the first frame read is checked: reading on stays quiet.
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        seq[1]


def test_plausible_depth_scale_is_quiet(tum):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        read_tum(tum["root"])[0]


def test_malformed_index_and_intrinsics(tum):
    (tum["root"] / "depth.txt").write_text("# x\n1000.0\n")
    with pytest.raises(DataError, match=r"depth.txt: line 2: expected 'timestamp filename'"):
        read_tum(tum["root"])
    (tum["root"] / "intrinsics.txt").write_text("55 55 31.5\n")
    with pytest.raises(DataError, match="intrinsics.txt: expected 7 values"):
        read_tum(tum["root"])


def test_missing_folder_and_unknown_layout(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        open_sequence(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="not a recognised sequence"):
        open_sequence(tmp_path / "empty")


def test_layout_with_an_8bit_normals_image(tmp_path):
    K = Intrinsics(55.0, 55.0, 31.5, 23.5, 64, 48)
    frame = Frame(rgb=np.zeros((48, 64, 3), np.uint8), depth=np.ones((48, 64), np.float32), T_WC=np.eye(4),
                  timestamp=1.0, intrinsics=K, normals_gt=np.dstack([np.zeros((48, 64, 2)), np.ones((48, 64))]))
    with LayoutWriter(tmp_path / "seq", K) as w:
        w.write(frame)
    victim = next((tmp_path / "seq" / "normals_gt").glob("*.png"))
    cv2.imwrite(str(victim), np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(DataError) as err:
        read_layout(tmp_path / "seq")[0]
    assert victim.name in str(err.value) and "8-bit" in str(err.value)


def _saturate(path, rows):
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    raw[:rows] = 65535
    cv2.imwrite(str(path), raw)
    return raw.size


def test_saturated_depth_is_no_measurement_and_warned_once(tum):
    # 65535 is the uint16 maximum a sensor writes when saturated, not a wall at 13.1 m.
    root = tum["root"]
    paths = sorted((root / "depth").glob("*.png"))
    n = _saturate(paths[1], 12)  # 12 of 48 rows: 25 %
    _saturate(paths[2], 24)
    seq = read_tum(root)
    with pytest.warns(DataWarning, match=r"25\.0 % of the depth pixels hold 65535") as caught:
        frames = [seq[i] for i in range(len(seq))]
    assert sum("65535" in str(w.message) for w in caught) == 1  # once per sequence
    assert str(paths[1]) in str(caught[0].message)
    assert np.all(frames[1].depth[:12] == 0) and np.all(frames[1].depth[12:] > 0)
    assert not frames[1].valid_mask()[:12].any()
    assert np.all(frames[2].depth[:24] == 0) and n == 48 * 64
    # The stand-alone reader treats it the same way.
    with pytest.warns(DataWarning, match="65535"):
        assert read_depth_png(paths[2], 5000.0).max() < 65535 / 5000.0


def test_depth_writer_never_writes_the_saturation_value():
    from pdcmap.data.imageio import decode_depth, encode_depth

    raw = encode_depth(np.array([[13.1069, 13.107, 65535 / 5000.0, 1.0]]), 5000.0)
    assert raw.max() < 65535 and raw[0, 3] == 5000
    assert decode_depth(np.array([[65535, 5000]], np.uint16), 5000.0).tolist() == [[0.0, 1.0]]
