"""The Case 2 neural predictor P̂ under a time-varying delay: the padded dataset and its
labels, the delay-input FNO and its export (torch = onnxruntime = nop's Rust session),
the card's checks, training on such data and the closed loop with the trained model."""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import nop

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parents[1]
SINUSOID = {"kind": "sinusoid", "amplitude": 0.05, "frequency": 3.0}
TINY = ["--width", "8", "--layers", "2", "--modes", "4", "--grid", "50", "--test-n", "60", "--quiet", "--threads", "1"]


def _varying(**overrides) -> nop.Config:
    return nop.Config.paper_data().replace(delay_variation=SINUSOID, **overrides)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("delay") / "varying.npz"
    nop.rollouts(n=300, duration=1.0, seed=0, config=_varying(), progress=False).save(path)
    return path


def test_pairs_hold_the_padded_line_the_horizon_and_the_exact_future():
    # Noise-free measurements: the label must be the plant's own state at T + L·dt.
    cfg = _varying(noise_std_q=0.0, noise_std_v=0.0, duration=1.0)
    ds = nop.rollouts(n=100, stride=10, seed=4, config=cfg, progress=False)
    n_max = cfg.max_delay_steps
    assert n_max == 250 and ds.input_history.shape == (100, n_max, 6) and ds.delay.shape == (100,)
    assert ds.metadata["delay_input"]["variation"] == SINUSOID
    assert ds.metadata["delay_input"]["max_delay_steps"] == n_max and ds.metadata["delay_input"]["padding"] == nop.DELAY_PADDING
    # The same rollout (seed 4, index 0) in the loop: pair j is its step 10 j.
    r = nop.simulate(predictor="numerical", config=cfg.replace(duration=1.5), sampling=nop.Sampling.uniform(0.05), seed=4)
    lengths = np.rint(ds.delay / cfg.dt).astype(int)
    assert len(set(lengths)) > 20, "the horizon varies"
    for j in range(100):
        k, length = 10 * j, lengths[j]
        assert length == r.horizon_steps[k]
        # The L real rows: the inputs the plant receives next; then the newest of them repeated.
        np.testing.assert_array_equal(ds.input_history[j, :length], r.u_applied[k : k + length])
        np.testing.assert_array_equal(ds.input_history[j, length:], np.broadcast_to(ds.input_history[j, length - 1], (n_max - length, 6)))
        np.testing.assert_allclose(ds.prediction[j], r.x[k + length], atol=1e-9, rtol=0)
    # validate() recomputes the labels from the unpadded rows.
    assert ds.validate(k=10)["max_prediction_diff"] == 0.0


def test_constant_delay_pairs_and_files_are_unchanged(tmp_path):
    ds = nop.rollouts(n=60, duration=1.0, seed=1, progress=False)
    assert ds.delay is None and ds.input_history.shape[1] == 200 and "delay_input" not in ds.metadata
    path = ds.save(tmp_path / "c.npz")
    with np.load(path) as f:
        assert sorted(f.files) == sorted([*nop.dataset.ARRAYS, "__nop_format__", "__nop_metadata__"])
    back = nop.Dataset.load(path)
    assert back.delay is None and np.array_equal(back.input_history, ds.input_history)
    # The varying-delay code path with a constant profile gives the same pairs bit for bit.
    same = nop.Config.paper_data().replace(delay_variation={"kind": "piecewise", "times": [0.0], "delays": [0.2]})
    other = nop.rollouts(n=60, duration=1.0, seed=1, config=same, progress=False)
    for name in nop.dataset.ARRAYS:
        assert np.array_equal(getattr(other, name), getattr(ds, name)), name
    assert np.allclose(other.delay, 0.2)


def test_a_varying_delay_file_round_trips_and_a_broken_one_is_refused(data, tmp_path):
    ds = nop.Dataset.load(data)
    assert ds.delay is not None and ds.input_history.shape[1] == 250
    np.testing.assert_array_equal(ds.slice(10, 20).delay, ds.delay[10:20])
    broken = nop.Dataset(**{a: getattr(ds, a) for a in nop.dataset.ARRAYS}, metadata=ds.metadata)
    with pytest.raises(nop.NopIOError, match="delay"):
        nop.Dataset.from_npz_bytes(nop.dataset.npz_bytes(broken), tmp_path / "b.npz")


