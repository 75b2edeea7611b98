"""Committed artefacts are portable: no tracked text file holds an absolute path of the
machine that wrote it (a user's clone has none of them), and the docs collector makes
paths portable before it commits a command's JSON."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# A home, a user folder or a workspace root, not preceded by a path character.
ABSOLUTE = re.compile(r"(?<![\w.~-])/(?:home|Users|work|root)/[\w.-]+")


def test_no_tracked_text_file_holds_an_absolute_path_of_a_machine():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: there are no tracked files to check")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    found = []
    for name in filter(None, files):
        path = ROOT / name.decode()
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary (ONNX, the extension): their metadata is stripped at export
        text = data.decode("utf-8", errors="replace")
        found += [f"{name.decode()}: {m.group(0)}" for m in ABSOLUTE.finditer(text)]
        if str(ROOT) in text:
            found.append(f"{name.decode()}: {ROOT}")
    assert not found, found


def test_the_collector_makes_paths_portable():
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import docs_results
    finally:
        sys.path.pop(0)
    data = {
        "notes": [f"P̂ from {ROOT}/python/nop/models/xarm6_case2.onnx (1 thread)"],
        "onnxruntime": {"library": "/opt/venv/lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.1"},
        "n": 3,
    }
    out = docs_results.portable(data)
    assert out["notes"] == ["P̂ from python/nop/models/xarm6_case2.onnx (1 thread)"]
    assert out["onnxruntime"]["library"] == "site-packages/onnxruntime/capi/libonnxruntime.so.1"
    assert out["n"] == 3


def test_every_results_figure_is_drawn_from_its_committed_json() -> None:
    """Issue 40: a figure can never be older than its data. Each results figure records the
    digest of the JSON it was drawn from (`make docs-results` redraws them all); editing or
    re-running a study's JSON without redrawing its figure fails here."""
    import importlib.util

    from nop.studies import plots

    spec = importlib.util.spec_from_file_location("docs_results_figures", ROOT / "scripts" / "docs_results.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    # The demo's figure is `nop demo`'s own (its trajectories are not in the JSON), stamped by `--collect`.
    pairs = [(name, f"{name}.png") for name in module.FIGURES] + [("demo", "demo-figure.png")]
    for name, png in pairs:
        data, figure = ROOT / "docs" / "results" / "data" / f"{name}.json", ROOT / "docs" / png
        recorded = plots.figure_source(figure)
        assert recorded == plots.source_digest(data.read_bytes()), (
            f"docs/{png} is not drawn from docs/results/data/{name}.json (it records {recorded}): run make docs-results"
        )
