"""Mapping a sequence with a strategy: outputs, resume, bad input."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest

from pdcmap.completion.sources import BaselineCompletion, CompletedFolder
from pdcmap.data.frame import Frame, InMemorySequence
from pdcmap.errors import ConfigError, DataError
from pdcmap.evaluation.runner import (
    GROUND_TRUTH,
    SequenceMapper,
    map_sequence,
)

from pdcmap.mapping import OccupancyMap

from _eval_scene import OracleCompletion, map_config, room_sequence


@pytest.fixture(scope="module")
def room():
    return room_sequence(8)


def assert_same_map(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        if isinstance(sa[key], np.ndarray):
            np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)
        else:
            assert sa[key] == sb[key], key


def read_csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_map_sequence_writes_map_and_per_frame_csv(tmp_path, room):
    cfg = map_config()
    result = map_sequence(room, "R", cfg, tmp_path, save_every=3, progress=False)
    m = result.maps["R"]
    assert m.frames_integrated == len(room)
    assert (tmp_path / "map.pdcmap").is_file()
    rows = read_csv(tmp_path / "frames.csv")
    assert [int(r["frame"]) for r in rows] == list(range(len(room)))
    free = np.array([float(r["free_m3"]) for r in rows])
    assert free[-1] == pytest.approx(m.free_volume(0.0004))
    # One observation gives l_min = -5.0 > -7.8: free (p < 0.04 %) needs two.
    assert free[0] == 0 and free[-1] > free[2] > 0  # turning around discovers more
    assert float(rows[-1]["occupied_m3"]) == pytest.approx(m.occupied_volume())
    assert_same_map(OccupancyMap.load(tmp_path / "map.pdcmap"), m)


class Interrupt(Exception):
    pass


@pytest.mark.parametrize("strategy", ["R", "RC"])
def test_resume_gives_the_same_map_as_an_uninterrupted_run(tmp_path, room, strategy):
    cfg = map_config()
    completion = OracleCompletion(sigma=0.05, noise=0.02)
    full = map_sequence(room, strategy, cfg, tmp_path / "full", completion=completion, save_every=3,
                        progress=False)

    def kill_at_5(i, frame, maps, extra):
        if i == 4:  # frames 0..4 integrated, last checkpoint after frame 2
            raise Interrupt

    with pytest.raises(Interrupt):
        map_sequence(room, strategy, cfg, tmp_path / "cut", completion=completion, save_every=3,
                     progress=False, on_step=kill_at_5)
    assert not (tmp_path / "cut" / "map.pdcmap").exists()
    # Only the newest checkpoint's files are kept (saved after frames 3 of 8).
    assert [p.name for p in (tmp_path / "cut" / "checkpoint").glob("*.pdcmap")] == ["map0_000003.pdcmap"]
    resumed = map_sequence(room, strategy, cfg, tmp_path / "cut", completion=completion, save_every=3,
                           resume=True, progress=False)
    assert resumed.resumed_from == 3
    assert_same_map(resumed.maps[strategy], full.maps[strategy])
    assert_same_map(OccupancyMap.load(tmp_path / "cut" / "map.pdcmap"), full.maps[strategy])
    a, b = read_csv(tmp_path / "full" / "frames.csv"), read_csv(tmp_path / "cut" / "frames.csv")
    assert [(r["frame"], r["free_m3"], r["occupied_m3"]) for r in a] == \
        [(r["frame"], r["free_m3"], r["occupied_m3"]) for r in b]
    # A finished run deletes its checkpoint (map.pdcmap holds the result).
    assert not (tmp_path / "cut" / "checkpoint").exists()


def test_resume_without_checkpoint_starts_over_and_other_settings_are_refused(tmp_path, room):
    cfg = map_config()
    r = map_sequence(room, "R", cfg, tmp_path, resume=True, progress=False, keep_checkpoint=True)
    assert r.resumed_from == 0 and r.maps["R"].frames_integrated == len(room)
    with pytest.raises(ConfigError, match="other settings"):
        map_sequence(room, "RC-maxdepth", cfg, tmp_path, resume=True, progress=False)


def test_strategies_needing_completion_refuse_to_run_without(tmp_path, room):
    cfg = map_config()
    for s in ("C", "RC", "RC-quadratic"):
        with pytest.raises(ConfigError, match="need a completion"):
            SequenceMapper(room, [s], cfg, tmp_path)
    with pytest.raises(ConfigError, match="unknown fusion strategy"):
        SequenceMapper(room, ["RCC"], cfg, tmp_path)


def test_completion_is_shared_between_tracks(tmp_path, room):
    cfg = map_config()
    completion = OracleCompletion()
    SequenceMapper(room, ["C", "RC", "RC-quadratic", "R"], cfg, tmp_path, completion=completion,
                   volume_every=0, progress=False).run()
    assert completion.calls == len(room)


def test_maps_integrated_on_several_threads_equal_one_thread(tmp_path, room):
    cfg = map_config()
    tracks = [GROUND_TRUTH, "R", "C", "RC-maxdepth", "RC"]
    runs = {}
    for threads in (1, 3):
        completion = OracleCompletion(sigma=0.05, noise=0.02)
        runs[threads] = SequenceMapper(room, tracks, cfg, tmp_path / str(threads), completion=completion,
                                       volume_every=1, progress=False, threads=threads).run()
        assert completion.calls == len(room)  # still one completion per frame
    for name in tracks:
        assert_same_map(runs[3].maps[name], runs[1].maps[name])
    key = lambda r: (r.frame, r.track, r.free_m3, r.occupied_m3)  # noqa: E731
    assert [key(r) for r in runs[3].records] == [key(r) for r in runs[1].records]


def test_thread_count_is_checked_and_a_failing_map_stops_the_run(tmp_path, room):
    cfg = map_config()
    for bad in (0, 1.5, -2):
        with pytest.raises(ConfigError, match="threads"):
            SequenceMapper(room, ["R"], cfg, tmp_path, threads=bad)
    mapper = SequenceMapper(room, [GROUND_TRUTH, "R"], cfg, tmp_path, progress=False, threads=2)
    assert mapper.threads == 2
    assert SequenceMapper(room, ["R"], cfg, tmp_path, threads=4).threads == 1  # one track, one map

    class Broken(OccupancyMap):
        def integrate(self, *args, **kwargs):
            raise RuntimeError("broken map")

    mapper = SequenceMapper(room, [GROUND_TRUTH, "R"], cfg, tmp_path / "b", progress=False, threads=2,
                            map_factory=lambda: Broken(cfg))
    with pytest.raises(RuntimeError, match="broken map"):
        mapper.run()


def _with_pose(seq, index, T):
    frames = [seq[i] for i in range(len(seq))]
    frames[index] = replace(frames[index], T_WC=T)
    return InMemorySequence(frames, name="bad")


@pytest.mark.parametrize("bad", [None, np.full((4, 4), np.nan), np.diag([2.0, 1, 1, 1])])
def test_missing_or_invalid_pose_is_a_data_error(tmp_path, room, bad):
    cfg = map_config()
    seq = _with_pose(room, 2, bad)
    with pytest.raises(DataError, match="frame 2"):
        map_sequence(seq, "R", cfg, tmp_path, progress=False)


def test_reference_track_needs_ground_truth(tmp_path, room):
    cfg = map_config()
    frames = [replace(room[i], depth_gt=None) for i in range(3)]
    with pytest.raises(DataError, match="ground-truth depth"):
        SequenceMapper(InMemorySequence(frames), [GROUND_TRUTH], cfg, tmp_path, progress=False).run()


# ----------------------------------------------------------------- completion folders


def _complete(seq, out):
    from pdcmap.completion.completed_io import complete_sequence
    from pdcmap.completion.methods import load_method

    complete_sequence(seq, load_method("ipbasic"), out, info={"method": "ipbasic"}, copy_source=False,
                      progress=False)
    return out


def test_completion_folder_roundtrip_matches_baseline(tmp_path, room):
    folder = CompletedFolder(_complete(room, tmp_path / "comp"))
    folder.check(room)
    live = BaselineCompletion("ipbasic")
    d1, s1 = folder.complete(3, room[3])
    d2, s2 = live.complete(3, room[3])
    valid = d2 > 0
    np.testing.assert_allclose(d1[valid], d2[valid], atol=1.5 / 2000)  # PNG quantisation
    assert np.all(np.isfinite(s1[d1 > 0]))


def test_completion_folder_with_fewer_frames_is_a_data_error(tmp_path, room):
    short = InMemorySequence([room[i] for i in range(5)])
    folder = CompletedFolder(_complete(short, tmp_path / "comp"))
    cfg = map_config()
    with pytest.raises(DataError, match="5 completed frames but the sequence has 8"):
        map_sequence(room, "RC", cfg, tmp_path / "out", completion=folder, progress=False)


def test_completion_folder_of_another_resolution_is_a_data_error(tmp_path, room):
    import cv2

    small = []
    for i in range(len(room)):
        f = room[i]
        intr = f.intrinsics.scaled(20, 15)
        small.append(Frame(rgb=cv2.resize(f.rgb, (20, 15), interpolation=cv2.INTER_AREA),
                           depth=cv2.resize(f.depth, (20, 15), interpolation=cv2.INTER_NEAREST),
                           T_WC=f.T_WC, timestamp=f.timestamp, intrinsics=intr))
    folder = CompletedFolder(_complete(InMemorySequence(small), tmp_path / "comp"))
    cfg = map_config()
    with pytest.raises(DataError, match="20x15.*40x30"):
        map_sequence(room, "C", cfg, tmp_path / "out", completion=folder, progress=False)


def _interrupted_map(seq, out, strategy="R", **kwargs):
    def kill_at_5(i, frame, maps, extra):
        if i == 4:  # frames 0..4 integrated, last checkpoint after frame 2
            raise Interrupt

    with pytest.raises(Interrupt):
        map_sequence(seq, strategy, map_config(), out, save_every=3, progress=False, on_step=kill_at_5, **kwargs)


def test_resume_refuses_a_sequence_changed_since_the_checkpoint(tmp_path, room):
    _interrupted_map(room, tmp_path)
    regenerated = room_sequence(8, seed=1)  # same poses and timestamps, other depth
    with pytest.raises(DataError, match="frame 0 .*changed.* without --resume") as info:
        map_sequence(regenerated, "R", map_config(), tmp_path, save_every=3, resume=True, progress=False)
    assert "room" in str(info.value)
    # One pose moved in the integrated part is caught as well ...
    T = room[1].T_WC.copy()
    T[0, 3] += 0.5
    moved = _with_pose(room, 1, T)
    moved.name = "room"
    with pytest.raises(DataError, match="frame 1 "):
        map_sequence(moved, "R", map_config(), tmp_path, save_every=3, resume=True, progress=False)
    # ... while a change after the checkpoint is simply mapped, and the same frames resume.
    later = _with_pose(room, 6, T)
    later.name = "room"
    assert map_sequence(later, "R", map_config(), tmp_path, save_every=3, resume=True,
                        progress=False).resumed_from == 3


def test_resume_with_completion_covers_the_colour(tmp_path, room):
    completion = OracleCompletion()
    _interrupted_map(room, tmp_path, "RC", completion=completion)
    frames = [room[i] for i in range(len(room))]
    frames[2] = replace(frames[2], rgb=255 - frames[2].rgb)
    with pytest.raises(DataError, match="frame 2 "):
        map_sequence(InMemorySequence(frames, name="room"), "RC", map_config(), tmp_path, completion=completion,
                     save_every=3, resume=True, progress=False)


def test_frames_outside_the_map_are_warned_about(tmp_path, room):
    from pdcmap.data.imageio import DataWarning

    # An outlier pose: the camera 1e6 m away, every point of the frame outside the cube.
    T = room[3].T_WC.copy()
    T[0, 3] += 1e6
    seq = _with_pose(room, 3, T)
    with pytest.warns(DataWarning) as caught:
        result = map_sequence(seq, "R", map_config(), tmp_path / "a", progress=False)
    messages = [str(w.message) for w in caught]
    assert sum("frame 3 " in m and "outside the map" in m for m in messages) == 1  # once, not per track
    assert any("1 of 8 frames" in m and "outside the map" in m for m in messages)  # the summary
    assert result.frames_outside == [3]
    # A cube placed far from the cameras: warned before mapping, and every frame counted.
    far = replace(map_config(), origin=(1000.0, 1000.0, 1000.0))
    with pytest.warns(DataWarning) as caught:
        result = map_sequence(room, "R", far, tmp_path / "b", progress=False)
    messages = [str(w.message) for w in caught]
    assert any("8 of 8 camera positions" in m for m in messages)
    assert any("8 of 8 frames" in m for m in messages)
    assert result.frames_outside == list(range(8))
    assert result.maps["R"].free_volume(0.0004) == 0


def test_frames_inside_the_map_give_no_warning(tmp_path, room):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = map_sequence(room, "R", map_config(), tmp_path, progress=False)
    assert result.frames_outside == []


def test_frames_without_raw_depth_invent_no_free_space(tmp_path, room):
    from pdcmap.data.imageio import DataWarning

    # Two frames with no valid raw depth (a covered lens), one with 2 % valid pixels.
    frames = [room[i] for i in range(len(room))]
    for k in (2, 5):
        frames[k] = replace(frames[k], depth=np.zeros_like(frames[k].depth))
    sparse = np.zeros_like(frames[6].depth)
    sparse[:, :1] = frames[6].depth[:, :1]  # one column of 40: 2.5 %
    frames[6] = replace(frames[6], depth=sparse)
    seq = InMemorySequence(frames, name="room")
    completion = OracleCompletion()
    with pytest.warns(DataWarning) as caught:
        result = map_sequence(seq, "RC", map_config(), tmp_path / "rc", completion=completion, progress=False)
    messages = [str(w.message) for w in caught]
    assert sum("frame 2 " in m and "no valid raw depth" in m for m in messages) == 1
    assert any("frame 6 " in m and "2.5 % of its pixels" in m for m in messages)
    assert any("3 of 8 frames" in m for m in messages)
    assert result.frames_sparse_depth == [2, 5, 6]
    assert completion.calls == 6  # not asked for the frames without depth
    # The frames without depth add nothing: the map equals one built without them.
    kept = InMemorySequence([frames[i] for i in range(8) if i not in (2, 5)], name="room")
    with pytest.warns(DataWarning):
        alone = map_sequence(kept, "RC", map_config(), tmp_path / "kept", completion=OracleCompletion(),
                             progress=False)
    assert result.maps["RC"].free_volume(0.0004) == pytest.approx(alone.maps["RC"].free_volume(0.0004))


# ----------------------------------------------------------------- hand-edited checkpoint state
def _killed_run(tmp_path, room):
    """A run killed after frame 4 of 8, its checkpoint (after frame 3) left in ``tmp_path``."""
    def kill_at_5(i, frame, maps, extra):
        if i == 4:
            raise Interrupt

    with pytest.raises(Interrupt):
        map_sequence(room, "R", map_config(), tmp_path, save_every=3, progress=False, on_step=kill_at_5)
    return tmp_path / "checkpoint" / "state.json"


@pytest.mark.parametrize("edit, problem", [
    (lambda s: s.pop("records"), "no 'records'"),
    (lambda s: s.pop("maps"), "no 'maps'"),
    (lambda s: s.update(next_frame="3"), "'next_frame' is '3'"),
    (lambda s: s.update(next_frame=99), "not a frame number from 0 to 8"),
    (lambda s: s.update(maps={"RC": "map0_000003.pdcmap"}), "names no file for 'R'"),
    (lambda s: s.update(records={}), "'records' is not a list"),
    (lambda s: s["records"][1].pop("free_m3"), "record 1 does not have the fields"),
    (lambda s: s["records"][2].update(occupied_m3="lots"), "record 2 has a bad occupied_m3"),
    (lambda s: s["records"][0].update(frame=7), "record 0 is of frame 7"),
    (lambda s: s.update(extra=[]), "'extra' is not an object"),
])
def test_a_hand_edited_state_is_a_data_error(tmp_path, room, edit, problem):
    import json

    path = _killed_run(tmp_path, room)
    state = json.loads(path.read_text())
    edit(state)
    path.write_text(json.dumps(state))
    with pytest.raises(DataError, match="checkpoint state is not one pdcmap wrote") as err:
        map_sequence(room, "R", map_config(), tmp_path, save_every=3, resume=True, progress=False)
    assert problem in str(err.value) and str(path) in str(err.value) and "to start over" in str(err.value)


def test_a_state_that_is_no_object_is_a_data_error(tmp_path, room):
    path = _killed_run(tmp_path, room)
    path.write_text("[1, 2, 3]")
    with pytest.raises(DataError, match="a JSON list, not an object"):
        map_sequence(room, "R", map_config(), tmp_path, save_every=3, resume=True, progress=False)
