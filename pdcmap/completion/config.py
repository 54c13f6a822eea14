"""Configuration of the completion networks and of their training (YAML-loadable).

Defaults follow the paper (DESIGN.md §2): two decoders, Adam with weight decay 1e-3,
lambda_BC = lambda_SSIM = 1. The base width defaults to a CPU-sized 16 (the paper's is
64; ``pdcmap/configs/paper.yaml``). Load a file with :func:`load_train_config`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pdcmap.config import from_dict, load_yaml, to_dict

VARIANTS = ("two_decoders", "shared_decoder", "frozen")
LOSS_MODES = ("nll", "laplace", "depth_only")
AMP_MODES = ("auto", "bf16", "off")
SCHEDULES = ("cosine", "constant")


@dataclass
class ModelConfig:
    """Architecture of the three networks and of the input encoding.

    Attributes
    ----------
    variant : str
        ``two_decoders`` (depth and uncertainty decoders on a shared encoder, the
        paper's), ``shared_decoder`` (one decoder with two output channels) or
        ``frozen`` (built as ``two_decoders``; training freezes the encoder and depth
        decoder loaded from a depth-only model and trains the uncertainty decoder only).
    width : int
        Base width c of the completion network (64 in the paper).
    spectral_norm : bool
        Spectral normalisation of the gated convolutions' weights.
    normals_width, boundary_width, bc_width : int
        Base widths of the normal, boundary and boundary-consistency U-Nets.
    normals_depth_slopes : bool
        The normal network also sees the surface slopes of the filled depth
        (:func:`pdcmap.completion.networks.depth_slopes`): nearly linear in the normal,
        where the depth itself is not. Off in models trained before it existed.
    aux_downsample : int
        The normal and boundary networks run at 1 / this of the model resolution
        (1, 2 or 4; their outputs are upsampled bilinearly).
    depth_norm_m : float
        Fixed constant (metres) that depth is divided by at the network input.
    residual_scale_m : float
        Metres per unit of the depth head's output; the head predicts a residual on top
        of the raw depth where valid and of a coarse push-pull fill where not.
    sigma_unit_m, sigma_eps_m : float
        ``sigma = sigma_unit_m * softplus(u) + sigma_eps_m`` (metres); the head starts
        at ``sigma_init_m``.
    sigma_init_m : float
        Initial sigma (metres) of an untrained uncertainty head.
    image_width : int
        Width (pixels) the pipeline resizes frames to before the networks (aspect kept).
    multiple : int
        Height and width are padded to a multiple of this (the networks downsample 4x,
        the U-Nets 8x).
    """

    variant: str = "two_decoders"
    width: int = 16
    spectral_norm: bool = True
    normals_width: int = 12
    boundary_width: int = 12
    bc_width: int = 8
    normals_depth_slopes: bool = False
    aux_downsample: int = 1
    depth_norm_m: float = 10.0
    residual_scale_m: float = 1.0
    sigma_unit_m: float = 0.1
    sigma_eps_m: float = 1e-3
    sigma_init_m: float = 0.1
    image_width: int = 320
    multiple: int = 16

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.width < 2 or self.width % 2:
            raise ValueError(f"width must be an even number >= 2, got {self.width}")
        for name in ("normals_width", "boundary_width", "bc_width", "image_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.aux_downsample not in (1, 2, 4):
            raise ValueError(f"aux_downsample must be 1, 2 or 4, got {self.aux_downsample}")
        if self.multiple < 8 * self.aux_downsample or self.multiple % (8 * self.aux_downsample):
            raise ValueError(f"multiple must be a multiple of 8 * aux_downsample = {8 * self.aux_downsample}, "
                             f"got {self.multiple}")
        if self.multiple < 8 or self.multiple % 8:
            raise ValueError(f"multiple must be a multiple of 8, got {self.multiple}")
        if self.sigma_init_m <= self.sigma_eps_m:
            raise ValueError("sigma_init_m must exceed sigma_eps_m")
        for name in ("depth_norm_m", "residual_scale_m", "sigma_unit_m", "sigma_eps_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def architecture(self) -> dict:
        """The fields that fix the parameter shapes (compared when loading weights)."""
        structural = "two_decoders" if self.variant == "frozen" else self.variant
        return {
            "decoders": structural,
            "width": self.width,
            "spectral_norm": self.spectral_norm,
            "normals_width": self.normals_width,
            "boundary_width": self.boundary_width,
            "bc_width": self.bc_width,
            "normals_depth_slopes": self.normals_depth_slopes,
        }


@dataclass
class LossConfig:
    """Loss of DESIGN.md §2.3 plus the auxiliary networks' losses.

    Attributes
    ----------
    mode : str
        ``nll`` (Gaussian negative log-likelihood, the paper's), ``laplace``
        (Laplace negative log-likelihood of the log depth: heavy-tailed and relative,
        :func:`pdcmap.completion.loss.laplace_log_nll`; sigma keeps its meaning, the
        standard deviation in metres) or ``depth_only`` (squared error; trains a
        depth-only model for the ``frozen`` ablation).
    nll_beta : float
        beta-NLL weighting of the gradient that reaches the depth (0 = the paper's
        plain NLL; 0.5 lets hole pixels train the depth as much as valid ones; sigma
        always sees the plain NLL). See :func:`pdcmap.completion.loss.gaussian_nll`.
        Mode ``nll`` only.
    lambda_bc, lambda_ssim : float
        Weights of the boundary-consistency and SSIM terms [1, 1].
    edge_rel_threshold : float
        Relative depth step per pixel (Sobel magnitude / depth) that counts as a full
        edge in the boundary-consistency target (the target is clipped to [0, 1]).
    ssim_window : int
        SSIM window (pixels).
    boundary_class_weights : list of float
        Cross-entropy weights of none / occlusion / crease.
    lambda_teacher : float
        Weight of the teacher term (:func:`pdcmap.completion.loss.teacher_loss`) on
        samples that carry a teacher's depth and sigma (``pdcmap adapt``); others
        ignore it.
    """

    mode: str = "nll"
    nll_beta: float = 0.0
    lambda_bc: float = 1.0
    lambda_ssim: float = 1.0
    edge_rel_threshold: float = 0.05
    ssim_window: int = 11
    boundary_class_weights: list[float] = field(default_factory=lambda: [1.0, 8.0, 4.0])
    lambda_teacher: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in LOSS_MODES:
            raise ValueError(f"loss mode must be one of {LOSS_MODES}, got {self.mode!r}")
        if len(self.boundary_class_weights) != 3:
            raise ValueError("boundary_class_weights needs 3 values (none, occlusion, crease)")
        if self.lambda_bc < 0 or self.lambda_ssim < 0 or self.lambda_teacher < 0:
            raise ValueError("loss weights must be >= 0")
        if not 0.0 <= self.nll_beta <= 1.0:
            raise ValueError(f"nll_beta must be in [0, 1], got {self.nll_beta}")
        if self.nll_beta and self.mode != "nll":
            raise ValueError(f"nll_beta weights the Gaussian NLL (mode 'nll'); loss mode {self.mode!r} takes none")


@dataclass
class StageConfig:
    """One training stage (auxiliary networks, or the completion network).

    Attributes
    ----------
    epochs : int
        Passes over the training set (0 skips the stage).
    lr : float
        Peak learning rate of Adam.
    weight_decay : float
        Adam's (L2) weight decay [1e-3].
    schedule : str
        ``cosine`` (linear warm-up, then cosine decay to ``lr * min_lr_factor``) or
        ``constant``.
    warmup_steps : int
    min_lr_factor : float
    grad_clip : float
        Gradient-norm clip (0 = none).
    size : list of int
        Training crop ``[height, width]`` of this stage (empty = ``data.size``).
    """

    epochs: int = 1
    lr: float = 1e-3
    weight_decay: float = 1e-3
    schedule: str = "cosine"
    warmup_steps: int = 100
    min_lr_factor: float = 0.05
    grad_clip: float = 5.0
    size: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.size and (len(self.size) != 2 or min(self.size) < 8):
            raise ValueError(f"stage size must be [height, width] >= 8, got {self.size}")
        if self.epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")


@dataclass
class DataConfig:
    """Where training data come from.

    Attributes
    ----------
    root : str
        A ``pdcmap make-dataset`` folder (with ``train/``, ``val/``, ``test/``
        sub-folders of sequences); ignored where ``train`` / ``val`` are given.
    train, val : list of str
        Sequence folders, or folders of sequence folders (any pdcmap layout).
    size : list of int
        Training crop ``[height, width]`` (pixels, multiples of ``model.multiple``);
        frames are first scaled to ``model.image_width`` wide, then randomly cropped
        (or padded with invalid pixels).
    augment : bool
        Random crops and horizontal flips for training samples.
    max_train_frames, max_val_frames : int
        Use at most this many frames (evenly spread; 0 = all).
    workers : int
        DataLoader worker processes.
    """

    root: str = ""
    train: list[str] = field(default_factory=list)
    val: list[str] = field(default_factory=list)
    size: list[int] = field(default_factory=lambda: [256, 320])
    augment: bool = True
    max_train_frames: int = 0
    max_val_frames: int = 0
    workers: int = 0

    def __post_init__(self) -> None:
        if len(self.size) != 2 or min(self.size) < 8:
            raise ValueError(f"size must be [height, width] >= 8, got {self.size}")


@dataclass
class TrainConfig:
    """Everything ``pdcmap train`` needs.

    Attributes
    ----------
    out_dir : str
        Run folder: checkpoints (``last.pt``, ``best.pt``, ``model.pt``), ``log.csv``,
        TensorBoard events (``tb/``), the resolved ``config.yaml``.
    aux : StageConfig
        Normal and boundary networks, trained jointly first (skipped when ``aux_from``
        or ``init_from`` supplies them).
    completion : StageConfig
        Completion network (plus boundary-consistency module), trained on the auxiliary
        networks' predictions.
    finetune : StageConfig
        Optional second completion stage (e.g. full-size crops after small ones, with a
        fresh optimiser); 0 epochs by default.
    aux_from : str
        Checkpoint whose normal and boundary networks are used (frozen) instead of
        training the ``aux`` stage.
    init_from : str
        Depth-only checkpoint whose encoder and depth decoder initialise (and, for the
        ``frozen`` variant, stay frozen in) the completion network; its auxiliary
        networks are used too unless ``aux_from`` is set.
    batch_size : int
        Per process (DDP multiplies it by the number of processes).
    amp : str
        ``auto`` (bf16 autocast on CUDA with bf16 support and on CPUs with AMX or
        AVX512-BF16, else fp32), ``bf16`` or ``off``.
    channels_last : str
        ``auto`` (with bf16 autocast), ``on`` or ``off``.
    device : str
        ``auto``, ``cpu``, ``cuda``, ``cuda:N``.
    threads : int
        torch intra-op threads (0 = torch's default).
    checkpoint_every : int
        Optimiser steps between checkpoints (plus one at every epoch end).
    log_every : int
        Optimiser steps between training-loss log rows.
    select_metric : str
        Validation metric (lower is better) that picks the best completion epoch.
    tensorboard, progress : bool
    """

    out_dir: str = "runs/default"
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    aux: StageConfig = field(default_factory=lambda: StageConfig(epochs=2, lr=1e-3))
    completion: StageConfig = field(default_factory=lambda: StageConfig(epochs=10, lr=5e-4))
    finetune: StageConfig = field(default_factory=lambda: StageConfig(epochs=0, lr=2e-4))
    aux_from: str = ""
    init_from: str = ""
    batch_size: int = 4
    amp: str = "auto"
    channels_last: str = "auto"
    device: str = "auto"
    threads: int = 0
    checkpoint_every: int = 200
    log_every: int = 20
    select_metric: str = "hole_rmse"
    tensorboard: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.amp not in AMP_MODES:
            raise ValueError(f"amp must be one of {AMP_MODES}, got {self.amp!r}")
        if self.channels_last not in ("auto", "on", "off"):
            raise ValueError(f"channels_last must be auto/on/off, got {self.channels_last!r}")
        if self.checkpoint_every < 1 or self.log_every < 1:
            raise ValueError("checkpoint_every and log_every must be >= 1")
        for where, size in (("data.size", self.data.size), ("aux.size", self.aux.size),
                            ("completion.size", self.completion.size), ("finetune.size", self.finetune.size)):
            if any(s % self.model.multiple for s in size):
                raise ValueError(f"{where} {size} must be multiples of model.multiple={self.model.multiple}")
        if self.model.variant == "frozen" and not self.init_from:
            raise ValueError("the 'frozen' variant needs init_from (a depth-only checkpoint)")


def load_train_config(path: str | Path, overrides: dict | None = None) -> TrainConfig:
    """Load a :class:`TrainConfig` from YAML, optionally updating top-level keys.

    Relative paths in ``data``, ``aux_from`` and ``init_from`` are kept as written
    (they resolve against the working directory).

    Raises
    ------
    ConfigError
        Missing file, invalid YAML, unknown keys or invalid values.
    """
    cfg = load_yaml(TrainConfig, path)
    if overrides:
        values = to_dict(cfg)
        values.update(overrides)
        cfg = from_dict(TrainConfig, values, where=str(path))
    return cfg


def model_config_from_dict(values: dict) -> ModelConfig:
    """A :class:`ModelConfig` from its dictionary form (e.g. stored in a checkpoint)."""
    return from_dict(ModelConfig, values, where="model config")
