"""The completion panel of ``pdcmap show``."""

from __future__ import annotations

import numpy as np
import pytest

from pdcmap.completion.baselines import get_baseline
from pdcmap.completion.panel import completion_panel, figure_rgb


def test_panel_with_and_without_ground_truth(tmp_path, holey_sequence):
    frame = holey_sequence[0]
    depth, sigma = get_baseline("ipbasic").complete(frame.rgb, frame.depth)
    path = tmp_path / "panel.png"
    fig = completion_panel(frame.rgb, frame.depth, depth, frame.depth_gt, sigma, title="holey 0", path=path)
    assert path.read_bytes()[:4] == b"\x89PNG"
    titles = [ax.get_title() for ax in fig.axes]
    for expected in ("RGB", "completed depth [m]", "ground-truth depth [m]", "sigma [m]", "|error| [m]",
                     "|error| / sigma"):
        assert expected in titles
    assert "hole RMSE" in fig._suptitle.get_text()
    image = figure_rgb(fig)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    fig = completion_panel(frame.rgb, frame.depth, depth, None, sigma)
    assert sum("no ground truth" in t.get_text() for ax in fig.axes for t in ax.texts) == 4
    with pytest.raises(ValueError, match="sigma has shape"):
        completion_panel(frame.rgb, frame.depth, depth, None, sigma[:10])
