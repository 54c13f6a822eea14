"""Where the completions of a sequence's frames come from.

A :class:`CompletionSource` gives the completed depth and network sigma of frame
``index`` of one sequence. There are two kinds: a completion method
(:class:`~pdcmap.completion.methods.Completer`, the network or a classical baseline)
run on each frame as it comes (:class:`MethodCompletion`, with
:class:`PipelineCompletion` and :class:`BaselineCompletion` to build one), and a folder
written earlier by ``pdcmap complete`` (:class:`CompletedFolder`).
:class:`CachedCompletion` lets several maps of one frame share one completion.
:class:`BeyondRangeSource` gives the beyond-range classifier's probability of a frame's
pixels, for the fusion's range floor (:func:`beyond_range_source` loads one);
:class:`StoredBeyondRange` reads the probabilities a ``pdcmap complete`` folder holds, so
that a map built from the folder runs no network at all.

:func:`completion_source` is the one place where the command line's choices
(``--completion DIR``, ``--method NAME``, ``--checkpoint PATH``) become a source: the
mapping commands call it, and the commands that have no ``--completion`` (``pdcmap
complete``, ``eval-completion``, ``show``) call its method half,
:func:`completion_method`. The rules for names and checkpoints are those of
:func:`pdcmap.completion.methods.load_method`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdcmap.completion.calibration import Calibration
from pdcmap.completion.completed_io import read_completion
from pdcmap.completion.methods import Completer, check_completion_shape, complete_frame, load_method
from pdcmap.completion.names import HYBRID, NETWORK, RESIDUAL
from pdcmap.data.frame import Frame, Sequence
from pdcmap.errors import CheckpointError, ConfigError, DataError

#: The error for a command given more than one of its completion sources.
ONE_SOURCE_ONLY = "give only one of --completion, --checkpoint and --method"


class CompletionSource:
    """Completed depth and network sigma for the frames of one sequence.

    Subclasses implement :meth:`complete`; :meth:`check` validates the source against
    the sequence before any work starts. Any object with these three members serves
    (tests use an oracle that returns the ground truth).
    """

    #: Short description stored in checkpoints (a resumed run must use the same source).
    description: str = "completion"

    def check(self, sequence: Sequence) -> None:  # pragma: no cover - trivial default
        """Raise :class:`~pdcmap.errors.DataError` if the source cannot serve ``sequence``."""

    def complete(self, index: int, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """``(depth (H, W) float32 m, sigma (H, W) float32 m)`` for frame ``index``."""
        raise NotImplementedError


class CompletedFolder(CompletionSource):
    """Completions written by ``pdcmap complete`` (see :mod:`pdcmap.completion.completed_io`).

    Parameters
    ----------
    path : str or Path
        The completion folder (``completion.yaml``, ``depth_completed.txt``,
        ``sigma.txt`` and the PNGs).

    Raises
    ------
    DataError
        If the folder is not a finished completion.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._completed = read_completion(self.path)
        self.description = f"folder:{self.path.resolve()}"

    def beyond_range_for(self, record: dict[str, str]) -> "StoredBeyondRange | None":
        """The folder's beyond-range probabilities if the classifier of ``record``
        (:func:`beyond_range_record`) wrote them, else None (none written, or by
        another classifier: the caller runs its own)."""
        mine = self._completed.beyond_range
        if not isinstance(mine, dict) or mine.get("sha256") != record.get("sha256"):
            return None
        return StoredBeyondRange(self._completed, f"beyond-range:{record.get('classifier')}")

    def __len__(self) -> int:
        return len(self._completed)

    def check(self, sequence: Sequence) -> None:
        """Same resolution as ``sequence`` and its frames' timestamps in its first
        frames (a completion of a whole sequence serves the first N frames of it), else
        DataError (:meth:`~pdcmap.completion.completed_io.CompletionSequence.check_covers`)."""
        self._completed.check_covers(sequence)

    def complete(self, index: int, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``index``'s completion; a :class:`~pdcmap.errors.DataError` if
        ``frame`` is not the frame it was made from
        (:meth:`~pdcmap.completion.completed_io.CompletionSequence.check_source`)."""
        self._completed.check_source(index, frame)
        depth, sigma = self._completed.load_completion(index)
        depth = np.asarray(depth, dtype=np.float32)
        sigma = np.asarray(sigma, dtype=np.float32)
        check_completion_shape(depth, sigma, frame.depth.shape, self.path, index)
        return depth, sigma


class MethodCompletion(CompletionSource):
    """Completes each frame on the fly with a completion method.

    Parameters
    ----------
    completer : Completer
        Anything with ``complete(rgb, depth) -> (depth, sigma)`` (a
        :class:`~pdcmap.completion.pipeline.CompletionPipeline` or a baseline).
    description : str
        Identifies the method in checkpoints (e.g. the checkpoint path).

    Attributes
    ----------
    method : str
        ``"network"`` or the baseline's name (what ``completion.yaml`` records).
    checkpoint : str or None
        The network's checkpoint (an absolute path, or ``"default"`` for the shipped
        model); None for a baseline.
    """

    method: str = NETWORK
    checkpoint: str | None = None

    def __init__(self, completer: Completer, description: str = "method"):
        self.completer = completer
        self.description = description

    def complete(self, index: int, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        depth, sigma = complete_frame(self.completer, frame.rgb, frame.depth, frame.intrinsics, frame.T_WC,
                                      self.description)
        depth, sigma = np.asarray(depth, dtype=np.float32), np.asarray(sigma, dtype=np.float32)
        check_completion_shape(depth, sigma, frame.depth.shape, self.description, index)
        return depth, sigma


class PipelineCompletion(MethodCompletion):
    """Completes each frame with the network (a :class:`CompletionPipeline`).

    Parameters
    ----------
    pipeline : CompletionPipeline
        Anything with ``complete(rgb, depth) -> (depth, sigma)``.
    description : str
        Identifies the model in checkpoints (e.g. the checkpoint path).
    """

    def __init__(self, pipeline: Completer, description: str = "pipeline"):
        super().__init__(pipeline, description)
        self.pipeline = pipeline
        self._shares_range = False
        self._frame: Frame | None = None
        self._probability: np.ndarray | None = None

    def complete(self, index: int, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        if not self._shares_range:
            return super().complete(index, frame)
        # One pass for the completion and the classifier (beyond_range_for).
        depth, sigma, p = self.pipeline.complete_batch_with_beyond_range([frame.rgb], [frame.depth])[0]
        check_completion_shape(depth, sigma, frame.depth.shape, self.description, index)
        self._frame, self._probability = frame, p
        return depth, sigma

    def beyond_range_for(self, record: dict[str, str]) -> "BeyondRangeSource | None":
        """The classifier of ``record`` (:func:`beyond_range_record`) on this network's
        own pipeline, so that each frame's completion and probability come from one pass;
        None when the classifier belongs to another model (or the network is an exported
        one): the caller runs it on its own."""
        checkpoint = None if self.checkpoint in (None, "default") else self.checkpoint
        try:
            source = beyond_range_source(record["classifier"], checkpoint, pipeline=self.pipeline)
        except (CheckpointError, ValueError, AttributeError):
            return None
        source.shared_with = self
        self._shares_range = True
        return source

    def shared_probability(self, frame: Frame) -> np.ndarray | None:
        """The probability computed with the completion of ``frame``, if it was the last
        frame completed."""
        return self._probability if self._shares_range and self._frame is frame else None

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None, calibrated: bool = True,
                        calibration: Calibration | None = None) -> "PipelineCompletion":
        """Load a model (None = the shipped default model), with its sigma calibration
        if it has one and ``calibrated``, or with ``calibration``."""
        checkpoint = str(Path(path).resolve()) if path else "default"
        source = cls(load_method(NETWORK, path, calibrated=calibrated, calibration=calibration),
                     description=f"model:{checkpoint}")
        source.checkpoint = checkpoint
        return source


class BaselineCompletion(MethodCompletion):
    """Completes each frame with a method that needs no checkpoint: a classical baseline
    (``ipbasic``, ``nearest`` or ``telea``) of :mod:`pdcmap.completion.baselines`, with
    its heuristic uncertainty as sigma, or ``geometry``
    (:mod:`pdcmap.completion.geometric`).

    Raises
    ------
    ConfigError
        For ``"network"`` or an unknown name.
    """

    def __init__(self, method: str = "ipbasic"):
        if method.strip().lower() == NETWORK:
            raise ConfigError("the network is not a baseline; give a checkpoint instead")
        super().__init__(load_method(method), description=f"baseline:{method}")
        self.method = method.strip().lower()


class CachedCompletion(CompletionSource):
    """Wraps a source so several tracks of one frame share a single completion."""

    def __init__(self, source: CompletionSource):
        self.source = source
        self.description = source.description
        self._key: int | None = None
        self._value: tuple[np.ndarray, np.ndarray] | None = None

    def check(self, sequence: Sequence) -> None:
        self.source.check(sequence)

    def complete(self, index: int, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        if self._key != index:
            self._value = self.source.complete(index, frame)
            self._key = index
        assert self._value is not None
        return self._value


class BeyondRangeSource:
    """The beyond-range probability of each frame of a sequence
    (:mod:`pdcmap.completion.beyond_range`), for the fusion's range floor; the last frame
    is cached (the same frame object), so that several maps of one frame share one pass
    of the network.

    Parameters
    ----------
    pipeline : CompletionPipeline
        With a beyond-range classifier attached (``beyond_range_probability``).
    description : str
        Identifies the classifier in checkpoints.
    record : dict, optional
        :func:`beyond_range_record` of the classifier.
    shared_with : PipelineCompletion, optional
        A completion on the same pipeline whose pass already gave the frame's
        probability (:meth:`PipelineCompletion.beyond_range_for`).
    """

    def __init__(self, pipeline, description: str = "beyond-range", record: dict[str, str] | None = None,
                 shared_with: "PipelineCompletion | None" = None):
        self.pipeline = pipeline
        self.description = description
        #: What a completion folder stores of the classifier (:func:`beyond_range_record`).
        self.record = record
        self.shared_with = shared_with
        self._frame: Frame | None = None
        self._value: np.ndarray | None = None

    def probability(self, index: int, frame: Frame) -> np.ndarray:
        """``(H, W) float32``: the probability that each pixel's surface lies beyond the
        sensor's range (meaningful on hole pixels)."""
        if self._frame is not frame:
            shared = self.shared_with.shared_probability(frame) if self.shared_with is not None else None
            if shared is None:
                shared = self.pipeline.beyond_range_probability(frame.rgb, frame.depth)
            self._value = np.asarray(shared, np.float32)
            self._frame = frame
        assert self._value is not None
        return self._value


