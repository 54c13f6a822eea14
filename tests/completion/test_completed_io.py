"""Completion folders: round trip, readable as a layout, resume, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from pdcmap.completion import completed_io as cio
from pdcmap.completion.baselines import get_baseline
from pdcmap.data.layout import read_layout
from pdcmap.errors import DataError


class CountingMethod:
    """IP-Basic that counts the frames it completes."""

    def __init__(self):
        self.inner = get_baseline("ipbasic")
        self.calls = 0

    def complete(self, rgb, depth):
        self.calls += 1
        return self.inner.complete(rgb, depth)


def test_sigma_encoding_round_trip():
    depth = np.array([[1.0, 0.0, 2.0, 20.0]], np.float32)
    sigma = np.array([[0.0124, 0.5, np.inf, 0.1]], np.float32)
    raw = cio.encode_sigma(sigma, depth, 5000.0)
    assert raw.tolist() == [[62, 0, 65535, 500]]
    back = cio.decode_sigma(raw, 5000.0)
    assert back[0, 0] == pytest.approx(0.0124) and np.isinf(back[0, 1])
    assert cio.completion_depth_scale(2000.0) == 2000.0
    assert cio.completion_depth_scale(5000.0) == cio.completion_depth_scale(None) == 5000.0


def test_complete_sequence_round_trip_and_layout(tmp_path, holey_layout):
    source = read_layout(holey_layout)
    out = tmp_path / "done"
    method = get_baseline("telea")
    summary = cio.complete_sequence(source, method, out, info={"method": "telea"}, batch_size=3, progress=False)
    assert summary.n_frames == summary.n_computed == len(source) and summary.n_resumed == 0
    # Index files in TUM format, one line per frame.
    lines = [ln for ln in (out / "depth_completed.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == len(source) and lines[0].split()[1].startswith("depth_completed/")
    assert (out / "sigma.txt").is_file()
    meta = yaml.safe_load((out / "completion.yaml").read_text())
    assert meta["complete"] and meta["depth_scale"] == 2000.0 and meta["method"] == "telea"
    # The folder is again an ordinary readable sequence (a copy of the source) ...
    copy = read_layout(out)
    assert len(copy) == len(source) and copy.has_ground_truth
    np.testing.assert_array_equal(copy[1].depth, source[1].depth)
    # ... and read_completion gives the completed depth and sigma per frame.
    comp = cio.read_completion(out)
    assert len(comp) == len(source) and comp.method == "telea"
    frame = comp[2]
    expected_depth, expected_sigma = method.complete(frame.rgb, frame.depth)
    np.testing.assert_allclose(frame.extras["depth_completed"], expected_depth, atol=0.5 / 2000 + 1e-6)
    np.testing.assert_allclose(frame.extras["sigma"], expected_sigma, atol=0.5 / 2000 + 1e-6)
    assert frame.depth_gt is not None
    comp.check_matches(source)  # no error


def test_resume_skips_written_frames_and_refuses_other_settings(tmp_path, holey_sequence):
    out = tmp_path / "c"
    first = CountingMethod()
    writer = cio.CompletionWriter(out, cio.stamps_of(holey_sequence), holey_sequence.intrinsics,
                                  info={"method": "ipbasic", "source": "holey"})
    for i in range(2):  # an interrupted run: two frames, no close()
        f = holey_sequence[i]
        writer.write(i, *first.inner.complete(f.rgb, f.depth), writer.source_digests(f))
    with pytest.raises(DataError, match="unfinished .2 of 4 frames"):
        cio.read_completion(out)
    method = CountingMethod()
    summary = cio.complete_sequence(holey_sequence, method, out, info={"method": "ipbasic"}, copy_source=False,
                                    progress=False)
    assert (summary.n_resumed, summary.n_computed, method.calls) == (2, 2, 2)
    comp = cio.read_completion(out, source=holey_sequence)
    assert comp[3].extras["depth_completed"].shape == (48, 64)
    # Another method in the same folder is refused without overwrite ...
    with pytest.raises(DataError, match="made differently.*method"):
        cio.complete_sequence(holey_sequence, get_baseline("telea"), out, info={"method": "telea"},
                              copy_source=False, progress=False)
    # ... and replaces everything with it.
    again = CountingMethod()
    cio.complete_sequence(holey_sequence, again, out, info={"method": "ipbasic-2"}, overwrite=True,
                          copy_source=False, progress=False)
    assert again.calls == 4


def test_folder_errors(tmp_path, holey_sequence):
    import conftest

    out = tmp_path / "c"
    cio.complete_sequence(holey_sequence, get_baseline("ipbasic"), out, info={"method": "ipbasic"},
                          copy_source=False, progress=False)
    # A sequence with more frames, or at another resolution, does not match.
    longer = conftest.make_holey_sequence(n_frames=5)
    with pytest.raises(DataError, match="holds 4 completed frames but the sequence"):
        cio.read_completion(out, source=longer)
    from pdcmap.data.frame import Intrinsics

    bigger = conftest.make_holey_sequence(intrinsics=Intrinsics(55.0, 55.0, 39.5, 29.5, 80, 60))
    with pytest.raises(DataError, match="64x48 but the sequence's are 80x60"):
        cio.read_completion(out, source=bigger)
    shifted = conftest.make_holey_sequence()
    for f in shifted._frames:
        f.timestamp += 1.0
    with pytest.raises(DataError, match="belongs to another sequence"):
        cio.read_completion(out, source=shifted)
    # An image replaced by one of another size, a truncated index, a missing folder.
    comp = cio.read_completion(out, source=holey_sequence)
    from pdcmap.data.imageio import write_depth_png

    write_depth_png(comp._depth_paths[1], np.ones((10, 10), np.float32), 5000.0)
    with pytest.raises(DataError, match="10x10 pixels, expected 64x48"):
        comp.load_completion(1)
    index = out / "depth_completed.txt"
    index.write_text("\n".join(index.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(DataError, match="lists 3 frames but the source sequence has 4"):
        cio.read_completion(out)
    with pytest.raises(DataError, match="not a completion folder"):
        cio.read_completion(tmp_path)
    # A folder holding something else is never written into.
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(DataError, match="not empty and is not a completion folder"):
        cio.complete_sequence(holey_sequence, get_baseline("ipbasic"), other, progress=False)
    assert (other / "notes.txt").read_text() == "mine"


def test_rerun_of_a_finished_folder_reads_each_frame_once_and_computes_none(tmp_path, holey_sequence):
    from pdcmap.data.frame import InMemorySequence

    class CountingSequence(InMemorySequence):
        loads = 0

        def load(self, index):
            CountingSequence.loads += 1
            return super().load(index)

    seq = CountingSequence(list(holey_sequence))
    out = tmp_path / "c"
    cio.complete_sequence(seq, get_baseline("ipbasic"), out, info={"method": "ipbasic"}, progress=False)
    assert CountingSequence.loads == 4
    method = CountingMethod()
    summary = cio.complete_sequence(seq, method, out, info={"method": "ipbasic"}, progress=False)
    # Each frame is read once, to check that it is still the frame completed.
    assert (summary.n_resumed, summary.redone, method.calls, CountingSequence.loads) == (4, {}, 0, 8)
    assert len(read_layout(out)) == 4 and cio.read_completion(out).meta["copied_source"]


class KilledAfter(Exception):
    pass


class DyingMethod(CountingMethod):
    """IP-Basic that dies (as a killed run would) when asked for frame ``n + 1``."""

    def __init__(self, n):
        super().__init__()
        self.n = n

    def complete(self, rgb, depth):
        if self.calls == self.n:
            raise KilledAfter
        return super().complete(rgb, depth)


def _interrupted(sequence, out, n, **kwargs):
    with pytest.raises(KilledAfter):
        cio.complete_sequence(sequence, DyingMethod(n), out, info={"method": "ipbasic"}, progress=False, **kwargs)


def test_resume_redoes_frames_whose_source_changed(tmp_path):
    import conftest

    old, new = conftest.make_holey_sequence(seed=0), conftest.make_holey_sequence(seed=1)
    assert not np.array_equal(old[0].depth, new[0].depth)  # same timestamps, other frames
    out = tmp_path / "c"
    _interrupted(old, out, 2, copy_source=False)
    method = CountingMethod()
    summary = cio.complete_sequence(new, method, out, info={"method": "ipbasic"}, copy_source=False,
                                    progress=False)
    assert (summary.n_resumed, summary.n_computed, method.calls) == (0, 4, 4)
    assert summary.redone == {"source changed": 2}
    depth, _ = cio.read_completion(out, source=new).load_completion(0)
    expected, _ = get_baseline("ipbasic").complete(new[0].rgb, new[0].depth)
    np.testing.assert_allclose(depth, expected, atol=0.5 / 5000 + 1e-6)


def test_resume_redoes_a_truncated_output(tmp_path, holey_sequence):
    out = tmp_path / "c"
    _interrupted(holey_sequence, out, 3, copy_source=False)
    damaged = out / "depth_completed" / f"{cio.stamps_of(holey_sequence)[1]}.png"
    damaged.write_bytes(damaged.read_bytes()[:-40])
    method = CountingMethod()
    summary = cio.complete_sequence(holey_sequence, method, out, info={"method": "ipbasic"}, copy_source=False,
                                    progress=False)
    assert (summary.n_resumed, summary.n_computed, method.calls) == (2, 2, 2)
    assert summary.redone == {"output damaged": 1}
    comp = cio.read_completion(out, source=holey_sequence)
    assert np.count_nonzero(comp.load_completion(1)[0]) > 0  # decodes again


def test_finished_copy_follows_a_changed_source(tmp_path):
    import conftest

    old, new = conftest.make_holey_sequence(seed=0), conftest.make_holey_sequence(seed=1)
    out = tmp_path / "c"
    cio.complete_sequence(old, get_baseline("ipbasic"), out, info={"method": "ipbasic"}, progress=False)
    summary = cio.complete_sequence(new, get_baseline("ipbasic"), out, info={"method": "ipbasic"}, progress=False)
    assert summary.n_computed == 4 and summary.redone == {"source changed": 4}
    copy = read_layout(out)
    np.testing.assert_allclose(copy[2].depth, new[2].depth, atol=0.5 / 2000 + 1e-6)
    # Poses alone changed: the completions stay, the copy follows.
    moved = conftest.make_holey_sequence(seed=1)
    for f in moved._frames:
        f.T_WC = f.T_WC.copy()
        f.T_WC[2, 3] += 1.0
    summary = cio.complete_sequence(moved, get_baseline("ipbasic"), out, info={"method": "ipbasic"},
                                    progress=False)
    assert (summary.n_resumed, summary.n_computed) == (4, 0)
    np.testing.assert_allclose(read_layout(out).poses[:, 2, 3], moved.poses[:, 2, 3], atol=1e-6)


def test_reading_a_completion_with_a_changed_source_is_refused(tmp_path):
    import conftest

    old, new = conftest.make_holey_sequence(seed=0), conftest.make_holey_sequence(seed=1)
    out = tmp_path / "c"
    cio.complete_sequence(old, get_baseline("ipbasic"), out, info={"method": "ipbasic"}, copy_source=False,
                          progress=False)
    assert cio.read_completion(out, source=old)[2].extras["depth_completed"].shape == (48, 64)
    comp = cio.read_completion(out, source=new)  # the timestamps match ...
    with pytest.raises(DataError, match="frame 2 .*not the frame this completion was made from"):
        comp[2]  # ... the frame does not


def test_the_copy_of_a_float_source_passes_the_source_check(tmp_path, holey_sequence):
    # The copy stores depth quantised (here at 5000 units/m): its frames are the source's.
    from pdcmap.completion.sources import CompletedFolder

    out = tmp_path / "c"
    cio.complete_sequence(holey_sequence, get_baseline("ipbasic"), out, info={"method": "ipbasic"}, progress=False)
    copy = read_layout(out)
    assert not np.array_equal(copy[1].depth, holey_sequence[1].depth)  # quantised
    assert cio.read_completion(out)[1].extras["depth_completed"].shape == (48, 64)
    folder = CompletedFolder(out)
    for frame in (copy[1], holey_sequence[1]):
        assert folder.complete(1, frame)[0].shape == (48, 64)


def test_a_completion_covers_the_first_frames_of_its_sequence(tmp_path, holey_sequence):
    import conftest

    out = tmp_path / "c"
    cio.complete_sequence(holey_sequence, get_baseline("ipbasic"), out, info={"method": "ipbasic"},
                          copy_source=False, progress=False)
    comp = cio.read_completion(out)
    comp.check_covers(holey_sequence.first(2))  # a view of its first frames: served
    comp.check_covers(holey_sequence)
    with pytest.raises(DataError, match="starts at frame 1 .*complete on the fly"):
        comp.check_covers(holey_sequence.between(1, 3))  # frames are served by index: refused
    with pytest.raises(DataError, match="holds 4 completed frames but the sequence .* has 2"):
        comp.check_matches(holey_sequence.first(2))  # its own source must be all of it
    later = conftest.make_holey_sequence()
    for f in later._frames[1:]:
        f.timestamp += 1.0
    comp.check_covers(later.first(1))  # the first frame is the same
    with pytest.raises(DataError, match="frame 1 is completed at timestamp .* belongs to another sequence"):
        comp.check_covers(later.first(2))
    with pytest.raises(DataError, match="holds 4 completed frames but the sequence has 5"):
        comp.check_covers(conftest.make_holey_sequence(n_frames=5))
