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
from conftest import write_card  # noqa: E402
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
    from nop.operators.export import bundled_model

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
    write_card(onnx.with_suffix(".json"), card)
    for load in (lambda: nop.Operator(onnx), lambda: nop.Operator(onnx)):
        try:
            op = load()
        except nop.NopError:
            continue
        assert op.case in (1, 2)


# Issue 30: every argument of the robot modifications, to_torch, shard manifests and the
# compensator with wrong types, shapes, signs and non-finite values: a NopError or a
# documented result, never another exception and never a silent non-finite number.
ANYTHING = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=8),
    st.lists(st.lists(st.floats(-2, 2), min_size=0, max_size=4), max_size=4),
    st.dictionaries(st.sampled_from(["link1", "link6", "joint1", "nope", ""]), st.floats(allow_nan=True) | st.text(max_size=2), max_size=3),
)


def _robot_result_is_sane(r) -> None:
    assert isinstance(r, nop.Robot)
    theta = r.inertial_parameters()
    assert np.all(np.isfinite(theta)), theta


@FUZZ
@given(mass=ANYTHING, com=ANYTHING, inertia=ANYTHING, link=ANYTHING)
def test_any_payload_is_a_nop_error_or_a_robot(mass, com, inertia, link):
    try:
        r = ROBOT.with_payload(mass, com=com, inertia=inertia, link=link)
    except nop.NopError:
        return
    _robot_result_is_sane(r)


@FUZZ
@given(scale=ANYTHING, damping=ANYTHING, friction=ANYTHING)
def test_any_scale_or_friction_is_a_nop_error_or_a_robot(scale, damping, friction):
    for call in (lambda: ROBOT.with_scaled_inertias(scale), lambda: ROBOT.with_joint_friction(damping=damping, friction=friction)):
        try:
            r = call()
        except nop.NopError:
            continue
        _robot_result_is_sane(r)


@FUZZ
@given(theta=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=61), physical=st.booleans())
def test_any_inertial_parameters_are_a_nop_error_or_a_robot(theta, physical):
    try:
        r = ROBOT.with_inertial_parameters(theta, require_physical=physical)
    except nop.NopError:
        return
    _robot_result_is_sane(r)
    assert len(theta) == 60


@FUZZ
@given(t=ANYTHING, x=ANYTHING)
def test_any_measurement_or_time_is_a_nop_error_and_changes_nothing(t, x):
    comp = nop.Compensator()
    before = comp.stats
    try:
        used = comp.measure(t, x)
    except nop.NopError:
        assert comp.stats == before
        return
    except TypeError:
        # t is a float by signature: PyO3 refuses another type before the compensator sees it.
        assert not isinstance(t, (int, float))
        assert comp.stats == before
        return
    assert used is True
    assert np.all(np.isfinite(comp.predicted_state))


_TORCH_DATA = {}


def _small_dataset():
    if "ds" not in _TORCH_DATA:
        _TORCH_DATA["ds"] = nop.rollouts(n=40)
    return _TORCH_DATA["ds"]


@FUZZ
@given(case=ANYTHING, dtype=ANYTHING | st.sampled_from([np.float64, np.float32, np.int32, "float16", "cuda", "bfloat16"]))
def test_any_to_torch_argument_is_a_nop_error_or_tensors(case, dtype):
    torch = pytest.importorskip("torch")
    try:
        data = _small_dataset().to_torch(case, dtype=dtype)
    except nop.NopError:
        return
    assert case in (1, 2) and all(t.dtype.is_floating_point for t in data.tensors)
    assert all(torch.isfinite(t).all() for t in data.tensors)


@FUZZ
@given(
    field=st.sampled_from(["n", "shards", "format", "metadata", "dtype", "first_pair", "pairs", "file", "sha256", "bytes"]), value=ANYTHING
)
def test_any_edited_shard_manifest_is_a_nop_error_or_reads(tmp_path_factory, field, value):
    folder = tmp_path_factory.mktemp("manifest")
    base = _TORCH_DATA.get("sharded_dir")
    if base is None:
        base = tmp_path_factory.mktemp("sharded_base") / "ds"
        nop.rollouts(n=120, out=base, shard_rollouts=1, progress=False)
        _TORCH_DATA["sharded_dir"] = base
    shutil.copytree(base, folder / "ds")
    path = folder / "ds" / "manifest.json"
    manifest = json.loads(path.read_text())
    if field in ("n", "shards", "format", "metadata", "dtype"):
        manifest[field] = value
    else:
        manifest["shards"][0][field] = value
    path.write_text(json.dumps(manifest))
    try:
        ds = nop.ShardedDataset(folder / "ds")
        part = ds[0 : min(3, len(ds))]
        full = ds.load()
    except nop.NopError:
        return
    assert len(full) == len(ds) and len(part) == min(3, len(ds))
    assert np.all(np.isfinite(full.measurement))
