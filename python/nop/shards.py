"""Deprecated: `nop.shards` is `nop.dataset.shards` (the sharded-dataset format), under its old path for one
release (`nop._deprecated`)."""

from typing import TYPE_CHECKING

from nop._deprecated import alias

if TYPE_CHECKING:  # what a type checker sees at the old path: the new module's names
    from nop.dataset.shards import *  # noqa: F403


alias(__name__, "nop.dataset.shards")
