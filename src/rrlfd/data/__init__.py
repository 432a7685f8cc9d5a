"""Demonstration datasets (HDF5 format, reader, writer) and the BC data pipeline (split, stats, augment).

The pipeline's torch modules (``augment``, ``bc_dataset``, ``stats``) load on first use of one of their names
(PEP 562), so that the dataset commands start without torch.
"""

from typing import Any

from rrlfd.data.collect import CollectConfig, CollectionError, CollectSummary, collect_demos
from rrlfd.data.export import ExportSummary, MinariExportConfig, export_minari
from rrlfd.data.hdf5 import FORMAT_VERSION, DatasetInfo, DatasetReader, EpisodeData, open_dataset
from rrlfd.data.hdf5_writer import DatasetWriter
from rrlfd.data.ingest import (
    HandDapgDemo,
    HandDapgIngestConfig,
    IngestSummary,
    ingest_hand_dapg,
    load_hand_dapg_demos,
    recorded_goal_flags,
)
from rrlfd.data.ingest_minari import MinariIngestConfig, ingest_minari, load_minari_dataset
from rrlfd.data.recorder import EpisodeRecorder
from rrlfd.data.split import DataSplit, make_split
from rrlfd.data.targets import (
    GRIP_CLOSE,
    GRIP_OPEN,
    continuous_dims,
    early_closing,
    gripper_labels,
    offset_indices,
)

__all__ = [
    "FORMAT_VERSION",
    "GRIP_CLOSE",
    "GRIP_OPEN",
    "ArrayStats",
    "AugmentParams",
    "BCDataConfig",
    "BCDataset",
    "DataSplit",
    "DatasetInfo",
    "DatasetReader",
    "DatasetWriter",
    "DemoArrays",
    "EpisodeData",
    "NormStats",
    "Normalizer",
    "SeededSampler",
    "augment_frames",
    "center_crop",
    "channels_per_frame",
    "compute_bc_stats",
    "compute_norm_stats",
    "continuous_dims",
    "crop_margin",
    "draw_augment_params",
    "early_closing",
    "fuse_frames",
    "gripper_labels",
    "make_bc_dataloaders",
    "make_split",
    "offset_indices",
    "open_dataset",
    "preprocess_frames",
    "scale_to_unit",
    "stack_indices",
]

# Collection, ingestion and export (issue 7, second half).
__all__ += [
    "CollectConfig",
    "CollectSummary",
    "CollectionError",
    "EpisodeRecorder",
    "ExportSummary",
    "HandDapgDemo",
    "HandDapgIngestConfig",
    "IngestSummary",
    "MinariExportConfig",
    "MinariIngestConfig",
    "collect_demos",
    "export_minari",
    "ingest_hand_dapg",
    "ingest_minari",
    "load_hand_dapg_demos",
    "load_minari_dataset",
    "recorded_goal_flags",
]


_AUGMENT = (
    "AugmentParams",
    "augment_frames",
    "center_crop",
    "channels_per_frame",
    "crop_margin",
    "draw_augment_params",
    "fuse_frames",
    "preprocess_frames",
    "scale_to_unit",
    "stack_indices",
)
_BC_DATASET = (
    "BCDataConfig",
    "BCDataset",
    "DemoArrays",
    "SeededSampler",
    "compute_bc_stats",
    "make_bc_dataloaders",
)
_STATS = ("ArrayStats", "Normalizer", "NormStats", "compute_norm_stats")  # fmt: skip


def __getattr__(name: str) -> Any:
    """Import the torch-using pipeline modules on first use of one of their names."""
    if name in _AUGMENT:
        from rrlfd.data import augment as module
    elif name in _BC_DATASET:
        from rrlfd.data import bc_dataset as module
    elif name in _STATS:
        from rrlfd.data import stats as module
    else:
        raise AttributeError(f"module 'rrlfd.data' has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value
    return value
