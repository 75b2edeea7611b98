"""training/train_fno.py end to end on tiny data: train, resume, export, card, parity."""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
ort = pytest.importorskip("onnxruntime")

from conftest import write_card  # noqa: E402
from urdf_gen import random_urdf  # noqa: E402

import nop  # noqa: E402
from nop.metrics import SIGMA_TRAINING_UNBIASED  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--width", "8", "--layers", "2", "--modes", "4", "--grid", "50", "--test-n", "100", "--quiet", "--threads", "1"]


def _train_module():
    """`nop.train.fno`, what training/train_fno.py runs."""
    return importlib.import_module("nop.train.fno")


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "tiny.npz"
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False).save(path)
    return path


@pytest.mark.parametrize("case", [1, 2])
def test_train_export_and_parity(case, data, tmp_path):
    pytest.importorskip("onnxscript")  # torch's ONNX exporter
    train = _train_module()
    assert train.main(["--case", str(case), "--data", str(data), "--out", str(tmp_path), "--epochs", "3", *TINY]) == 0
    onnx_path = tmp_path / f"xarm6_case{case}.onnx"
    card = nop.ModelCard.load(onnx_path).to_dict()
    assert card["case"] == case and card["delay"] == 0.2 and card["dt"] == 0.001
    assert card["training"]["epochs_run"] == 3 and card["dataset"]["n"] == 300
    assert (
        set(card["metrics"]) == {"sigma", "validation", "test"}
        and card["metrics"]["sigma"] == SIGMA_TRAINING_UNBIASED
        and card["metrics"]["test"]["seed"] == 1000
    )
    assert card["hardware"]["cpu"] and card["provenance"]["nop_version"] == nop.__version__
    # The operating envelope: the reference ranges of the training rollouts, as the core reads it.
    assert card["envelope"] == {"amplitude": [0.2, 0.2], "frequency": [0.6, 0.6]}
    assert nop.ModelCard.load(onnx_path).envelope == card["envelope"]
    # The exported graph equals the trained PyTorch module on real inputs.
    ckpt = torch.load(tmp_path / f"xarm6_case{case}.ckpt", weights_only=False)
    from nop.operators import fno

    model = fno.build(fno.OperatorConfig(**ckpt["operator"]))
    model.load_state_dict(ckpt["best_state"])
    model.eval()
    ds = nop.Dataset.load(data)
    inputs = [ds.measurement[:64], ds.input_history[:64]] + ([ds.reference[:64]] if case == 1 else [])
    with torch.no_grad():
        ref = model(*[torch.as_tensor(a, dtype=torch.float32) for a in inputs]).numpy()
    op = nop.Operator(onnx_path)
    np.testing.assert_allclose(op(*inputs), ref, rtol=1e-5, atol=1e-5)
    # Random inputs too, and one sample without a batch axis.
    rng = np.random.default_rng(0)
    rand = [(rng.normal(size=a.shape) * a.std()).astype(np.float32) for a in inputs]
    with torch.no_grad():
        ref = model(*[torch.as_tensor(a) for a in rand]).numpy()
    np.testing.assert_allclose(op(*rand), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(op(*[a[0] for a in rand]), ref[0], rtol=1e-5, atol=1e-5)


def test_resume_continues_from_the_checkpoint(data, tmp_path):
    train = _train_module()
    args = ["--case", "2", "--data", str(data), "--out", str(tmp_path), *TINY, "--no-export"]
    assert train.main([*args, "--epochs", "2"]) == 0
    first = torch.load(tmp_path / "xarm6_case2.ckpt", weights_only=False)
    assert train.main([*args, "--epochs", "4", "--resume"]) == 0
    second = torch.load(tmp_path / "xarm6_case2.ckpt", weights_only=False)
    assert [h["epoch"] for h in second["history"]] == [0, 1, 2, 3]
    assert second["history"][:2] == first["history"]


def test_mismatched_cards_are_refused(data, tmp_path):
    pytest.importorskip("onnxscript")
    train = _train_module()
    train.main(["--case", "2", "--data", str(data), "--out", str(tmp_path), "--epochs", "1", *TINY])
    path = tmp_path / "xarm6_case2.onnx"
    op = nop.Operator(path)
    op.check()  # the default simulation: fine
    with pytest.raises(nop.ConfigError, match="delay"):
        op.check(config=nop.Config(delay=0.1))
    with pytest.raises(nop.ConfigError, match="dt"):
        op.check(config=nop.Config(dt=0.002, delay=0.2))
    with pytest.raises(nop.ConfigError, match="case"):
        op.card.check(case=1)
    # Another robot: six joints of other names, then seven joints.
    rng = np.random.default_rng(3)
    other6 = nop.Robot.from_urdf_string(random_urdf(rng, n_movable=6, n_fixed=1, joint_types=("revolute",)))
    with pytest.raises(nop.ConfigError, match="joint_names"):
        op.check(robot=other6)
    other7 = nop.Robot.from_urdf_string(random_urdf(rng, n_movable=7, n_fixed=1, joint_types=("revolute",)))
    with pytest.raises(nop.ConfigError, match="nv"):
        op.check(robot=other7)
    with pytest.raises(nop.ShapeError, match="input_history"):
        op(np.zeros(12), np.zeros((100, 6)))
    # A card that does not describe the file, a missing card, a broken model.
    card = json.loads(path.with_suffix(".json").read_text())
    card["onnx_sha256"] = "0" * 64
    write_card(path.with_suffix(".json"), card)
    # The Rust session checks the card for both operator types: one error class.
    with pytest.raises(nop.ModelError, match="sha256"):
        nop.Operator(path)
    path.with_suffix(".json").unlink()
    with pytest.raises(nop.ModelError, match="card"):
        nop.Operator(path)


def test_no_arguments_plans_both_operators_with_the_shipped_recipe(capsys):
    train = _train_module()
    assert train.main(["--dry-run"]) == 0
    plan = capsys.readouterr().out
    lines = plan.splitlines()
    assert lines[0].startswith("case 2 (P̂), shipped recipe: grid 50, width 64, modes 12, lr 0.001, 1 thread(s)")
    assert lines[1].startswith("case 1 (M̂), shipped recipe: grid 50, width 80, modes 16, lr 0.001, 2 thread(s)")
    assert "or 34 min" in lines[0] and "or 37 min" in lines[1] and "20000 generated pairs" in lines[0]
    assert str(Path("out/train/xarm6_case2.onnx")) in lines[0] and "about 71 min" in lines[2]
    # The paper's recipe instead: its learning rate and sizes.
    assert train.main(["--dry-run", "--recipe", "paper", "--case", "2"]) == 0
    assert "paper recipe: paper sizes, lr 0.0005" in capsys.readouterr().out


def test_existing_models_are_never_replaced_by_accident(tmp_path):
    train = _train_module()
    for name in ("xarm6_case2.onnx", "xarm6_case1.onnx"):
        (tmp_path / name).write_bytes(b"a model")
    with pytest.raises(SystemExit, match="exists; pass --overwrite"):
        train.main(["--out", str(tmp_path), "--dry-run"])
    # The shipped models' folder is protected the same way.
    with pytest.raises(SystemExit, match="xarm6_case2.onnx exists"):
        train.main(["--out", str(ROOT / "models"), "--case", "2", "--dry-run"])
    assert train.main(["--out", str(tmp_path), "--dry-run", "--overwrite"]) == 0
    assert (tmp_path / "xarm6_case2.onnx").read_bytes() == b"a model"


def test_learning_rate_is_set_at_every_step_and_follows_warm_up_then_cosine():
    train = _train_module()
    args = train.parser().parse_args(["--lr", "1e-3", "--warmup", "0.5", "--epochs", "10"])
    # Fractional warm-up: linear from ~0 to the peak over half an epoch, then cosine to 0.
    assert train.lr_at(args, 0.25, 0.0) == pytest.approx(0.5e-3)
    assert train.lr_at(args, 0.5, 0.0) == pytest.approx(1e-3)
    rates = [train.lr_at(args, e / 4, 0.0) for e in range(2, 41)]
    assert all(a >= b for a, b in zip(rates, rates[1:])) and rates[-1] == pytest.approx(0.0, abs=1e-12)
    # The time budget ends the cosine when it comes first.
    timed = train.parser().parse_args(["--lr", "1e-3", "--warmup", "0", "--epochs", "1000", "--max-minutes", "1"])
    assert train.lr_at(timed, 1.0, 30.0) == pytest.approx(0.5e-3)
    assert train.lr_at(timed, 1.0, 60.0) == pytest.approx(0.0, abs=1e-12)


def test_time_budget_ends_an_epoch_part_way(data):
    """An epoch stops at the step where the budget runs out, not at its end; the first step of
    an epoch always runs; without a budget every step runs."""
    train = _train_module()
    timed = train.parser().parse_args(["--lr", "1e-3", "--warmup", "0", "--epochs", "1000", "--max-minutes", "1"])
    # The epoch began at 50 s and takes 20 s: its steps past 10/20 of the way are after 60 s.
    assert train.step_rate(timed, 3, 0.0, 50.0, 20.0) is not None
    assert train.step_rate(timed, 3, 0.45, 50.0, 20.0) is not None
    assert train.step_rate(timed, 3, 0.5, 50.0, 20.0) is None
    untimed = train.parser().parse_args(["--lr", "1e-3", "--epochs", "1000"])
    assert train.step_rate(untimed, 3, 0.99, 1e9, 20.0) is not None
    # train_epoch asks before every step and stops when told.
    args = train.parse(["--case", "2", "--data", str(data), *TINY], 2)
    args.case = 2
    ds = nop.Dataset.load(data)
    split = train.split(ds, args)
    model, _ = train.build_model(args, ds, split)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    calls = []
    full = train.train_epoch(model, opt, split, 32, 2, torch.device("cpu"), lambda f: calls.append(f) or True)
    assert len(calls) == -(-split.train_y.shape[0] // 32) and np.isfinite(full)
    before = [p.detach().clone() for p in model.parameters()]
    calls.clear()
    train.train_epoch(model, opt, split, 32, 2, torch.device("cpu"), lambda f: calls.append(f) and False)
    assert len(calls) == 1 and all(torch.equal(a, b) for a, b in zip(before, model.parameters()))


def test_zscored_loss_is_the_metric_up_to_a_constant(data):
    """--loss zscored: the loss over the pairs equals the z-scored MSE of the prediction times a
    constant (the mean of the raw weights), whatever the network outputs."""
    train = _train_module()
    args = train.parse(["--case", "2", "--data", str(data), "--loss", "zscored", *TINY], 2)
    args.case = 2
    ds = nop.Dataset.load(data)
    split = train.split(ds, args)
    model, _ = train.build_model(args, ds, split)
    label_std = train.label_std_of(split)
    train.set_loss_weights(model, label_std, "zscored")
    raw = (model.norm_out.std.double() / label_std.double()) ** 2
    model.eval()
    with torch.no_grad():
        loss = float(train.loss_fn(model, split.val_in, split.val_y, 2))
        metric = train.evaluate(model, split.val_in, split.val_y, label_std, 64, torch.device("cpu"))["zscored_mse"]
    assert loss == pytest.approx(metric / float(raw.mean()), rel=1e-4)
    # The default loss weighs every normalised channel alike: it is not the metric.
    train.set_loss_weights(model, label_std, "change")
    with torch.no_grad():
        plain = float(train.loss_fn(model, split.val_in, split.val_y, 2))
    assert abs(plain - loss) > 1e-3 * loss


def test_fresh_test_pairs_come_from_the_training_data_distribution(tmp_path, monkeypatch):
    """A model trained on an envelope of references is tested on fresh pairs of that envelope
    (the data's reference ranges and phases, from at least 20 references), not on the paper's
    single reference."""
    train = _train_module()
    path = tmp_path / "envelope.npz"
    envelope = {"amplitude_range": (0.0, 0.5), "frequency_range": (0.2, 1.5), "random_phases": True, "stride": 10}
    nop.rollouts(n=300, duration=1.0, seed=0, progress=False, **envelope).save(path)
    calls, real = [], nop.rollouts

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(nop.dataset.generate, "rollouts", spy)  # what nop.dataset.fresh_pairs calls
    assert train.main(["--case", "2", "--data", str(path), "--out", str(tmp_path), "--epochs", "1", *TINY]) == 0
    (test,) = [c for c in calls if c.get("seed") == 1000]
    assert {k: test[k] for k in envelope if k != "stride"} == {k: v for k, v in envelope.items() if k != "stride"}
    assert test["config"].duration == 1.0 and test["stride"] % 10 == 0
    metrics = nop.ModelCard.load(tmp_path / "xarm6_case2.onnx").to_dict()["metrics"]["test"]
    assert metrics["rollouts"] >= 20 and metrics["stride"] == test["stride"]
    assert nop.ModelCard.load(tmp_path / "xarm6_case2.onnx").envelope == {"amplitude": [0.0, 0.5], "frequency": [0.2, 1.5]}

    # scripts/reevaluate_test.py re-measures the card's test set from the ONNX file: on a card
    # written with the current test set it finds the same figures and keeps the old ones.
    spec = importlib.util.spec_from_file_location("reevaluate_test", ROOT / "scripts" / "reevaluate_test.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main([str(tmp_path / "xarm6_case2.onnx"), "--data", str(path)]) == 0
    again = nop.ModelCard.load(tmp_path / "xarm6_case2.onnx").to_dict()["metrics"]
    for key in ("zscored_mse", "relative_l2", "max_abs_error"):
        assert again["test"][key] == pytest.approx(metrics[key], rel=1e-4), key
    assert again["test"]["rollouts"] == metrics["rollouts"] and again["test_superseded"]["zscored_mse"] == metrics["zscored_mse"]
    nop.rollouts(n=300, duration=1.0, seed=1, progress=False, **envelope).save(tmp_path / "other.npz")
    with pytest.raises(SystemExit, match="not this model's training data"):
        script.main([str(tmp_path / "xarm6_case2.onnx"), "--data", str(tmp_path / "other.npz")])


def test_compiled_training_matches_eager_and_exports_the_eager_module(data, tmp_path):
    """--compile trains through torch.compile: its loss and gradients equal the eager module's,
    and the run exports, checkpoints and records the recipe as without it."""
    pytest.importorskip("onnxscript")
    train = _train_module()
    args = train.parse(["--case", "2", "--data", str(data), *TINY], 2)
    args.case = 2
    ds = nop.Dataset.load(data)
    split = train.split(ds, args)
    model, _ = train.build_model(args, ds, split)
    xs, y = [t[:64] for t in split.train_in], split.train_y[:64]
    eager = train.loss_fn(model, xs, y, 2)
    grads = torch.autograd.grad(eager, list(model.parameters()))
    model.compiled_forward = torch.compile(model.forward_normalized)
    compiled = train.loss_fn(model, xs, y, 2)
    assert float(compiled.detach()) == pytest.approx(float(eager.detach()), rel=1e-5)
    for g, h in zip(grads, torch.autograd.grad(compiled, list(model.parameters()))):
        torch.testing.assert_close(h, g, rtol=1e-4, atol=1e-6)
    assert train.main(["--case", "2", "--data", str(data), "--out", str(tmp_path), "--epochs", "1", "--compile", *TINY]) == 0
    card = nop.ModelCard.load(tmp_path / "xarm6_case2.onnx").to_dict()
    assert card["training"]["recipe"]["compile"] is True and card["training"]["epochs_run"] == 1
