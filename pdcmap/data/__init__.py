"""RGB-D data: frames, sequence readers and writers, procedural scenes, sensor model,
and hiding real depth (:mod:`pdcmap.data.hide`)."""

from pdcmap.data.frame import Frame, InMemorySequence, Intrinsics, Sequence, validate_pose
from pdcmap.data.imageio import DataWarning
from pdcmap.data.interiornet import InteriorNetSequence, read_interiornet
from pdcmap.data.layout import LayoutSequence, LayoutWriter, read_layout, write_layout
from pdcmap.data.matterport import MatterportSequence, read_matterport
from pdcmap.data.open import detect_kind, open_sequence
from pdcmap.data.rosbag import RosbagSequence, read_rosbag
from pdcmap.data.summary import SequenceSummary, summarize
from pdcmap.data.tum import TumSequence, read_tum

__all__ = [
    "Frame", "Intrinsics", "Sequence", "InMemorySequence", "validate_pose",
    "DataWarning",
    "open_sequence", "detect_kind",
    "LayoutWriter", "LayoutSequence", "read_layout", "write_layout",
    "TumSequence", "read_tum",
    "RosbagSequence", "read_rosbag",
    "InteriorNetSequence", "read_interiornet",
    "MatterportSequence", "read_matterport",
    "SequenceSummary", "summarize",
]
