"""Hard-negative mining, the triplet loss and the PCA-whitening fit against direct transcriptions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.training.data import TripletData
from baselines.training.mining import MARGIN, HardNegativeMiner, sample_complement
from baselines.training.pca import PCAFit, fit_pca, sample_indices
from baselines.training.triplets import triplet_loss
from baselines.unified.pca import PCAWhitening
from placebench import Traverse
from placebench.errors import TrainingDataError


def test_sample_complement_never_hits_excluded_and_covers_the_rest():
    rng = np.random.default_rng(0)
    excluded = np.array([0, 1, 5, 6, 7, 19])
    s = sample_complement(excluded, 20, 5000, rng)
    assert not np.isin(s, excluded).any()
    assert set(s.tolist()) == set(range(20)) - set(excluded.tolist())
    assert sample_complement(np.arange(4), 4, 10, rng).size == 0


def _tuples(n_db=30, n_q=4):
    def trav(n, name):
        return Traverse.from_function(n, lambda i: np.zeros((2, 2, 3), np.uint8), fingerprint_source=name,
                                      name=name, east=np.arange(n) * 0.0 + np.arange(n), north=np.zeros(n))
    db = trav(n_db, "db")
    q = trav(n_q, "q")
    pos = [np.array([i, i + 1]) for i in range(n_q)]
    nn = [np.arange(max(0, i - 2), i + 4) for i in range(n_q)]
    return TripletData(db, q, pos, nn)


def test_miner_matches_brute_force():
    data = _tuples()
    rng = np.random.default_rng(3)
    dbd = rng.normal(size=(30, 6)).astype(np.float32)
    qd = rng.normal(size=(4, 6)).astype(np.float32)
    miner = HardNegativeMiner(data, n_sample=1000, n_candidates=100, n_neg=3, margin=10.0)
    t = miner.mine(1, qd, dbd, np.random.default_rng(0))
    d = np.linalg.norm(dbd - qd[1], axis=1)
    assert t.positive == int(data.positives[1][np.argmin(d[data.positives[1]])])
    allowed = np.setdiff1d(np.arange(30), data.non_negatives[1])  # 1000 draws cover all 26 candidates
    viol = allowed[d[allowed] < d[t.positive] + 10.0]
    expect = viol[np.argsort(d[viol], kind="stable")][:3]
    assert t.negatives.tolist() == expect.tolist()
    assert miner.negative_cache[1].tolist() == expect.tolist()


def test_miner_skips_query_without_violation_and_uses_negative_cache():
    data = _tuples()
    dbd = np.zeros((30, 2), np.float32)
    dbd[:, 0] = 100.0
    dbd[[1, 2]] = 0.0  # positives of query 1 sit on the query
    qd = np.zeros((4, 2), np.float32)
    miner = HardNegativeMiner(data, n_sample=5, n_candidates=100, n_neg=10)
    assert miner.mine(1, qd, dbd, np.random.default_rng(0)) is None
    dbd[29] = [0.1, 0.0]  # a violator that few samples find; the cache keeps it once found
    miner.negative_cache[1] = np.array([29])
    t = miner.mine(1, qd, dbd, np.random.default_rng(0))
    assert 29 in t.negatives.tolist()


def test_triplet_loss_equals_formula():
    g = torch.Generator().manual_seed(0)
    q, p = torch.randn(2, 5, generator=g), torch.randn(2, 5, generator=g)
    n = torch.randn(3, 5, generator=g)
    owner = torch.tensor([0, 0, 1])
    got = triplet_loss(q, p, n, owner)
    want = sum(max(0.0, float((q[o] - p[o]).norm() - (q[o] - n[j]).norm()) + math.sqrt(0.1))
               for j, o in enumerate(owner.tolist())) / 3
    assert math.isclose(float(got), want, rel_tol=1e-4, abs_tol=1e-6)
    assert math.isclose(MARGIN, math.sqrt(0.1))
    with pytest.raises(ValueError):
        triplet_loss(q, p, n[:0], owner[:0])


@pytest.mark.parametrize("n, d", [(40, 120), (150, 12)])
def test_pca_matches_svd_and_whitening_formulas(n, d):
    rng = np.random.default_rng(1)
    x = (rng.normal(size=(n, d)) * np.linspace(2, 0.2, d)).astype(np.float32)
    fit = fit_pca(x, 8)
    xc = x.astype(np.float64) - x.mean(0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    np.testing.assert_allclose(fit.singular_values, s[:8], rtol=1e-4)
    np.testing.assert_allclose(np.abs((fit.components * vt[:8]).sum(1)), 1.0, atol=1e-4)
    w, b = fit.whitening_matrix("code")
    np.testing.assert_allclose(w, (fit.components / np.sqrt(fit.singular_values.astype(np.float64) + 1e-9)[:, None]),
                               rtol=1e-5)
    np.testing.assert_allclose(b, -(w @ fit.mean), rtol=1e-4, atol=1e-5)
    layer = PCAWhitening.from_fit(fit)  # the unified network's layer takes the fit unchanged
    got = layer(torch.from_numpy(x[:5])).detach().numpy()
    np.testing.assert_allclose(got, fit.transform(x[:5]), rtol=1e-4, atol=1e-5)
    ws, _ = fit.whitening_matrix("standard")
    y = (xc @ ws.T.astype(np.float64))
    np.testing.assert_allclose(y.var(axis=0, ddof=1), 1.0, rtol=1e-3)  # standard whitening: unit variance
    out = fit.transform(x)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=1e-5)


def test_pca_rejects_too_few_samples_and_round_trips(tmp_path):
    with pytest.raises(TrainingDataError, match="needs at least 11 samples"):
        fit_pca(np.zeros((10, 50), np.float32), 10)
    with pytest.raises(TrainingDataError, match="rank"):
        fit_pca(np.ones((20, 50), np.float32) * np.arange(20)[:, None], 3)
    fit = fit_pca(np.random.default_rng(0).normal(size=(30, 20)).astype(np.float32), 4)
    back = PCAFit.load(fit.save(tmp_path / "pca.npz"))
    np.testing.assert_array_equal(back.components, fit.components)
    assert back.n_samples == 30


def test_sample_indices_with_replacement_seeded():
    a = sample_indices(50, 200, seed=123)
    assert a.shape == (200,) and a.max() < 50 and len(np.unique(a)) < 200
    assert np.array_equal(a, sample_indices(50, 200, seed=123))


def _bn_head():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 4, 1), torch.nn.BatchNorm2d(4), torch.nn.Flatten())


@pytest.mark.parametrize("bn_mode", ["train", "eval"])
def test_descriptor_net_branch_bn_mode(bn_mode):
    from baselines.training.description_branch import DescriptorNet

    frozen_bn = torch.nn.BatchNorm2d(3)
    head = _bn_head()
    net = DescriptorNet(frozen_bn, head, bn_mode=bn_mode).train()
    assert not frozen_bn.training  # BaseNet stays in eval mode either way
    assert head[1].training is (bn_mode == "train")
    assert head[0].training  # only batch norms change mode
    before = head[1].running_mean.clone(), head[1].weight.detach().clone()
    opt = torch.optim.SGD([p for p in head.parameters()], lr=0.1)
    x = torch.randn(4, 3, 2, 2) * 3 + 1
    net(x).pow(2).sum().backward()
    opt.step()
    stats_moved = not torch.equal(head[1].running_mean, before[0])
    assert stats_moved is (bn_mode == "train")
    assert not torch.equal(head[1].weight.detach(), before[1])  # affine weights are trained in both modes
    assert not net.eval().trained[1].training


def test_descriptor_net_rejects_unknown_bn_mode():
    from baselines.training.description_branch import DescriptorNet

    with pytest.raises(ValueError, match="bn_mode"):
        DescriptorNet(torch.nn.Identity(), _bn_head(), bn_mode="frozen")