class StoredBeyondRange:
    """The beyond-range probabilities of a completion folder's frames (written by
    ``pdcmap complete``; :meth:`CompletedFolder.beyond_range_for` gives one): what
    :class:`BeyondRangeSource` computes, read from disk.

    Parameters
    ----------
    completed : CompletionSequence
        The folder, read back (:func:`~pdcmap.completion.completed_io.read_completion`).
    description : str
        Identifies the classifier in checkpoints (the same as its live source's).
    """

    def __init__(self, completed, description: str = "beyond-range"):
        self.completed = completed
        self.description = description
        self._frame: Frame | None = None
        self._value: np.ndarray | None = None

    def probability(self, index: int, frame: Frame) -> np.ndarray:
        """``(H, W) float32`` probability of frame ``index`` (see :class:`BeyondRangeSource`);
        the last frame's is kept, so that the maps of a frame read the image once.

        Raises
        ------
        DataError
            A missing, damaged or wrongly sized image.
        """
        if self._frame is frame and self._value is not None:
            return self._value
        p = self.completed.load_beyond_range(index)
        if p is None or p.shape != np.shape(frame.depth):
            raise DataError(self.completed.path, f"frame {index}: the stored beyond-range probability is "
                                                 f"{None if p is None else p.shape}, the frame "
                                                 f"{np.shape(frame.depth)}")
        self._frame, self._value = frame, p
        return p


