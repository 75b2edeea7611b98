"""Deprecated: `nop.plots` is `nop.studies.plots` (the paper's four-panel figure of `SimResult`s,
and `save`), under its old path for one release (`nop._deprecated`)."""

from nop._deprecated import alias

alias(__name__, "nop.studies.plots")
