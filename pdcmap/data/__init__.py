"""RGB-D data: frames, sequence readers and writers, procedural scenes, sensor model."""

from pdcmap.data.frame import Frame, InMemorySequence, Intrinsics, Sequence, validate_pose

__all__ = ["Frame", "Intrinsics", "Sequence", "InMemorySequence", "validate_pose"]