def beyond_range_record(classifier: str | Path = "default") -> dict[str, str]:
    """``{"classifier": name, "sha256": digest}`` of a classifier file (``"default"``:
    the shipped one): what a completion folder records of the classifier that wrote its
    probabilities, and what a map compares before reading them.

    Raises
    ------
    CheckpointError
        The file is missing.
    """
    from pdcmap.completion.calibration import file_sha256
    from pdcmap.completion.model_files import beyond_range_file

    path = beyond_range_file(classifier)
    if not path.is_file():
        raise CheckpointError(path, "beyond-range classifier file not found; train one with `pdcmap train-range "
                                    "--config pdcmap/configs/beyond_range.yaml`, or map without the range floor "
                                    "(--no-range-floor; FusionConfig(range_floor=False))")
    where = str(Path(classifier).resolve()) if str(classifier).strip().lower() != "default" else "default"
    return {"classifier": where, "sha256": file_sha256(path)}


def beyond_range_source(classifier: str | Path = "default", checkpoint: str | Path | None = None,
                        pipeline=None) -> BeyondRangeSource:
    """The beyond-range classifier ``classifier`` (``"default"``: the shipped one) on the
    model ``checkpoint`` (None or "": the shipped model), as a :class:`BeyondRangeSource`.

    Raises
    ------
    CheckpointError
        A missing, truncated or foreign file, or a classifier of another model.

    With ``pipeline`` (a :class:`~pdcmap.completion.pipeline.CompletionPipeline` of
    ``checkpoint``), the classifier is attached to it instead of to a pipeline of its
    own, so that one pass gives the completion and the probability
    (``complete_batch_with_beyond_range``).
    """
    from pdcmap.completion.pipeline import CompletionPipeline

    record = beyond_range_record(classifier)
    checkpoint = checkpoint or None
    if pipeline is None:
        pipeline = CompletionPipeline.from_checkpoint(checkpoint, calibrated=False, beyond_range=classifier)
    else:
        from pdcmap.completion.model_files import beyond_range_file

        pipeline.attach_beyond_range(beyond_range_file(classifier), checkpoint)
    return BeyondRangeSource(pipeline, description=f"beyond-range:{record['classifier']}", record=record)