def _delay_model(grid: int = 50):
    from nop.operators import fno

    torch.manual_seed(3)
    cfg = fno.OperatorConfig(case=2, nv=6, history=250, grid=grid, width=16, layers=2, modes=6, delay_input=True, dt=0.001)
    model = fno.build(cfg)
    ds = nop.rollouts(n=200, duration=1.0, seed=2, config=_varying(), progress=False)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    inputs = [t(ds.measurement), t(ds.input_history), t(ds.delay[:, None])]
    model.fit_normalization(*inputs, t(ds.prediction))
    with torch.no_grad():  # weights away from their initial values, so no folded term vanishes
        for p in model.parameters():
            p.add_(0.2 * torch.randn_like(p) * p.abs().mean())
    return model.eval(), inputs


@pytest.mark.parametrize("grid", [50, 250])
def test_export_with_the_delay_input_agrees_in_torch_onnxruntime_and_rust(grid, tmp_path):
    pytest.importorskip("onnxscript")
    from nop.operators.export import export_onnx, write_card

    model, inputs = _delay_model(grid)
    path = export_onnx(model, tmp_path / "m.onnx")
    card = write_card(
        path,
        {
            "name": "m",
            "case": 2,
            "robot": {
                "name": "xarm6",
                "nv": 6,
                "joint_names": [f"joint{i}" for i in range(1, 7)],
                "dynamics_hash": nop.Robot.xarm6().dynamics_hash,
            },
            "dt": 0.001,
            "delay": 0.2,
            "delay_steps": 250,
            "horizon": 0.05,
            "horizon_points": 51,
            "delay_input": {"max_delay_steps": 250, "variation": SINUSOID},
        },
    )
    assert card.delay_input == {"max_delay_steps": 250, "variation": SINUSOID}
    assert card.to_dict()["io"]["delay"] == ["batch", 1] and card.to_dict()["delay_input"]["padding"] == nop.DELAY_PADDING
    rows = slice(0, 64)
    m, h, d = (x[rows] for x in inputs)
    # The horizon matters: the same rows at another delay give another prediction.
    with torch.no_grad():
        ref = model(m, h, d).double().numpy()
        assert np.abs(model(m, h, d + 0.02).double().numpy() - ref).max() > 1e-4 * np.abs(ref).max()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["measurement", "input_history", "delay"]
    python = sess.run(None, {"measurement": m.numpy(), "input_history": h.numpy(), "delay": d.numpy()})[0]
    op = nop.Operator(path)
    rust = op(m.double().numpy(), h.double().numpy(), delay=d.double().numpy())
    one = op(m[0].double().numpy(), h[0].double().numpy(), delay=d[0].double().numpy())
    scale = np.abs(ref).max()
    assert rust.shape == python.shape == ref.shape
    assert np.abs(python - ref).max() <= 1e-6 * scale
    assert np.abs(rust - ref).max() <= 1e-6 * scale
    assert np.abs(one - rust[0]).max() <= 1e-6 * scale
    with pytest.raises(nop.ShapeError, match="delay"):
        op(m[0].double().numpy(), h[0].double().numpy())
    with pytest.raises(nop.InputError, match="delay"):
        op(m[0].double().numpy(), h[0].double().numpy(), delay=np.array([0.3]))


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory) -> Path:
    pytest.importorskip("onnxscript")
    out = tmp_path_factory.mktemp("trained")
    assert _train_module().main(["--case", "2", "--data", str(data), "--out", str(out), "--epochs", "2", *TINY]) == 0
    return out / "xarm6_case2.onnx"


def test_training_on_varying_delay_data_makes_a_delay_input_card(trained, data):
    card = nop.ModelCard.load(trained)
    d = card.to_dict()
    assert card.delay_input == {"max_delay_steps": 250, "variation": SINUSOID}
    assert card.delay_steps == 250 and card.delay == 0.2
    assert d["architecture"]["delay_input"] is True and d["architecture"]["dt"] == 0.001
    assert d["dataset"]["config"]["delay_variation"] == SINUSOID and d["metrics"]["test"]["n"] == 60
    # The test set was drawn under the same varying delay: finite figures.
    assert np.isfinite(d["metrics"]["test"]["zscored_mse"])
    # Case 1 does not train on such data.
    with pytest.raises(SystemExit, match="case 2"):
        _train_module().main(["--case", "1", "--data", str(data), "--out", str(trained.parent / "c1"), "--epochs", "1", *TINY])


