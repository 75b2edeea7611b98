"""Deprecated: `nop.shards` is `nop.dataset.shards` (the sharded-dataset format), under its old path for one
release (`nop._deprecated`)."""

from nop._deprecated import alias

alias(__name__, "nop.dataset.shards")
