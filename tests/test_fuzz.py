"""Property-based fuzzing of the Python entry points (issue 12): array shapes,
layouts and dtypes, configurations, schedules and model cards. Each input gets
the right answer or a `nop.NopError`; never another exception. Fixed seed
(derandomised); examples per property from NOP_FUZZ_EXAMPLES (default 60)."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

import nop  # noqa: E402

EXAMPLES = int(os.environ.get("NOP_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck), database=None)
ROBOT = nop.Robot.xarm6()

DTYPES = st.sampled_from([np.float64, np.float32, np.float16, np.int64, np.int8, np.bool_, np.complex128, np.uint16])
SHAPES = st.sampled_from([(6,), (1, 6), (4, 6), (3, 6, 1), (5,), (6, 4), (0, 6), (0,), (), (7,)])
LAYOUTS = st.sampled_from(["C", "F", "transposed", "strided", "reversed"])


def _layout(a: np.ndarray, how: str) -> np.ndarray:
    if a.ndim < 2:
        return a[::-1].copy()[::-1] if how == "reversed" and a.ndim == 1 else a
    if how == "F":
        return np.asfortranarray(a)
    if how == "transposed":
        return np.ascontiguousarray(a.T).T
    if how == "strided":
        return np.repeat(a, 2, axis=0)[::2]
    if how == "reversed":
        return a[::-1].copy()[::-1]
    return a


@st.composite
def arrays(draw):
    dtype, shape = draw(DTYPES), draw(SHAPES)
    elements = None
    if np.dtype(dtype).kind == "f":
        elements = st.floats(-1e3, 1e3, width=np.finfo(dtype).bits) | st.sampled_from([np.nan, np.inf, -np.inf, 1e300])
        if np.dtype(dtype).itemsize < 8:
            elements = st.floats(-1e3, 1e3, width=np.finfo(dtype).bits) | st.sampled_from([np.nan, np.inf])
    a = draw(hnp.arrays(dtype, shape, elements=elements))
    return _layout(a, draw(LAYOUTS))


def _expected_ok(a: np.ndarray) -> bool:
    return (
        a.dtype.kind in "biuf"
        and a.shape in ((6,),) + tuple((n, 6) for n in range(0, 10))
        and bool(np.all(np.isfinite(a.astype(np.float64))))
    )


@FUZZ
@given(arrays())
def test_any_array_gives_the_c_order_result_or_a_nop_error(a):
    try:
        out = ROBOT.gravity(a)
    except nop.NopError:
        assert not _expected_ok(a), (a.dtype, a.shape, a)
        return
    assert _expected_ok(a), (a.dtype, a.shape)
    np.testing.assert_array_equal(out, ROBOT.gravity(np.ascontiguousarray(a, dtype=np.float64)))


@FUZZ
@given(arrays(), arrays(), arrays())
def test_aba_on_any_three_arrays(q, v, tau):
    try:
        out = ROBOT.aba(q, v, tau)
    except nop.NopError:
        return
    ref = ROBOT.aba(*[np.ascontiguousarray(x, dtype=np.float64) for x in (q, v, tau)])
    np.testing.assert_array_equal(out, ref)
    assert np.all(np.isfinite(out))


VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(allow_nan=True), max_size=8),
    st.just([0.1] * 6),
    st.just(0.02),
    st.just(0.001),
)
FIELDS = st.sampled_from([f for f in nop.Config().to_dict()] + ["not_a_field"])


@FUZZ
@given(st.dictionaries(FIELDS, VALUES, max_size=4))
def test_any_config_is_a_config_error_or_valid(changes):
    try:
        cfg = nop.Config.from_dict({**nop.Config(duration=0.05).to_dict(), **changes})
        cfg.validate()
    except nop.ConfigError as e:
        assert e.field
        return
    r = None
    if cfg.duration <= 0.5 and cfg.dt >= 1e-4:
        try:
            r = nop.simulate(config=cfg)
        except (nop.DivergenceError, nop.ConfigError):
            return
    if r is not None:
        assert np.all(np.isfinite(r.x))


@FUZZ
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True), st.floats(-1, 2))
def test_any_schedule_is_a_config_error_or_valid(a, b, p):
    for make in (
        lambda: nop.Sampling.uniform(a),
        lambda: nop.Sampling.bounded(a, b),
        lambda: nop.Sampling.dropout(nop.Sampling.uniform(0.05), p),
        lambda: nop.Sampling.at([a, b]),
    ):
        try:
            s = make()
        except nop.ConfigError:
            continue
        try:
            r = nop.simulate(duration=0.2, sampling=s, noise_std=0.0)
        except nop.ConfigError:
            continue
        assert r.sample_times[0] == 0.0 and np.all(np.diff(r.sample_times) > 0)


CARD_VALUES = st.one_of(st.none(), st.integers(-5, 2**63), st.floats(allow_nan=True), st.text(max_size=4), st.just([]), st.just({}))


@pytest.fixture(scope="module")
def model_copy(tmp_path_factory):
    from nop.export import bundled_model

    d = tmp_path_factory.mktemp("card")
    src = bundled_model(2)
    shutil.copy(src, d / "m.onnx")
    return d / "m.onnx", json.loads(src.with_suffix(".json").read_text())


@FUZZ
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [
                    "case",
                    "dt",
                    "delay",
                    "delay_steps",
                    "horizon",
                    "horizon_points",
                    "format",
                    "onnx_sha256",
                    "robot",
                    "robot.nv",
                    "robot.name",
                    "io",
                    "name",
                ]
            ),
            CARD_VALUES | st.just("<delete>"),
        ),
        min_size=1,
        max_size=3,
    )
)
def test_any_edited_card_is_a_nop_error_or_loads(model_copy, edits):
    onnx, card = model_copy
    card = json.loads(json.dumps(card))
    for key, value in edits:
        target, _, sub = key.partition(".")
        holder = card if not sub else card.setdefault(target, {}) if isinstance(card.get(target), dict) else None
        if holder is None:
            continue
        name = sub or target
        if value == "<delete>":
            holder.pop(name, None)
        else:
            holder[name] = value
    onnx.with_suffix(".json").write_text(json.dumps(card, allow_nan=True))
    for load in (lambda: nop.Operator(onnx), lambda: nop.Operator(onnx)):
        try:
            op = load()
        except nop.NopError:
            continue
        assert op.case in (1, 2)
