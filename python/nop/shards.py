"""`nop.shards`, the documented path of `nop.dataset.shards` (the sharded-dataset format)."""

from nop.dataset.shards import FORMAT as FORMAT
from nop.dataset.shards import LOCK as LOCK
from nop.dataset.shards import MANIFEST as MANIFEST
from nop.dataset.shards import RUN as RUN
from nop.dataset.shards import RUN_FORMAT as RUN_FORMAT
from nop.dataset.shards import VOLATILE as VOLATILE
from nop.dataset.shards import ShardedDataset as ShardedDataset
from nop.dataset.shards import ShardWriter as ShardWriter
from nop.dataset.shards import manifest_digest as manifest_digest
from nop.dataset.shards import record_name as record_name
from nop.dataset.shards import run_identity as run_identity
from nop.dataset.shards import sha256_bytes as sha256_bytes
from nop.dataset.shards import shard_layout as shard_layout
from nop.dataset.shards import shard_metadata as shard_metadata
from nop.dataset.shards import shard_name as shard_name
from nop.dataset.shards import shard_ranges as shard_ranges
