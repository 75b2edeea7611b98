"""`nop.rollouts` and `nop.Dataset`: training pairs for the neural predictors, in four parts,
each name re-exported here (``nop.dataset.fresh_pairs``, ``nop.dataset.ARRAYS``, ...):

* `nop.dataset.format`: the ``.npz`` file format (``nop-dataset/1``, its one definition),
  `Dataset` (load, save, validate, to_torch) and the robot or system a file records;
* `nop.dataset.generate`: `rollouts` and `fresh_pairs`, and the metadata every dataset records;
* `nop.dataset.shards`: the sharded format (``nop-shards/1``): shards, manifest, resumable
  runs, `ShardedDataset`;
* `nop.dataset.distributed`: the Ray backend;
* `nop.dataset.logged`: Case 2 pairs from a logged run of the loop (the states it visited,
  labelled with the plant's true futures), what DAgger aggregates (`nop.train.dagger`).
"""

from __future__ import annotations

from nop.dataset.format import ARRAYS as ARRAYS
from nop.dataset.format import FORMAT as FORMAT
from nop.dataset.format import OPTIONAL_ARRAYS as OPTIONAL_ARRAYS
from nop.dataset.format import Dataset as Dataset
from nop.dataset.format import RolloutOptions as RolloutOptions
from nop.dataset.format import concatenate as concatenate
from nop.dataset.format import npz_bytes as npz_bytes
from nop.dataset.format import robot_for as robot_for
from nop.dataset.format import system_for as system_for
from nop.dataset.generate import _metadata as _metadata
from nop.dataset.generate import default_data_config as default_data_config
from nop.dataset.generate import fresh_pairs as fresh_pairs
from nop.dataset.generate import rollouts as rollouts
from nop.dataset.shards import ShardedDataset as ShardedDataset
from nop.dataset.shards import run_identity as run_identity
from nop.dataset.shards import shard_layout as shard_layout
from nop.dataset.shards import shard_ranges as shard_ranges
