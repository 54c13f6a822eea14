"""Inference pipeline: shape round trip, resizing, batching, input checks; ONNX export."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from completion_toy import one_thread, randomise, tiny_model_config, toy_frame  # noqa: F401
from pdcmap.completion.checkpoint import make_checkpoint, save_checkpoint
from pdcmap.completion.networks import build_networks
from pdcmap.completion.pipeline import CompletionPipeline

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture
def pipe():
    nets = build_networks(tiny_model_config())
    for i, net in enumerate(nets.values()):
        randomise(net, seed=i)
    return CompletionPipeline.from_networks(nets["normals"], nets["boundaries"], nets["completion"])


@pytest.mark.parametrize("shape", [(48, 64), (50, 70), (96, 128), (240, 320)])
def test_output_shape_matches_input(pipe, shape):
    h, w = shape
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(1, 4, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.3] = 0
    depth[0, 0] = np.nan
    d, s = pipe.complete(rgb, depth)
    assert d.shape == s.shape == (h, w) and d.dtype == s.dtype == np.float32
    assert np.all(np.isfinite(d)) and np.all(s > 0) and np.all(d >= 0)


def test_batch_equals_single_and_mixed_sizes(pipe):
    frames = [toy_frame(i) for i in range(3)]
    big = toy_frame(9, height=96, width=128)
    rgbs = [f.rgb for f in frames] + [big.rgb]
    depths = [f.depth for f in frames] + [big.depth]
    batch = pipe.complete_batch(rgbs, depths, batch_size=2)
    assert len(batch) == 4 and batch[3][0].shape == (96, 128)
    for (d, s), rgb, depth in zip(batch, rgbs, depths):
        d1, s1 = pipe.complete(rgb, depth)
        np.testing.assert_allclose(d, d1, atol=1e-5)
        np.testing.assert_allclose(s, s1, atol=1e-5)


def test_resolution_is_the_model_width(pipe):
    """A 2x larger frame gives the same result as the small one, upsampled (nearest)."""
    f = toy_frame(4)
    rgb2 = f.rgb.repeat(2, 0).repeat(2, 1)
    depth2 = f.depth.repeat(2, 0).repeat(2, 1)
    d_small, _ = pipe.complete(f.rgb, f.depth)
    d_big, _ = pipe.complete(rgb2, depth2)
    assert d_big.shape == (96, 128)
    # The RGB downsampling (antialiased) is not an exact inverse; depth is.
    assert np.median(np.abs(d_big[::2, ::2] - d_small)) < 0.05


def test_bad_inputs(pipe):
    f = toy_frame(0)
    with pytest.raises(ValueError, match="does not match"):
        pipe.complete(f.rgb[:-1], f.depth)
    with pytest.raises(ValueError, match="uint8"):
        pipe.complete(f.rgb.astype(np.float32), f.depth)
    with pytest.raises(ValueError, match="colour image"):
        pipe.complete(None, f.depth)
    with pytest.raises(ValueError, match="colour images"):
        pipe.complete_batch([f.rgb], [f.depth, f.depth])


@pytest.mark.parametrize("slopes", [False, True], ids=["plain", "depth_slopes"])
def test_onnx_export_matches_torch(tmp_path, slopes):
    import onnxruntime as ort

    from pdcmap.completion.export import export_onnx

    cfg = tiny_model_config(normals_depth_slopes=slopes)
    nets = build_networks(cfg)
    for i, net in enumerate(nets.values()):
        randomise(net, seed=10 + i)
    ckpt = save_checkpoint(tmp_path / "m.pt", make_checkpoint("model", cfg, nets))
    pipe = CompletionPipeline.from_checkpoint(ckpt)
    f = toy_frame(3)
    out = export_onnx(tmp_path / "pipe.onnx", ckpt, "pipeline", frame_size=(64, 48))
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    from pdcmap.completion.inputs import depth_to_tensor, rgb_to_tensor

    rgb = np.concatenate([rgb_to_tensor(f.rgb).numpy(), rgb_to_tensor(toy_frame(5).rgb).numpy()])
    depth = np.concatenate([depth_to_tensor(f.depth).numpy(), depth_to_tensor(toy_frame(5).depth).numpy()])
    d_onnx, s_onnx = sess.run(None, {"rgb": rgb, "depth": depth})  # batch of 2: dynamic batch
    d_torch, s_torch = pipe.run_tensors(torch.from_numpy(rgb), torch.from_numpy(depth))
    assert d_onnx.shape == (2, 1, 48, 64)
    assert np.abs(d_onnx - d_torch.numpy()).max() < 1e-3
    assert np.abs(s_onnx - s_torch.numpy()).max() < 1e-3
    # The networks really shape the output (not only the push-pull fill).
    assert np.abs(d_torch.numpy()[0, 0] - f.depth)[f.depth > 0].mean() > 1e-3
    meta = {p.key: p.value for p in __import__("onnx").load(str(out)).metadata_props}
    assert meta["network_size_hw"] == "[48, 64]"
    # The completion network alone.
    comp = export_onnx(tmp_path / "comp.onnx", ckpt, "completion", frame_size=(64, 48))
    x = torch.rand(1, 10, 48, 64)
    (d_c, s_c) = ort.InferenceSession(str(comp), providers=["CPUExecutionProvider"]).run(None, {"x": x.numpy()})
    with torch.no_grad():
        d_t, s_t = pipe.module.completion(x)
    assert np.abs(d_c - d_t.numpy()).max() < 1e-3 and np.abs(s_c - s_t.numpy()).max() < 1e-3


def test_auxiliary_outputs_at_input_resolution(pipe):
    f = toy_frame(3, height=50, width=70)
    normals, boundaries = pipe.auxiliary_outputs(f.rgb, f.depth)
    assert normals.shape == (50, 70, 3) and boundaries.shape == (50, 70, 2)
    assert normals.dtype == boundaries.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-4)
    assert np.all((boundaries >= 0) & (boundaries <= 1))
    # at the model's own resolution: exactly the normals the completion network is fed
    g = toy_frame(4)
    h, w = g.depth.shape
    assert pipe.model_size(h, w) == ((h, w), (h, w))
    rgb_t = torch.from_numpy(g.rgb).permute(2, 0, 1)[None].float() / 255.0
    depth_t = torch.from_numpy(np.nan_to_num(g.depth))[None, None].float()
    with torch.no_grad():
        expected, _ = pipe.module.auxiliary(rgb_t, depth_t)
    got, _ = pipe.auxiliary_outputs(g.rgb, g.depth)
    np.testing.assert_allclose(got, expected[0].permute(1, 2, 0).numpy(), atol=1e-5)
    with pytest.raises(ValueError):
        pipe.auxiliary_outputs(f.rgb[:10], f.depth)