def completion_beyond_range(completer: Completer, classifier: str | Path = "default",
                            checkpoint: str | Path | None = None) -> BeyondRangeSource:
    """The beyond-range classifier whose probabilities ``pdcmap complete`` writes beside
    the completions of ``completer``.

    On the completion network's own pipeline (one pass gives both) when the classifier
    belongs to its model ``checkpoint`` (None: the shipped model); else on a pipeline of
    its own, the shipped model's, as the fusion runs it (``FusionConfig.range_classifier``).

    Raises
    ------
    CheckpointError
        A missing, truncated or foreign classifier file.
    """
    from pdcmap.completion.pipeline import CompletionPipeline

    if isinstance(completer, CompletionPipeline) and completer.range_head is None:
        try:
            return beyond_range_source(classifier, checkpoint, pipeline=completer)
        except (CheckpointError, ValueError):
            pass  # a classifier of another model, or an exported network: it runs on its own
    return beyond_range_source(classifier)


def completion_method(method: str = NETWORK, checkpoint: str | Path | None = None,
                      calibrated: bool = True, calibration: Calibration | None = None) -> MethodCompletion:
    """The completion method a command asked for, as a source (``completion_source``
    without a folder; the commands without ``--completion`` call this).

    Parameters
    ----------
    method : str
        ``"network"``, ``"geometry"``, ``"hybrid"`` (geometry and the network per pixel),
        ``"residual"`` (geometry corrected by a residual model) or a classical baseline (``"ipbasic"``, ``"nearest"``, ``"telea"``).
    checkpoint : str or Path, optional
        The network's checkpoint, or the residual model (default: the shipped model); not
        with a method without a network.
    calibrated : bool
        The network with its checkpoint's sigma calibration, if it has one.
    calibration : Calibration, optional
        The network with this calibration instead (network only).

    Raises
    ------
    ConfigError
        A baseline with a checkpoint, or an unknown method.
    CheckpointError
        A missing, truncated or incompatible checkpoint.
    """
    key = method.strip().lower()
    if key == NETWORK:
        return PipelineCompletion.from_checkpoint(checkpoint, calibrated=calibrated, calibration=calibration)
    if key == HYBRID:  # the geometry method and the network (of ``checkpoint``)
        where = str(Path(checkpoint).resolve()) if checkpoint else "default"
        source = MethodCompletion(load_method(HYBRID, checkpoint, calibrated=calibrated, calibration=calibration),
                                  description=f"hybrid:{where}")
        source.method, source.checkpoint = HYBRID, where
        return source
    if key == RESIDUAL:  # the geometry method corrected by a residual model (of ``checkpoint``)
        where = str(Path(checkpoint).resolve()) if checkpoint else "default"
        if calibration is not None:
            load_method(RESIDUAL, checkpoint, calibration=calibration)  # raises: the network's only
        source = MethodCompletion(load_method(RESIDUAL, checkpoint), description=f"residual:{where}")
        source.method, source.checkpoint = RESIDUAL, where
        return source
    if checkpoint is not None or calibration is not None:
        load_method(method, checkpoint, calibration=calibration)  # raises: these go with the network only
    return BaselineCompletion(method)


def completion_source(completion_dir: str | Path | None = None, checkpoint: str | Path | None = None,
                      method: str | None = None, needed: bool = True) -> CompletionSource | None:
    """The completion source a command asked for.

    Parameters
    ----------
    completion_dir : str or Path, optional
        A folder written by ``pdcmap complete``; excludes ``checkpoint`` and ``method``.
    checkpoint : str or Path, optional
        The network's checkpoint (default: the shipped model).
    method : str, optional
        ``"network"`` or a classical baseline (``"ipbasic"``, ``"nearest"``, ``"telea"``); a baseline
        excludes ``checkpoint``. Default: the network.
    needed : bool
        With nothing asked for, the shipped model when True, else None.

    Returns
    -------
    CompletionSource or None
        A :class:`CompletedFolder`, or :func:`completion_method`'s
        :class:`PipelineCompletion` or :class:`BaselineCompletion`.

    Raises
    ------
    ConfigError
        A folder with a method or checkpoint, a baseline with a checkpoint, or an
        unknown method.
    """
    if completion_dir is not None:
        if checkpoint is not None or method is not None:
            raise ConfigError(ONE_SOURCE_ONLY)
        return CompletedFolder(completion_dir)
    if method is None:
        if checkpoint is None and not needed:
            return None
        method = NETWORK
    return completion_method(method, checkpoint)
