"""Deprecated: `nop.distributed` is `nop.dataset.distributed` (the Ray backend of `nop.rollouts`), under its old path for one
release (`nop._deprecated`)."""

from nop._deprecated import alias

alias(__name__, "nop.dataset.distributed")
