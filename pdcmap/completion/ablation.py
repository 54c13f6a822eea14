"""The network ablation of the paper's Table I (``pdcmap ablation``).

Four completion variants are trained on the same data with the same schedule, seed and
(frozen) auxiliary networks, then evaluated side by side on the same test frames:

- (i)   two decoders, c = 64 (the paper's model);
- (ii)  one shared decoder with two output channels, c = 48;
- (iii) two decoders, c = 48;
- (iv)  as (iii), with the encoder and depth decoder loaded from a depth-only model and
  frozen; only the uncertainty decoder (and the boundary-consistency module) trains.

(iv) needs a fifth run first, the depth-only model (squared-error loss, no uncertainty).
The configurations are ``pdcmap/configs/ablation_*.yaml``; :class:`AblationScale`
shrinks them for a CPU (width factor, steps, crops) without editing them.

:func:`run_ablation` trains what is missing (a run folder that already holds the same
configuration's ``model.pt`` is reused, one with only ``last.pt`` is resumed), evaluates
the four models with :func:`pdcmap.completion.evaluate.evaluate_completion` and writes
``ablation.md`` and ``ablation.json`` (plus the full evaluation in ``eval/``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from pdcmap.completion.checkpoint import load_checkpoint
from pdcmap.completion.config import TrainConfig, load_train_config
from pdcmap.completion.evaluate import (
    CONVENTION,
    CompletionEvalConfig,
    CompletionEvaluation,
    evaluate_completion,
    json_safe,
)
from pdcmap.completion.networks import CompletionNet
from pdcmap.completion.pipeline import CompletionPipeline
from pdcmap.completion.train import LAST, MODEL, train
from pdcmap.config import to_dict
from pdcmap.data.frame import Sequence
from pdcmap.errors import ConfigError
from pdcmap.io_utils import atomic_write_text

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEPTH_ONLY = "depth_only"


@dataclass(frozen=True)
class AblationVariant:
    """One row of the ablation table."""

    key: str
    label: str  # "{c}" stands for the trained base width
    config: str  # file name in the configuration folder


VARIANTS: tuple[AblationVariant, ...] = (
    AblationVariant("i", "(i) two decoders, c={c}", "ablation_two_decoders_c64.yaml"),
    AblationVariant("ii", "(ii) shared decoder, c={c}", "ablation_shared_decoder_c48.yaml"),
    AblationVariant("iii", "(iii) two decoders, c={c}", "ablation_two_decoders_c48.yaml"),
    AblationVariant("iv", "(iv) = (iii) with depth frozen, c={c}", "ablation_frozen_c48.yaml"),
)
DEPTH_ONLY_CONFIG = "ablation_depth_only_c48.yaml"
TRAIN_ORDER: tuple[str, ...] = (DEPTH_ONLY, "i", "ii", "iii", "iv")
# TrainConfig fields that may differ between the ablation runs; everything else (data,
# schedule, seed, auxiliary networks, batch) must be identical.
PER_RUN_FIELDS = ("out_dir", "model", "loss", "init_from")


@dataclass
class AblationScale:
    """Overrides that shrink the ablation (``None`` = as in the configurations).

    Attributes
    ----------
    width_scale : float
        Factor on every variant's base width c (rounded to an even number >= 2), e.g.
        0.25 turns c = 64 / 48 into 16 / 12, keeping their ratio.
    train_frames, val_frames : int, optional
        ``data.max_train_frames`` / ``data.max_val_frames``.
    epochs : int, optional
        Epochs of the completion stage.
    crop : list of int, optional
        Completion-stage training crop ``[height, width]`` (pixels).
    batch_size : int, optional
    image_width : int, optional
        ``model.image_width`` (frames are scaled to this width before the networks).
    """

    width_scale: float = 1.0
    train_frames: int | None = None
    val_frames: int | None = None
    epochs: int | None = None
    crop: list[int] | None = None
    batch_size: int | None = None
    image_width: int | None = None

    def __post_init__(self) -> None:
        if not self.width_scale > 0:
            raise ConfigError(f"width_scale must be positive, got {self.width_scale}")

    def width(self, c: int) -> int:
        """Base width ``c`` scaled (even, at least 2)."""
        return max(2, 2 * int(round(c * self.width_scale / 2)))


def scaled_config(cfg: TrainConfig, scale: AblationScale, runs_dir: str | Path | None = None,
                  **overrides: Any) -> TrainConfig:
    """``cfg`` with the overrides of ``scale`` (and top-level ``overrides``) applied.

    With ``runs_dir`` the run folder becomes ``runs_dir / <name of cfg.out_dir>``.
    """
    model = dataclasses.replace(cfg.model, width=scale.width(cfg.model.width),
                                **({"image_width": scale.image_width} if scale.image_width else {}))
    data = cfg.data
    if scale.train_frames is not None:
        data = dataclasses.replace(data, max_train_frames=scale.train_frames)
    if scale.val_frames is not None:
        data = dataclasses.replace(data, max_val_frames=scale.val_frames)
    completion = cfg.completion
    if scale.epochs is not None:
        completion = dataclasses.replace(completion, epochs=scale.epochs)
    if scale.crop is not None:
        completion = dataclasses.replace(completion, size=list(scale.crop))
    values: dict[str, Any] = {"model": model, "data": data, "completion": completion}
    if scale.batch_size is not None:
        values["batch_size"] = scale.batch_size
    if runs_dir is not None:
        values["out_dir"] = str(Path(runs_dir) / Path(cfg.out_dir).name)
    values.update(overrides)
    try:
        return dataclasses.replace(cfg, **values)
    except ValueError as exc:
        raise ConfigError(f"ablation scale does not fit the configuration: {exc}") from None


def ablation_configs(config_dir: str | Path | None = None, scale: AblationScale | None = None,
                     runs_dir: str | Path | None = None, **overrides: Any) -> dict[str, TrainConfig]:
    """The five training configurations, keyed ``depth_only``, ``i``, ``ii``, ``iii``, ``iv``.

    Parameters
    ----------
    config_dir : str or Path, optional
        Folder with the ``ablation_*.yaml`` files (default: the package's configs).
    scale : AblationScale, optional
    runs_dir : str or Path, optional
        Parent of the run folders (default: the configurations' ``out_dir``).
    **overrides
        Top-level :class:`TrainConfig` fields set in every run (e.g. ``progress``).

    The frozen variant's ``init_from`` is pointed at the depth-only run's ``model.pt``.

    Raises
    ------
    ConfigError
        A missing or invalid file, a configuration of the wrong variant or loss, or runs
        that differ in anything but model, loss and run folder.
    """
    config_dir = Path(config_dir) if config_dir is not None else CONFIG_DIR
    scale = scale or AblationScale()
    names = {DEPTH_ONLY: DEPTH_ONLY_CONFIG, **{v.key: v.config for v in VARIANTS}}
    configs = {key: scaled_config(load_train_config(config_dir / name), scale, runs_dir, **overrides)
               for key, name in names.items()}
    configs["iv"] = dataclasses.replace(configs["iv"], init_from=str(Path(configs[DEPTH_ONLY].out_dir) / "model.pt"))
    expect = {DEPTH_ONLY: ("two_decoders", "depth_only"), "i": ("two_decoders", "nll"),
              "ii": ("shared_decoder", "nll"), "iii": ("two_decoders", "nll"), "iv": ("frozen", "nll")}
    for key, (variant, mode) in expect.items():
        cfg = configs[key]
        if (cfg.model.variant, cfg.loss.mode) != (variant, mode):
            raise ConfigError(f"{names[key]}: expected model.variant {variant!r} with loss.mode {mode!r}, "
                              f"got {cfg.model.variant!r} / {cfg.loss.mode!r}")
    if len({c.out_dir for c in configs.values()}) != len(configs):
        raise ConfigError("the ablation runs must have distinct out_dir")
    widths = {k: configs[k].model.width for k in ("ii", "iii", "iv", DEPTH_ONLY)}
    if len(set(widths.values())) != 1:
        raise ConfigError(f"variants (ii)-(iv) and the depth-only model must share one width, got {widths}")
    shared = {k: v for k, v in to_dict(configs["i"]).items() if k not in PER_RUN_FIELDS}
    for key, cfg in configs.items():
        other = {k: v for k, v in to_dict(cfg).items() if k not in PER_RUN_FIELDS}
        diff = sorted(k for k in shared if shared[k] != other.get(k))
        if diff:
            raise ConfigError(f"{names[key]} differs from {names['i']} in {diff}; the ablation needs the same "
                              "data, schedule, seed and auxiliary networks in every run")
        for k in ("normals_width", "boundary_width", "bc_width", "aux_downsample", "image_width", "multiple",
                  "spectral_norm"):
            if getattr(cfg.model, k) != getattr(configs["i"].model, k):
                raise ConfigError(f"{names[key]}: model.{k} differs from {names['i']}")
    return configs


def _comparable(train_config: dict) -> dict:
    out = {k: v for k, v in train_config.items() if k not in ("progress", "tensorboard", "threads", "device")}
    return json.loads(json.dumps(out, default=str))


def train_run(cfg: TrainConfig, train_data=None, val_data=None, log=print) -> tuple[Path, str]:
    """Train one run, or reuse / resume it.

    Returns ``(model.pt path, what happened)`` with ``what`` one of ``trained``,
    ``resumed``, ``reused``.

    Raises
    ------
    ConfigError
        The run folder holds a run of another configuration.
    """
    out = Path(cfg.out_dir)
    want = _comparable(to_dict(cfg))
    for name in (MODEL, LAST):
        path = out / name
        if path.is_file():
            have = _comparable(load_checkpoint(path).get("train_config") or {})
            if have != want:
                diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
                raise ConfigError(f"{path} was trained with another configuration (differs in {diff}); "
                                  "delete the run folder or choose another runs folder")
            if name == MODEL:
                log(f"ablation: reusing {path}")
                return path, "reused"
            log(f"ablation: resuming {out}")
            return train(cfg, resume=True, train_data=train_data, val_data=val_data), "resumed"
    log(f"ablation: training {out}")
    return train(cfg, train_data=train_data, val_data=val_data), "trained"


def _count(params) -> int:
    return int(sum(p.numel() for p in params))


def model_facts(path: str | Path) -> dict[str, Any]:
    """Size and training facts of a model checkpoint (completion network only)."""
    ckpt = load_checkpoint(path, kind="model")
    mc = ckpt["model_config_obj"]
    net = CompletionNet(mc)
    total = _count(net.parameters())
    trained = total - _count(net.depth_parameters()) if mc.variant == "frozen" else total
    meta = ckpt.get("metadata") or {}
    stages = meta.get("stages") or {}
    return {
        "checkpoint": str(path),
        "variant": mc.variant,
        "width": mc.width,
        "params": total,
        "trained_params": trained,
        "steps": int(meta.get("global_step", 0)),
        "train_frames": meta.get("train_frames"),
        "crop": (stages.get("completion") or {}).get("size"),
        "train_seconds": float(meta.get("train_seconds", math.nan)),
        "wall_seconds": float(meta.get("wall_seconds", math.nan)),
        "amp_bf16": meta.get("amp_bf16"),
    }


def frozen_unchanged(depth_only: str | Path, frozen: str | Path) -> bool:
    """Whether ``frozen``'s encoder and depth decoder equal ``depth_only``'s, tensor for tensor."""
    a = load_checkpoint(depth_only, kind="model")["networks"]["completion"]
    b = load_checkpoint(frozen, kind="model")["networks"]["completion"]
    keys = [k for k in a if k.startswith(("encoder.", "depth_decoder."))]
    return bool(keys) and all(k in b and torch.equal(a[k], b[k]) for k in keys)


@dataclass
class AblationResult:
    """What :func:`run_ablation` measured."""

    rows: dict[str, dict[str, Any]]
    evaluation: CompletionEvaluation
    scale: dict[str, Any] = field(default_factory=dict)
    frozen_check: bool = False
    depth_only: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return json_safe({"convention": CONVENTION, "scale": self.scale, "n_frames": self.evaluation.n_frames,
                           "sequences": self.evaluation.sequences,
                           "frozen_encoder_and_depth_decoder_unchanged": self.frozen_check,
                           "variants": self.rows, "depth_only_model": self.depth_only})

    def markdown(self) -> str:
        ev = self.evaluation
        lines = ["# Ablation (paper Table I)", "",
                 f"{ev.n_frames} test frames from {len(ev.sequences)} sequence(s). Scale: "
                 + ", ".join(f"{k} {v}" for k, v in self.scale.items()) + ".", ""]
        head = "| Variant | RMSE [m] | MAE [m] | δ1.25 | AUSE RMSE | AUSE RMSE (random) | ≤1σ | ≤2σ |"
        for region, title in (("holes", "Hole pixels (raw invalid, ground truth valid)"),
                              ("all", "All pixels with valid ground truth")):
            lines += [f"## {title}", "", head, "|" + "---|" * 8]
            for row in self.rows.values():
                m = row[region]
                lines.append("| " + " | ".join([
                    row["label"], _f(m["rmse"]), _f(m["mae"]), _f(m["delta_1.25"], 100, 1),
                    _f(m["ause_rmse"]), _f(m["ause_rmse_random"]), _f(m["calib_1sigma"], 100, 1),
                    _f(m["calib_2sigma"], 100, 1)]) + " |")
            lines.append("")
        lines += ["## Models", "",
                  "| Variant | c | params (completion net) | trained params | steps | train time [s] |",
                  "|---|---|---|---|---|---|"]
        for row in [*self.rows.values(), {"label": "depth-only model (for iv)", **self.depth_only}]:
            if "params" not in row:
                continue
            lines.append(f"| {row['label']} | {row['width']} | {row['params']:,} | {row['trained_params']:,} | "
                         f"{row['steps']} | {_f(row['train_seconds'], digits=0)} |")
        lines += ["", f"(iv) encoder and depth decoder identical to the depth-only model's: "
                      f"{'yes' if self.frozen_check else 'NO'}.", ""]
        return "\n".join(lines)

    def write(self, out_dir: str | Path, plots: bool = False) -> dict[str, Path]:
        """Write ``ablation.md``, ``ablation.json`` and the evaluation (``eval/``)."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        written = {f"eval/{k}": v for k, v in self.evaluation.write(out_dir / "eval", plots=plots).items()}
        for name, text in (("ablation.json", json.dumps(self.to_dict(), indent=2) + "\n"),
                           ("ablation.md", self.markdown())):
            atomic_write_text(out_dir / name, text)
            written[name] = out_dir / name
        return written


def _f(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or not math.isfinite(float(value)):
        return "–"
    return f"{float(value) * scale:.{digits}f}"


def run_ablation(configs: dict[str, TrainConfig], sequences: list[Sequence],
                 eval_config: CompletionEvalConfig | None = None, progress: bool = True,
                 train_data=None, val_data=None, scale_note: dict[str, Any] | None = None,
                 log=print) -> AblationResult:
    """Train (or reuse) the five runs one after another, then evaluate the four variants.

    Parameters
    ----------
    configs : dict
        From :func:`ablation_configs`.
    sequences : list of Sequence
        Test sequences with ground-truth depth.
    eval_config : CompletionEvalConfig, optional
    progress : bool
        Progress bar of the evaluation.
    train_data, val_data : CompletionDataset, optional
        Use these instead of the configurations' data folders (tests).
    scale_note : dict, optional
        Recorded in the table's header and JSON.
    """
    missing = [k for k in TRAIN_ORDER if k not in configs]
    if missing:
        raise ConfigError(f"ablation configurations missing: {missing}")
    if Path(configs["iv"].init_from).resolve() != (Path(configs[DEPTH_ONLY].out_dir) / "model.pt").resolve():
        raise ConfigError("variant (iv) must be initialised from the depth-only run's model.pt")
    models: dict[str, Path] = {}
    for key in TRAIN_ORDER:
        models[key], _ = train_run(configs[key], train_data, val_data, log=log)
    labels = {v.key: v.label.format(c=configs[v.key].model.width) for v in VARIANTS}
    methods = {labels[v.key]: CompletionPipeline.from_checkpoint(models[v.key]) for v in VARIANTS}
    evaluation = evaluate_completion(sequences, methods, eval_config or CompletionEvalConfig(), progress=progress)
    rows: dict[str, dict[str, Any]] = {}
    for v in VARIANTS:
        label = labels[v.key]
        rows[v.key] = {"label": label, **model_facts(models[v.key]),
                       "holes": _metrics(evaluation, label, "holes"), "all": _metrics(evaluation, label, "all"),
                       "sigma_ratio_holes_to_valid": evaluation.sigma_ratio(label)}
    check = frozen_unchanged(models[DEPTH_ONLY], models["iv"])
    ref = configs["i"]
    note = {"train_frames": rows["i"]["train_frames"], "epochs": ref.completion.epochs,
            "batch_size": ref.batch_size, "crop": "x".join(str(s) for s in (ref.completion.size or ref.data.size)),
            "lr": ref.completion.lr, "seed": ref.seed, "aux_from": ref.aux_from or "trained",
            "bf16": rows["i"]["amp_bf16"], **(scale_note or {})}
    return AblationResult(rows, evaluation, note, check, model_facts(models[DEPTH_ONLY]))


def _metrics(evaluation: CompletionEvaluation, method: str, region: str) -> dict[str, Any]:
    m = evaluation.metrics(method, region)
    keys = ("n_pixels", "rmse", "mae", "delta_1.05", "delta_1.10", "delta_1.25", "delta_1.25^2", "delta_1.25^3",
            "ssim", "mean_sigma", "ause_rmse", "ause_mae", "ause_rmse_random", "ause_mae_random",
            "calib_1sigma", "calib_2sigma", "calib_3sigma")
    return {k: m.get(k, math.nan) for k in keys}
