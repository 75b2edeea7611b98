"""`nop.plots`, the documented path of `nop.studies.plots` (the paper's four-panel figure of
`SimResult`s, and `save`)."""

from nop.studies.plots import figure, moving_average, save

__all__ = ["figure", "moving_average", "save"]
