"""`nop envelope --quick` end to end: files, structure, the numbers it must get right by construction."""

import json

from nop.cli import main


def test_envelope_quick_writes_table_json_and_plot(tmp_path):
    assert main(["envelope", "--quick", "--out", str(tmp_path)]) == 0
    for ext in ("md", "json", "png", "pdf"):
        assert (tmp_path / f"envelope.{ext}").stat().st_size > 0
    result = json.loads((tmp_path / "envelope.json").read_text())
    envelope_trained = [f"{n} (xarm6_case{c}_envelope)" for c in (2, 1) for n in (f"case{c}", f"case{c}+guard")]
    labels = ["numerical", "numerical, 50 ms", "case2", "case2+guard", "case1", "case1+guard", "residual", *envelope_trained]
    assert list(result["summary"]) == labels
    assert len(result["points"]) == len(result["amplitudes"]) * len(result["frequencies"]) == 4
    assert result["config"]["duration"] == 4.0 and result["seeds"] == 1
    assert result["provenance"]["git_commit"]
    assert result["envelopes"]["case2"] == {"amplitude": [0.2, 0.2], "frequency": [0.6, 0.6]}
    assert result["envelopes"]["residual"] == {"amplitude": [0.0, 0.5], "frequency": [0.2, 1.5]}
    assert result["envelopes"]["case2 (xarm6_case2_envelope)"] == {"amplitude": [0.0, 0.6], "frequency": [0.15, 1.65]}
    for p in result["points"]:
        cells = p["predictors"]
        assert set(cells) == set(labels)
        # The exact numerical predictor is its own baseline.
        assert cells["numerical"]["ratio"] == 1.0 and cells["numerical"]["divergences"] == 0
        for label in ("case2+guard", "case1+guard"):
            if cells[label]["divergences"] == 0:
                assert 0.0 <= cells[label]["fallback_fraction"] <= 1.0
        assert cells["case2"]["fallback_fraction"] is None and cells["residual"]["fallback_fraction"] is None
        for c in cells.values():
            assert c["runs"] == 1 and c["divergences"] in (0, 1)
            # A divergence is an infinite ratio, null in strict JSON.
            assert (c["ratio"] is None) == (c["divergences"] > 0)
    s = result["summary"]["numerical"]
    assert (s["divergences"], s["points_within"], s["points"]) == (0, 4, 4)
    table = (tmp_path / "envelope.md").read_text()
    assert "| case2+guard |" in table and "divergences / runs" in table
    # The results page renders the JSON read back (its nulls) as the command printed the table.
    from nop.studies.envelope import format_table

    assert format_table(result) == table.rstrip("\n")


def test_rows_have_unique_labels_when_a_model_shares_a_bundled_stem(tmp_path):
    import shutil

    from nop.operators.export import bundled_model
    from nop.studies.envelope import rows_for

    src = bundled_model("case2_envelope")
    for ext in (".onnx", ".json"):
        shutil.copy(src.with_suffix(ext), tmp_path / f"xarm6_case2_envelope{ext}")
    mine = str(tmp_path / "xarm6_case2_envelope.onnx")
    labels = [r.label for r in rows_for([mine], 0.05)]
    assert len(labels) == len(set(labels))
    assert f"case2 ({mine})" in labels and "case2 (xarm6_case2_envelope)" in labels
