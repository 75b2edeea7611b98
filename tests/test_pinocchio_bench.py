"""`nop bench`'s live reference: Pinocchio C++ timed in the same run.

The C++ bench (python/nop/studies/pinocchio_bench.cpp) is built against the `pin` wheel's
headers once per session (cached by nop.studies.pinocchio_ref under $NOP_CACHE_DIR, default
~/.cache/nop: minutes the first time, nothing after) and run on the bundled xArm6: its output
must be well formed, and what its timed functions compute at the timed state must be what nop
computes, so that the two rows time the same work. The fallback (no reference measured) is
checked without building anything."""

from __future__ import annotations

import math

import numpy as np
import pytest

import nop
from nop.studies import bench, pinocchio_ref

MISSING = pinocchio_ref.missing()
needs_build = pytest.mark.skipif(MISSING is not None, reason=f"Pinocchio C++ bench cannot be built here: {MISSING}")
RTOL = 1e-10


@pytest.fixture(scope="module")
def built() -> pinocchio_ref.Build:
    # The prerequisites are there (needs_build): a failure now is the build's own, and fails.
    return pinocchio_ref.build()


@needs_build
def test_pinocchio_bench_prints_its_timings_and_computes_what_nop_computes(built):
    samples, inner = 3, 50
    out = pinocchio_ref.run(built.binary, pinocchio_ref.bundled_urdf(), samples, inner)
    robot = nop.Robot.xarm6()
    n = robot.nv
    assert out["pinocchio_version"] == built.pin_version
    assert out["nv"] == n and out["joints"] == list(robot.joint_names)
    assert (out["samples"], out["inner"]) == (samples, inner)
    for variant, seconds in out["seconds"].items():
        assert len(seconds) == samples, variant
        assert all(math.isfinite(s) and 0 < s < 1e-3 for s in seconds), (variant, seconds)
    # The state of nop._core.time_dynamics (crates/nop-py/src/timing.rs).
    i = np.arange(n)
    q, v, a = np.array(out["q"]), np.array(out["v"]), np.array(out["a"])
    np.testing.assert_array_equal(q, 0.1 * i - 0.2)
    np.testing.assert_array_equal(v, 0.3 - 0.05 * i)
    np.testing.assert_array_equal(a, 0.5 * i)

    def agree(theirs, ours, what):
        theirs, ours = np.asarray(theirs), np.asarray(ours)
        np.testing.assert_allclose(theirs, ours, rtol=RTOL, atol=RTOL * np.abs(ours).max(), err_msg=what)

    agree(out["rnea_tau"], robot.rnea(q, v, a), "rnea tau")
    agree(out["aba_ddq"], robot.aba(q, v, a), "aba ddq (tau = a)")
    mass = np.array(out["crba_mass_row_major"]).reshape(n, n)
    agree(mass, robot.crba(q), "crba M, symmetrised")
    np.testing.assert_array_equal(mass, mass.T)  # the timed crba leaves the whole matrix, as nop's


@needs_build
def test_bench_rows_take_the_measured_pinocchio_median_and_ratio(built):
    robot = nop.Robot.xarm6()
    seconds, reference = bench.time_dynamics_with_pinocchio(robot, samples=4, rounds=2)
    assert reference["measured"], reference["why"]
    assert reference["build"]["flags"][:4] == ["-std=c++17", "-O3", "-march=native", "-DNDEBUG"]
    rows = [
        {"kind": "dynamics", "subject": k, "name": k, "timer": bench.RUST, "seconds": s, "pinocchio": reference} for k, s in seconds.items()
    ]
    rows += [
        {"kind": "predictor", "subject": s, "name": s, "timer": bench.RUST, "seconds": np.array([1e-3])} for s in ("numerical", "picard")
    ]
    table = {r["subject"]: r for r in bench.summarise(rows)}
    for name in bench.DYNAMICS:
        r, f = table[name], reference["functions"][name]
        assert len(seconds[name]) == 4 and len(f["seconds"]) == 4
        assert f["variant"] in pinocchio_ref.VARIANTS[name]
        # The fastest of Pinocchio's conventions is the reference.
        assert f["median_s_by_variant"][f["variant"]] == min(f["median_s_by_variant"].values())
        assert r["reference_measured"] and not r["speedup_cross_machine"]
        assert r["reference_s"] == pytest.approx(float(np.median(f["seconds"])))
        assert r["speedup_vs_reference"] == pytest.approx(r["reference_s"] / r["median_s"])
        assert "measured in this run" in r["reference"]
    provenance = bench.references_provenance(rows, bundled=True)["pinocchio_cpp"]
    assert provenance["measured_in_this_run"] and provenance["build"]["pin_version"] == built.pin_version


def test_without_pinocchio_the_row_says_not_measured_and_gives_no_ratio(monkeypatch):
    robot = nop.Robot.xarm6()
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    for kwargs, why in (({"pinocchio": False}, "--no-pinocchio"), ({}, "")):
        seconds, reference = bench.time_dynamics_with_pinocchio(robot, samples=2, rounds=1, **kwargs)
        assert not reference["measured"] and why in reference["why"]
        rows = [
            {"kind": "dynamics", "subject": k, "name": k, "timer": bench.RUST, "seconds": s, "pinocchio": reference}
            for k, s in seconds.items()
        ]
        rows += [
            {"kind": "predictor", "subject": s, "name": s, "timer": bench.RUST, "seconds": np.array([1e-3])}
            for s in ("numerical", "picard")
        ]
        table = {r["subject"]: r for r in bench.summarise(rows)}
        for name in bench.DYNAMICS:
            r = table[name]
            assert r["reference"].startswith("Pinocchio C++: not measured (") and why in r["reference"]
            assert r["reference_s"] is None and r["speedup_vs_reference"] is None and not r["reference_measured"]
        # The recorded figures stay, labelled as such, their ratios cross-machine.
        numerical = table["numerical"]
        assert numerical["reference_s"] == 33e-3 and numerical["speedup_cross_machine"] and not numerical["reference_measured"]
        assert "recorded, not this machine" in numerical["reference"]
        text = bench.format_table({"rows": list(table.values()), "provenance": {"cpu": "", "nop_version": "", "git_commit": None}})
        assert "(cross-machine)" in text and "not measured" in text
    assert "no C++ compiler" in reference["why"] or pinocchio_ref.missing() is not None


@pytest.mark.filterwarnings("ignore:.*triangle inequality:UserWarning")  # the vendor's inertias, kept as written
def test_a_robot_pinocchio_would_load_differently_is_not_timed_against_it():
    urdf = str(pinocchio_ref.bundled_urdf())
    assert bench._pinocchio_urdf(nop.Robot.from_urdf(urdf)) == (urdf, None)
    locked = nop.Robot.from_urdf(urdf, locked_joints={"joint6": 0.0})
    path, why = bench._pinocchio_urdf(locked)
    assert path is None and "locked joints" in why
    _, reference = bench.time_dynamics_with_pinocchio(locked, samples=2, rounds=1)
    assert not reference["measured"] and "locked joints" in reference["why"]
