"""Tiny in-memory RGB-D frames with ground truth for the completion tests.

Each frame shows a tilted back wall and a fronto-parallel box in front of it; the raw
depth is the ground truth with noise and holes (random rectangles, and the whole box in
some frames, as a dark material would).
"""

from __future__ import annotations

import numpy as np

from pdcmap.data.frame import BOUNDARY_OCCLUSION, Frame, InMemorySequence, Intrinsics


def toy_frame(seed: int, height: int = 48, width: int = 64, index: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    f = 0.85 * width
    intr = Intrinsics(fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    rx, ry = (u - intr.cx) / f, (v - intr.cy) / f
    tilt = rng.uniform(-0.5, 0.5)
    n = np.array([tilt, 0.0, -1.0]) / np.hypot(tilt, 1.0)
    dist = rng.uniform(2.5, 4.5)
    # plane n . X = -dist with X = z * (rx, ry, 1)
    z_wall = -dist / (n[0] * rx + n[1] * ry + n[2])
    depth_gt = z_wall.astype(np.float32)
    normals = np.broadcast_to(n.astype(np.float32), (height, width, 3)).copy()
    rgb = np.zeros((height, width, 3), np.float32)
    checker = ((u // 6 + v // 6) % 2).astype(np.float32)
    rgb[...] = (60 + 100 * checker)[..., None] * np.array([1.0, 0.8, 0.6])
    boundary = np.zeros((height, width), np.uint8)
    # the box
    bh, bw = rng.integers(height // 4, height // 2), rng.integers(width // 5, width // 2)
    top, left = rng.integers(0, height - bh), rng.integers(0, width - bw)
    zb = np.float32(rng.uniform(1.0, 2.0))
    box = np.zeros((height, width), bool)
    box[top:top + bh, left:left + bw] = True
    depth_gt[box] = zb
    normals[box] = (0.0, 0.0, -1.0)
    rgb[box] = np.array([200.0, 60.0, 40.0]) * (0.8 + 0.2 * rng.random())
    edge = box & ~(np.roll(box, 1, 0) & np.roll(box, -1, 0) & np.roll(box, 1, 1) & np.roll(box, -1, 1))
    boundary[edge] = BOUNDARY_OCCLUSION
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    depth = depth_gt + rng.normal(0, 0.003, depth_gt.shape).astype(np.float32) * depth_gt
    holes = np.zeros((height, width), bool)
    for _ in range(3):
        hh, ww = rng.integers(3, height // 3), rng.integers(3, width // 3)
        t, l = rng.integers(0, height - hh), rng.integers(0, width - ww)
        holes[t:t + hh, l:l + ww] = True
    if seed % 2:
        holes |= box
    depth = np.where(holes, 0.0, depth).astype(np.float32)
    return Frame(rgb=rgb, depth=depth, T_WC=np.eye(4), timestamp=float(index), intrinsics=intr,
                 depth_gt=depth_gt, normals_gt=normals, boundary_gt=boundary, index=index)


def toy_sequence(n: int, seed: int = 0, height: int = 48, width: int = 64) -> InMemorySequence:
    return InMemorySequence([toy_frame(seed * 1000 + i, height, width, i) for i in range(n)], name=f"toy{seed}")


def tiny_model_config(**overrides):
    """A completion model small enough for unit tests (c = 8, 4-wide U-Nets)."""
    from pdcmap.completion.config import ModelConfig

    values = dict(width=8, normals_width=4, boundary_width=4, bc_width=4, image_width=64, aux_downsample=2)
    values.update(overrides)
    return ModelConfig(**values)


def tiny_model_file(path, seed: int):
    """A tiny model checkpoint with random weights (seeded), written to ``path``."""
    from pdcmap.completion.checkpoint import make_checkpoint, save_checkpoint
    from pdcmap.completion.networks import build_networks

    cfg = tiny_model_config()
    nets = build_networks(cfg)
    for i, net in enumerate(nets.values()):
        randomise(net, seed=seed + i)
    return save_checkpoint(path, make_checkpoint("model", cfg, nets))


def toy_layout(path, n: int = 6, seed: int = 3):
    """:func:`toy_sequence` written as a pdcmap folder at ``path`` (what training reads)."""
    from pdcmap.data.layout import write_layout

    seq = toy_sequence(n, seed=seed)
    write_layout(path, seq, seq.intrinsics, depth_scale=5000.0)
    return path


#: Settings under which a toy head measurably learns (20 steps, about 2 s).
HEAD_LEARNS = dict(steps=20, lr=0.01, batch_size=4, crop=[48, 64], save_every=5)


def head_training(model_path, layout, out, **overrides) -> dict:
    """The settings of a tiny head training run (``pdcmap train-bound`` / ``train-range``
    configurations) on the toy layout: 4 steps of 2 crops of 32x48 unless overridden."""
    values = dict(checkpoint=str(model_path), train=[str(layout)], out=str(out), steps=4, batch_size=2,
                  crop=[32, 48], max_samples=12, threads=1, workers=0, progress=False, save_every=2)
    values.update(overrides)
    return values


def assert_same_weights(a, b):
    """Two modules hold the same weights, bit for bit."""
    import torch

    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(va, vb), k


def interrupt_at_call(monkeypatch, owner, name: str, n: int = 13):
    """Make ``owner.name`` raise KeyboardInterrupt on its ``n``-th call (a run killed
    mid-training); returns a function that puts the real one back."""
    real = getattr(owner, name)
    calls = {"n": 0}

    def dies(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, dies)
    return lambda: monkeypatch.setattr(owner, name, real)


def randomise(module, seed: int = 0, scale: float = 0.3):
    """Give every parameter random values (the output convs start at zero otherwise)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * scale / max(1, p[0].numel()) ** 0.5)
        # Re-estimate the spectral norms of the new weights (as at construction).
        for m in module.modules():
            plist = getattr(getattr(m, "parametrizations", None), "weight", None)
            if plist is not None:
                sn = plist[0]
                sn._power_method(sn._reshape_weight_to_matrix(plist.original), 30)
    return module


try:
    import pytest

    @pytest.fixture
    def one_thread():
        """Tiny networks run fastest (and least disturbed by a busy machine) on one thread."""
        import torch

        old = torch.get_num_threads()
        torch.set_num_threads(1)
        yield
        torch.set_num_threads(old)
except ImportError:  # pragma: no cover
    pass


def tiny_train_config(out_dir, **overrides):
    """A training run of a few steps on 32x48 crops (use with :func:`toy_datasets`)."""
    from pdcmap.completion.config import DataConfig, StageConfig, TrainConfig

    values = dict(
        out_dir=str(out_dir), model=tiny_model_config(), data=DataConfig(size=[32, 48]),
        aux=StageConfig(epochs=1, lr=1e-3, warmup_steps=2),
        completion=StageConfig(epochs=1, lr=1e-3, warmup_steps=2),
        batch_size=2, checkpoint_every=2, log_every=2, progress=False, tensorboard=False, threads=1,
    )
    values.update(overrides)
    return TrainConfig(**values)


def toy_datasets(n_train: int = 8, n_val: int = 2):
    from pdcmap.completion.dataset import CompletionDataset

    train = CompletionDataset([toy_sequence(n_train, 0)], 64, (32, 48), augment=True)
    val = CompletionDataset([toy_sequence(n_val, 1)], 64, None)
    return train, val


def write_toy_layout(path, n: int = 6, seed: int = 0):
    """Write toy frames as a pdcmap layout folder (for the command-line tests)."""
    from pdcmap.data.layout import write_layout

    seq = toy_sequence(n, seed)
    write_layout(path, seq, seq.intrinsics, depth_scale=2000.0)
    return path
