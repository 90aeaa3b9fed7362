"""Known answers for the BO engine: EI (Eq. 14), Proposition 1 (Eq. 20-21), L-hat (Eq. 23)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from botorch.models.deterministic import GenericDeterministicModel
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm

from codesign_bo.bo.acquisition import expected_improvement, log_expected_improvement
from codesign_bo.bo.penalization import (
    LocalPenalization,
    estimate_lipschitz,
    estimate_max,
    local_penalizer,
)
from codesign_bo.bo.surrogate import fit_gp, gp_hyperparameters


def _toy_gp(seed: int = 0, n: int = 8, d: int = 2):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64)
    R = torch.sin(5 * X[:, 0]) + torch.cos(3 * X[:, -1])
    return fit_gp(X, R), X, R


@settings(max_examples=30, deadline=None)
@given(
    mu=st.floats(-3, 3),
    sigma=st.floats(0.05, 3),
    best=st.floats(-3, 3),
)
def test_ei_closed_form_matches_monte_carlo(mu, sigma, best):
    rng = np.random.default_rng(1)
    samples = rng.normal(mu, sigma, size=400_000)
    improvement = np.maximum(samples - best, 0.0)
    mc = improvement.mean()
    exact = float(expected_improvement(np.array([mu]), np.array([sigma]), best)[0])
    # the MC error scale from the exact second moment E[I^2] (the sample's own spread is zero
    # far in the tail, where no sample improves)
    z = (mu - best) / sigma
    second = ((mu - best) ** 2 + sigma**2) * norm.cdf(z) + (mu - best) * sigma * norm.pdf(z)
    se = math.sqrt(max(second - exact**2, 0.0) / len(samples))
    assert abs(exact - mc) <= 5 * se + 1e-12


def test_ei_zero_sigma_is_plain_improvement():
    out = expected_improvement(np.array([1.0, -1.0]), np.array([0.0, 0.0]), 0.0)
    assert out.tolist() == [1.0, 0.0]


def test_botorch_log_ei_equals_closed_form_on_gp_posterior():
    gp, X, R = _toy_gp()
    test = torch.rand(50, 1, 2, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    best = float(R.max())
    post = gp.posterior(test)
    mu = post.mean.reshape(-1).detach().numpy()
    sigma = post.variance.sqrt().reshape(-1).detach().numpy()
    ref = expected_improvement(mu, sigma, best)
    got = log_expected_improvement(gp, best)(test).exp().detach().numpy()
    # BoTorch's log-EI uses a few float32 constants when torch's default dtype is float32
    assert np.allclose(got, ref, rtol=2e-5, atol=1e-12)


def test_proposition_1_by_hand():
    # L=2, M=1, mu_j=0.5, sigma_j=0.5, ||p - p_j|| = 0.5:
    # z = (2*0.5 - 1 + 0.5) / sqrt(2 * 0.25) = 1/sqrt(2), phi = erfc(-z)/2 = Phi_N(1)
    p = np.array([[0.5, 0.0]])
    val = local_penalizer(p, np.array([0.0, 0.0]), L=2.0, M=1.0, mu_j=0.5, sigma_j=0.5)[0]
    assert val == pytest.approx(norm.cdf(1.0), abs=1e-15)
    assert val == pytest.approx(0.8413447460685429, abs=1e-15)


def test_penalized_acquisition_matches_proposition_1():
    gp, X, R = _toy_gp(seed=2)
    M, L = estimate_max(R), 3.7
    centers = torch.tensor([[0.3, 0.6], [0.8, 0.2]], dtype=torch.float64)
    base = log_expected_improvement(gp, M)
    acq = LocalPenalization(gp, base, L=L, M=M, X_pending=centers)
    pts = torch.rand(40, 1, 2, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    with torch.no_grad():
        got = acq(pts) - base(pts)
        post = gp.posterior(centers.unsqueeze(-2))
        mu = post.mean.reshape(-1).numpy()
        sd = post.variance.sqrt().reshape(-1).numpy()
    expected = np.zeros(40)
    for j in range(2):
        # radius clamp: when mu_j > M the ball is empty (radius 0), i.e. mu_j -> M
        mu_j = min(mu[j], M)
        expected += np.log(
            local_penalizer(pts[:, 0].numpy(), centers[j].numpy(), L, M, mu_j, sd[j])
        )
    assert np.allclose(got.numpy(), expected, rtol=1e-8, atol=1e-8)
    # radii and widths as the class documents them
    assert np.allclose(acq.radii.numpy(), np.maximum((M - mu) / L, 0.0))
    assert np.allclose(acq.widths.numpy(), sd / L)


def test_penalized_acquisition_gradient_matches_finite_differences():
    gp, X, R = _toy_gp(seed=4)
    M = estimate_max(R)
    acq = LocalPenalization(
        gp,
        log_expected_improvement(gp, M),
        L=2.5,
        M=M,
        X_pending=torch.tensor([[0.4, 0.4]], dtype=torch.float64),
    )
    rng = torch.Generator().manual_seed(7)
    for _ in range(10):
        x = torch.rand(1, 1, 2, generator=rng, dtype=torch.float64).requires_grad_(True)
        (grad,) = torch.autograd.grad(acq(x).sum(), x)
        h = 1e-6
        fd = torch.zeros(2, dtype=torch.float64)
        with torch.no_grad():
            for i in range(2):
                e = torch.zeros_like(x)
                e[..., i] = h
                fd[i] = (acq(x + e) - acq(x - e)).sum() / (2 * h)
        assert torch.allclose(grad.reshape(-1), fd, rtol=1e-4, atol=1e-6)


def test_lipschitz_estimate_on_known_mean_gradient():
    # mu(p) = 3 sin(4 p1) + p2: ||grad mu|| = sqrt(144 cos^2(4 p1) + 1), maximal sqrt(145) at p1 = 0
    model = GenericDeterministicModel(
        lambda X: (3 * torch.sin(4 * X[..., 0]) + X[..., 1]).unsqueeze(-1)
    )
    X = torch.tensor([[0.5, 0.5], [0.7, 0.1]], dtype=torch.float64)
    R = torch.tensor([0.0, 0.1], dtype=torch.float64)
    est = estimate_lipschitz(model, X, R, n_samples=512, seed=1)
    assert est.L == pytest.approx(math.sqrt(145.0), rel=1e-6)
    # maximal where cos^2(4 p1) = 1: p1 = 0 or pi/4
    assert math.cos(4 * est.argmax[0]) ** 2 == pytest.approx(1.0, abs=1e-8)


def test_lipschitz_floor_is_the_data_slope_bound():
    model = GenericDeterministicModel(
        lambda X: torch.zeros(X.shape[:-1] + (1,), dtype=X.dtype) + 0 * X[..., :1]
    )
    X = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    R = torch.tensor([0.0, 2.0], dtype=torch.float64)
    est = estimate_lipschitz(model, X, R, n_samples=64)
    assert est.raw_max == pytest.approx(0.0, abs=1e-12)
    assert est.L == pytest.approx(2.0 / math.sqrt(2.0))


def test_warm_start_hyperparameters_round_trip():
    gp, X, R = _toy_gp(seed=6)
    hyper = gp_hyperparameters(gp)
    again = fit_gp(X, R, init=hyper)
    for k, v in gp_hyperparameters(again).items():
        assert np.allclose(v, hyper[k], rtol=1e-3, atol=1e-3), k
