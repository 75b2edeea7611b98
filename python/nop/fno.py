"""Deprecated: `nop.fno` is `nop.operators.fno`, under its old path for one release (`nop._deprecated`)."""

from typing import TYPE_CHECKING

from nop._deprecated import alias

if TYPE_CHECKING:  # what a type checker sees at the old path: the new module's names
    from nop.operators.fno import *  # noqa: F403


alias(__name__, "nop.operators.fno")
