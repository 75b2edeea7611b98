"""Deprecated: `nop.export` is `nop.operators.export`, under its old path for one release (`nop._deprecated`)."""

from typing import TYPE_CHECKING

from nop._deprecated import alias

if TYPE_CHECKING:  # what a type checker sees at the old path: the new module's names
    from nop.operators.export import *  # noqa: F403


alias(__name__, "nop.operators.export")
