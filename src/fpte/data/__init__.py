"""Dataset schema, resumable zarr shards, and readers / torch datasets for training.

Writing: :class:`ShardWriter` (one per worker) appends :class:`SceneRecord` +
:class:`AttemptRecord` rows. Reading: :func:`open_dataset`, :class:`GraspDataset`,
:class:`GraspIterableDataset`. The torch-based names are imported lazily, so a generation
worker that only writes does not import torch through this package.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from fpte.data.schema import (
    ATTEMPT_FIELDS,
    SCENE_FIELDS,
    SCHEMA_VERSION,
    AttemptRecord,
    DatasetMeta,
    Field,
    SceneRecord,
)
from fpte.data.shards import ShardReader, ShardWriter, list_shards, shard_path

if TYPE_CHECKING:
    from fpte.data.dataset import (
        DatasetInfo,
        DatasetReader,
        GraspDataset,
        GraspIterableDataset,
        GraspSample,
        ObjectStats,
        grasp_vectors,
        open_dataset,
    )

_LAZY = {
    "DatasetInfo",
    "DatasetReader",
    "GraspDataset",
    "GraspIterableDataset",
    "GraspSample",
    "ObjectStats",
    "grasp_vectors",
    "open_dataset",
}

__all__ = [
    "ATTEMPT_FIELDS",
    "SCENE_FIELDS",
    "SCHEMA_VERSION",
    "AttemptRecord",
    "DatasetInfo",
    "DatasetMeta",
    "DatasetReader",
    "Field",
    "GraspDataset",
    "GraspIterableDataset",
    "GraspSample",
    "ObjectStats",
    "SceneRecord",
    "ShardReader",
    "ShardWriter",
    "grasp_vectors",
    "list_shards",
    "open_dataset",
    "shard_path",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from fpte.data import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'fpte.data' has no attribute {name!r}")
