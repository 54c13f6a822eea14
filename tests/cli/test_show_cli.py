"""``pdcmap show``: a panel PNG per frame, for synthetic and plain sequences."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from pdcmap.cli import main
from pdcmap.data.synth import SynthConfig, write_synthetic_sequence


@pytest.fixture(scope="module")
def synthetic_seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("show") / "seq"
    write_synthetic_sequence(out, "living_room", 1, 2, SynthConfig(width=64, height=48), progress=False)
    return out


def test_show_draws_a_panel(synthetic_seq, tmp_path, capsys):
    png = tmp_path / "panel.png"
    assert main(["show", str(synthetic_seq), "--frame", "1", "--out", str(png)]) == 0
    assert "wrote" in capsys.readouterr().out
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[1] > img.shape[0] > 200
    # Several tiles of different content: many distinct colours, not a blank figure.
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    png2 = tmp_path / "last.png"
    assert main(["show", str(synthetic_seq), "--frame", "-1", "--out", str(png2), "--cols", "6",
                 "--max-depth", "8"]) == 0
    img2 = np.asarray(Image.open(png2).convert("RGB"))
    assert img2.shape[1] / img2.shape[0] > img.shape[1] / img.shape[0]  # one row of six


def test_show_handles_sequences_without_ground_truth(tmp_path):
    from pdcmap.data.frame import Frame, Intrinsics
    from pdcmap.data.layout import write_layout

    k = Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)
    frames = [Frame(rgb=np.full((48, 64, 3), 90, np.uint8), depth=np.full((48, 64), 2.0, np.float32),
                    T_WC=np.eye(4), timestamp=float(i), intrinsics=k) for i in range(2)]
    write_layout(tmp_path / "plain", frames, k)
    png = tmp_path / "p.png"
    assert main(["show", str(tmp_path / "plain"), "--out", str(png)]) == 0
    assert Image.open(png).size[0] > 0


def test_show_reports_bad_input(synthetic_seq, tmp_path, capsys):
    assert main(["show", str(synthetic_seq), "--frame", "5", "--out", str(tmp_path / "x.png")]) == 2
    assert "out of range" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "missing"), "--out", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()


def test_panel_takes_extra_tiles_for_a_completion(synthetic_seq, tmp_path):
    from pdcmap.data.layout import read_layout
    from pdcmap.data.visualize import completion_tiles, draw_panel, frame_tiles

    f = read_layout(synthetic_seq)[0]
    completed = np.where(f.depth > 0, f.depth, f.depth_gt * 1.02).astype(np.float32)
    sigma = np.full_like(completed, 0.05)
    tiles = completion_tiles(f, completed, sigma)
    assert [t.title.split(" ")[0] for t in tiles] == ["RGB", "raw", "completed", "ground-truth", "sigma", "|error|",
                                                       "|error|"]
    fig = draw_panel(tiles + frame_tiles(f)[3:], tmp_path / "c.png", title="completion")
    assert (tmp_path / "c.png").stat().st_size > 1000 and len(fig.axes) >= len(tiles)


def test_show_draws_the_completion_panel_of_a_completion_folder(synthetic_seq, tmp_path):
    pytest.importorskip("pdcmap.completion.completed_io")
    comp = tmp_path / "comp"
    assert main(["complete", str(synthetic_seq), "--out", str(comp), "--method", "ipbasic", "--no-progress"]) == 0
    png = tmp_path / "completion.png"
    assert main(["show", str(comp), "--frame", "0", "--out", str(png)]) == 0
    plain = tmp_path / "plain.png"
    assert main(["show", str(synthetic_seq), "--frame", "0", "--out", str(plain)]) == 0
    # A different panel (eight completion tiles), not the frame panel.
    assert Image.open(png).size != Image.open(plain).size


def test_completion_panel_title_names_the_source_and_method(synthetic_seq, tmp_path):
    # Regression: the title used the output folder's name ("completion") instead of the
    # completed sequence, so a panel did not say what it shows.
    from pathlib import Path

    from pdcmap.cli.show import sequence_label
    from pdcmap.completion.completed_io import read_completion
    from pdcmap.data.open import open_sequence

    comp = tmp_path / "completion"
    assert main(["complete", str(synthetic_seq), "--out", str(comp), "--method", "ipbasic", "--no-progress"]) == 0
    label = sequence_label(read_completion(comp), Path(comp))
    assert label == f"{Path(synthetic_seq).name} (ipbasic)"
    # A plain sequence keeps its own name.
    assert sequence_label(open_sequence(synthetic_seq), Path(synthetic_seq)) == open_sequence(synthetic_seq).name