def test_cards_refuse_what_their_operator_cannot_serve(trained):
    varying = nop.Config(delay_variation=SINUSOID)
    # The bundled P̂ was trained for a constant delay: refused by its card and by the loop.
    with pytest.raises(nop.ConfigError, match="delay_input"):
        nop.ModelCard.load(nop.operators.export.bundled_model(2)).check(config=varying)
    with pytest.raises(nop.ConfigError, match="delay"):
        nop.simulate(predictor="case2", config=varying.replace(duration=0.5))
    # The delay-input card: any delay up to its N_max, nothing longer.
    card = nop.ModelCard.load(trained)
    card.check(config=varying)
    card.check(config=nop.Config(delay=0.25))
    with pytest.raises(nop.ConfigError, match="max_delay_steps"):
        card.check(config=nop.Config(delay_variation={"kind": "sinusoid", "amplitude": 0.06, "frequency": 1.0}))
    with pytest.raises(nop.ConfigError, match="max_delay_steps"):
        nop.simulate(predictor="case2", model=trained, config=nop.Config(delay=0.3, duration=0.5))


def test_the_loop_feeds_the_trained_operator_the_padded_line_and_its_horizon(trained):
    # Short and noise-free so that the barely trained model stays finite; torque noise off.
    cfg = nop.Config(delay_variation=SINUSOID, duration=0.6, noise_std_q=0.0, noise_std_v=0.0)
    r = nop.simulate(predictor="case2", model=trained, config=cfg, seed=0)
    assert r.predictor == "case2" and len(r.horizon_steps) == len(r.t)
    assert len(set(r.horizon_steps)) > 10
    op = nop.Operator(trained)
    # Samples whose whole line the run recorded (the plant applies it at steps k .. k + L − 1).
    samples = [k for k in np.rint(np.asarray(r.sample_times) / cfg.dt).astype(int) if k + r.horizon_steps[k] <= len(r.t)]
    assert len(samples) > 3
    for k in samples:
        length = int(r.horizon_steps[k])
        line = r.u_applied[k : k + length]
        history = np.vstack([line, np.broadcast_to(line[-1], (250 - length, 6))])
        want = op(r.x_meas[k], history, delay=np.array([length * cfg.dt]))
        np.testing.assert_allclose(r.z[k], want, atol=1e-12, rtol=0)


def test_the_delay_input_operator_driven_by_the_online_estimate(trained, tmp_path):
    """Issue 39 item 7's study (`run_estimated`): every loop runs or records its divergence,
    the estimating loops record their estimate's error, and a truth outside the range is refused."""
    from nop.studies.varying_delay import ESTIMATED_LOOPS, EstimatedDelayOptions, run_estimated

    options = EstimatedDelayOptions(
        model=trained, truths=(0.22,), seeds=(0,), duration=1.0, skip=0.3, settle=0.5, out=tmp_path / "est.json", progress=False
    )
    result = run_estimated(options)
    assert result.data["delay_range"] == pytest.approx([0.15, 0.25]) and result.data["first_guess"] == 0.2
    (row,) = result.data["rows"]
    assert set(ESTIMATED_LOOPS) <= set(row)
    # The numerical loop driven by the estimate runs through and tracks near the loop told the truth.
    assert row["known"]["rms_tracking_error"] > 0 and 0.5 < row["numerical"]["tracking_ratio"] < 2.0
    assert row["numerical"]["max_estimate_error"] < 0.05
    assert "rms_tracking_error" in row["case2"] or "diverged" in row["case2"]
    assert (tmp_path / "est.json").is_file() and "P̂, estimated" in result.table
    with pytest.raises(nop.ConfigError, match="truths"):
        run_estimated(EstimatedDelayOptions(model=trained, truths=(0.3,), out=tmp_path / "x.json", progress=False))
