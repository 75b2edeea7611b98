"""The deprecated module paths (`nop._deprecated`): each is the new module itself, and importing
it warns once with the new path."""

from __future__ import annotations

import importlib
import sys

import pytest

ALIASES = {
    "nop.shards": "nop.dataset.shards",
    "nop.distributed": "nop.dataset.distributed",
    "nop.plots": "nop.studies.plots",
    **{f"nop.{m}": f"nop.operators.{m}" for m in ("fno", "fno_inference", "deeponet", "residual", "cost", "export")},
    **{f"nop.{m}": f"nop.adapters.{m}" for m in ("gym", "ros", "mujoco_plant")},
}
NEEDS = {"nop.operators": "torch", "nop.adapters.gym": "gymnasium"}


@pytest.mark.parametrize(("old", "new"), sorted(ALIASES.items()))
def test_a_deprecated_path_warns_and_is_the_new_module(old, new, monkeypatch):
    for prefix, package in NEEDS.items():
        if new.startswith(prefix) and not new.endswith(("cost", "export")):
            pytest.importorskip(package)
    target = importlib.import_module(new)
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=f"{old} is deprecated: import {new} instead"):
        module = importlib.import_module(old)
    assert module is target and sys.modules[old] is target
    # `from OLD import NAME` gives the new module's object.
    name = next(n for n in vars(target) if not n.startswith("_") and callable(getattr(target, n)))
    assert getattr(importlib.import_module(old), name) is getattr(target, name)


def test_the_package_imports_no_deprecated_path():
    """`import nop` (and its subpackages) warns about nothing of its own."""
    import subprocess

    code = (
        "import warnings; warnings.filterwarnings('error', message=r'nop\\..* is deprecated');"
        "import nop, nop.dataset, nop.studies, nop.train, nop.cli, nop.studies.mismatch, nop.operators, nop.adapters"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
