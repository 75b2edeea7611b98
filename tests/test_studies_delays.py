"""`nop delays --quick` end to end: files, the JSON's structure, and what holds by construction
(the loop told the truth does not diverge; told 0.2 s with a true 0.2 s is its own known loop)."""

import json

import numpy as np

from nop.cli import main
from nop.studies import delays


def test_delays_quick_writes_table_json_and_plot(tmp_path):
    assert main(["delays", "--quick", "--out", str(tmp_path)]) == 0
    for ext in ("md", "json", "png", "pdf"):
        assert (tmp_path / f"delays.{ext}").stat().st_size > 0
    result = json.loads((tmp_path / "delays.json").read_text())
    assert result["study"] == "delays" and result["quick"] is True
    assert result["seeds"] == [0] and result["duration"] == 8.0 and result["delay_range"] == [0.05, 0.5]
    assert result["provenance"]["git_commit"] and result["config"]["delay"] == 0.2
    for key in ("summary", "targets", "per_input", "drift", "drift_summary", "ratio_sweep", "margin"):
        assert result[key], key
    for t in result["summary"]:
        assert set(t) == {"target", "scope", "worst", "unit", "met"} and isinstance(t["met"], bool)
    # The loop that knows the delay never diverges, constant or per input.
    assert [c["truth"] for c in result["targets"]] == list(delays.QUICK["truths"])
    for c in result["targets"] + result["per_input"]:
        assert c["known"]["diverged"] is False and c["known"]["rms_tracking_error"] > 0
        assert "max_estimate_error" in c["estimating"] or c["estimating"]["diverged"]
    assert len(result["per_input"][0]["truths"]) == 6
    assert {c["kind"] for c in result["drift"]} == {"random_walk", "jitter"}
    assert all(c["given"]["diverged"] is False for c in result["drift"])
    # Told the truth, the told-only loop is the known loop (one run, ratio 1).
    row = next(r for r in result["ratio_sweep"] if r["truth"] == 0.2)
    assert row["numerical"]["told_ratio"] == 1.0 and row["numerical"]["known"] == row["numerical"]["told"]
    point = next(p for p in result["margin"]["points"] if p["truth"] == 0.2)
    assert point["divergences"] == 0 and point["worst_ratio"] == 1.0
    assert result["margin"]["no_divergence"][0] <= 0.2 <= result["margin"]["no_divergence"][1]
    # The results page renders the JSON read back (its nulls) as the command wrote the table.
    written = (tmp_path / "delays.md").read_text()
    assert written == delays.answer(result) + "\n\n" + delays.format_table(result) + "\n"
    assert "**Targets**" in written and "margin" in written


def test_traces_are_seeded_and_bounded():
    walk = delays.random_walk_trace(3)
    assert np.array_equal(walk, delays.random_walk_trace(3)) and not np.array_equal(walk, delays.random_walk_trace(4))
    assert walk[:, 1].min() >= 0.16 - 1e-12 and walk[:, 1].max() <= 0.24 + 1e-12
    assert np.abs(np.diff(walk[:, 1]) / np.diff(walk[:, 0])).max() <= 0.01 + 1e-12
    jitter = delays.jitter_trace(3)
    assert np.array_equal(jitter, delays.jitter_trace(3)) and jitter[-1, 0] == 20.0
    assert np.abs(np.diff(jitter[:, 1]) / np.diff(jitter[:, 0])).max() < 1.0  # inputs stay in order
    q = delays.quantise(jitter, 20.0)
    assert q["delay"] == 0.2 or abs(q["delay"] - round(jitter[0, 1], 3)) < 1e-9
    steps = np.round(np.array(q["variation"]["delays"]) / 0.001)
    assert np.allclose(steps * 0.001, q["variation"]["delays"]) and np.all(np.diff(q["variation"]["times"]) > 0)
