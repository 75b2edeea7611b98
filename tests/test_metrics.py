"""nop.metrics: the z-scored MSE, relative L2 and max error, whole-array and batched."""

from __future__ import annotations

import numpy as np
import pytest

from nop import metrics


def _pairs(seed: int = 0, n: int = 500, channels: int = 12):
    rng = np.random.default_rng(seed)
    label = rng.normal(size=(n, channels)) * np.linspace(0.1, 5.0, channels)
    return label + rng.normal(scale=0.01, size=label.shape), label


def test_whole_array_figures_against_their_definitions():
    prediction, label = _pairs()
    sigma = metrics.label_sigma(label)
    np.testing.assert_array_equal(sigma, label.std(axis=0))
    a = metrics.accuracy(prediction, label, sigma)
    z = sum(((prediction[i, c] - label[i, c]) / sigma[c]) ** 2 for i in range(label.shape[0]) for c in range(label.shape[1]))
    assert a["zscored_mse"] == pytest.approx(z / label.size, rel=1e-12)
    assert a["relative_l2"] == pytest.approx(np.sqrt(((prediction - label) ** 2).sum() / (label**2).sum()), rel=1e-12)
    assert a["max_abs_error"] == np.abs(prediction - label).max()
    # σ is the caller's: a different σ gives a different figure.
    assert metrics.zscored_mse(prediction, label, 2 * sigma) == pytest.approx(a["zscored_mse"] / 4, rel=1e-12)
    assert metrics.zscored_mse(label, label, sigma) == 0.0


def test_sigma_over_every_axis_but_the_last():
    label = np.random.default_rng(1).normal(size=(40, 7, 3))
    np.testing.assert_allclose(metrics.label_sigma(label, ddof=1), label.reshape(-1, 3).std(axis=0, ddof=1))


def test_batched_sums_and_ranks_give_the_whole_array_figures():
    prediction, label = _pairs(2)
    sigma = metrics.label_sigma(label)
    whole = metrics.accuracy(prediction, label, sigma)
    one = metrics.ErrorSums()
    for s in range(0, len(label), 64):
        one.add(prediction[s : s + 64], label[s : s + 64], sigma)
    for key, value in one.result().items():
        assert value == pytest.approx(whole[key], rel=1e-12), key
    # Two "ranks" holding halves, combined by a reduce as DDP's all-reduce would.
    ranks = [metrics.ErrorSums(), metrics.ErrorSums()]
    ranks[0].add(prediction[:200], label[:200], sigma)
    ranks[1].add(prediction[200:], label[200:], sigma)
    parts = [(r.squared_z, r.squared_error, r.squared_label, float(r.count)) for r in ranks]
    reduce = lambda sums, worst: ([sum(p[i] for p in parts) for i in range(4)], max(r.worst for r in ranks))  # noqa: E731
    for key, value in ranks[0].result(reduce).items():
        assert value == pytest.approx(whole[key], rel=1e-12), key


def test_batched_sums_take_torch_tensors():
    torch = pytest.importorskip("torch")
    prediction, label = _pairs(3)
    sigma = metrics.label_sigma(label)
    sums = metrics.ErrorSums()
    sums.add(torch.as_tensor(prediction), torch.as_tensor(label), torch.as_tensor(sigma))
    whole = metrics.accuracy(prediction, label, sigma)
    for key, value in sums.result().items():
        assert value == pytest.approx(whole[key], rel=1e-12), key
