"""Completion sources (pdcmap.completion.sources)."""

from __future__ import annotations

import pytest

from pdcmap.completion.sources import BaselineCompletion
from pdcmap.errors import ConfigError


def test_unknown_baseline_is_a_config_error():
    with pytest.raises(ConfigError):
        BaselineCompletion("magic")


def test_completion_source_resolves_one_source(tmp_path):
    import conftest

    from pdcmap.completion import sources
    from pdcmap.completion.completed_io import complete_sequence
    from pdcmap.completion.methods import load_method

    assert sources.completion_source(needed=False) is None
    telea = sources.completion_source(method="telea")
    assert isinstance(telea, BaselineCompletion)
    assert (telea.description, telea.method, telea.checkpoint) == ("baseline:telea", "telea", None)
    with pytest.raises(ConfigError, match="--checkpoint applies to the network only"):
        sources.completion_source(method="ipbasic", checkpoint="model.pt")
    with pytest.raises(ConfigError, match="unknown completion method 'magic'"):
        sources.completion_method("magic")
    seq = conftest.make_holey_sequence()
    out = tmp_path / "comp"
    complete_sequence(seq, load_method("ipbasic"), out, info={"method": "ipbasic"}, copy_source=False,
                      progress=False)
    folder = sources.completion_source(out)
    assert isinstance(folder, sources.CompletedFolder) and len(folder) == len(seq)
    folder.check(seq)
    with pytest.raises(ConfigError, match="give only one of --completion, --checkpoint and --method"):
        sources.completion_source(out, method="ipbasic")


def test_method_completion_checks_the_shape_and_the_cache_completes_once():
    import conftest
    import numpy as np

    from pdcmap.completion.sources import CachedCompletion, MethodCompletion
    from pdcmap.errors import DataError

    class Halving:
        calls = 0

        def complete(self, rgb, depth):
            Halving.calls += 1
            return depth[::2, ::2], np.ones_like(depth[::2, ::2])

    seq = conftest.make_holey_sequence()
    source = MethodCompletion(Halving(), description="halving")
    with pytest.raises(DataError, match="halving: frame 1: completed depth is 32x24 .sigma 32x24. but the "
                                        "raw depth is 64x48 .mismatched resolutions."):
        source.complete(1, seq[1])
    cached = CachedCompletion(source)
    for _ in range(3):
        with pytest.raises(DataError):
            cached.complete(2, seq[2])
    assert Halving.calls == 4  # a failed completion is not cached


def test_completed_folder_refuses_frames_it_was_not_made_from(tmp_path):
    # The sequence regenerated after `pdcmap complete` (same timestamps): the folder's
    # completions belong to the old frames and must not be fused with the new ones.
    import conftest

    from pdcmap.completion.completed_io import complete_sequence
    from pdcmap.completion.methods import load_method
    from pdcmap.completion.sources import CompletedFolder
    from pdcmap.errors import DataError

    old, new = conftest.make_holey_sequence(seed=0), conftest.make_holey_sequence(seed=1)
    out = tmp_path / "comp"
    complete_sequence(old, load_method("ipbasic"), out, info={"method": "ipbasic"}, copy_source=False,
                      progress=False)
    folder = CompletedFolder(out)
    folder.check(new)  # same timestamps and size: only the content tells them apart
    depth, _ = folder.complete(1, old[1])
    assert depth.shape == (48, 64)
    with pytest.raises(DataError, match="frame 1 .* not the frame this completion was made from") as info:
        folder.complete(1, new[1])
    assert str(out) in str(info.value)
