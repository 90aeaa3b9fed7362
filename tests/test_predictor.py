"""GPPredictor (the fast posterior of Eq. 10 and 11) against GPyTorch's own ``model.posterior``."""

from __future__ import annotations

import pytest
import torch
from botorch.acquisition.analytic import LogExpectedImprovement
from hypothesis import given, settings
from hypothesis import strategies as st

from codesign_bo.bo.acquisition import log_expected_improvement
from codesign_bo.bo.feasibility import feasibility_probability, fit_feasibility
from codesign_bo.bo.penalization import posterior_mean_gradient_norm
from codesign_bo.bo.surrogate import GPPredictor, fit_gp


def _data(seed: int, n: int, d: int):
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64)
    R = torch.sin(4 * X).sum(-1) + 0.05 * torch.randn(n, generator=g, dtype=torch.float64)
    Z = torch.rand(40, d, generator=g, dtype=torch.float64)
    return X, R, Z


# GPyTorch rounds negative variances (at the data of a noise-free GP) up to 1e-10 and warns;
# GPPredictor clamps them at 0: the tolerances below cover the difference
@pytest.mark.filterwarnings("ignore:Negative variance values detected")
@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 25),
    d=st.integers(1, 4),
    kernel=st.sampled_from(["se", "matern52"]),
    noise_free=st.booleans(),
)
def test_mean_and_variance_equal_gpytorch_posterior(seed, n, d, kernel, noise_free):
    X, R, Z = _data(seed, n, d)
    model = fit_gp(X, R, kernel=kernel, noise_free=noise_free)
    post = model.posterior(Z.unsqueeze(-2))
    mean, var = GPPredictor(model)(Z.unsqueeze(-2))  # b x 1 x d -> b x 1
    ref_mean = post.mean.reshape(mean.shape)
    ref_var = post.variance.reshape(var.shape)
    scale = float(R.std()) if n > 1 else 1.0
    assert torch.allclose(mean, ref_mean, rtol=1e-9, atol=1e-9 * scale)
    assert torch.allclose(var, ref_var, rtol=1e-7, atol=1e-10 * scale**2)
    # at the data, a noise-free GP interpolates: variance small against the prior's
    if noise_free and n > 1:
        _, at_data = GPPredictor(model)(X)
        assert float(at_data.max()) < 1e-4 * float(model.covar_module.outputscale) * scale**2


def test_gradients_equal_gpytorch_posterior():
    X, R, Z = _data(3, 12, 3)
    model = fit_gp(X, R)
    predict = GPPredictor(model)
    z1 = Z.clone().requires_grad_(True)
    z2 = Z.clone().requires_grad_(True)
    mean, var = predict(z1)
    (g1,) = torch.autograd.grad((mean + var.sqrt()).sum(), z1)
    post = model.posterior(z2.unsqueeze(-2))
    (g2,) = torch.autograd.grad((post.mean + post.variance.sqrt()).sum(), z2)
    assert torch.allclose(g1, g2, rtol=1e-7, atol=1e-9)


def test_log_ei_and_its_gradient_equal_botorch():
    X, R, Z = _data(5, 10, 2)
    model = fit_gp(X, R)
    ours = log_expected_improvement(model, best_f=float(R.max()))
    plain = LogExpectedImprovement(model, best_f=float(R.max()))
    z1 = Z.unsqueeze(-2).clone().requires_grad_(True)
    z2 = Z.unsqueeze(-2).clone().requires_grad_(True)
    a, b = ours(z1), plain(z2)
    assert torch.allclose(a, b, rtol=1e-9, atol=1e-9)
    (ga,) = torch.autograd.grad(a.sum(), z1)
    (gb,) = torch.autograd.grad(b.sum(), z2)
    assert torch.allclose(ga, gb, rtol=1e-6, atol=1e-8)


def test_mean_gradient_norm_matches_finite_differences():
    X, R, Z = _data(8, 9, 2)
    model = fit_gp(X, R)
    norms = posterior_mean_gradient_norm(model, Z[:5])
    h = 1e-6
    with torch.no_grad():
        mu = lambda P: model.posterior(P.unsqueeze(-2)).mean.reshape(-1)  # noqa: E731
        fd = torch.stack(
            [(mu(Z[:5] + h * e) - mu(Z[:5] - h * e)) / (2 * h) for e in torch.eye(2).double()], -1
        )
    assert torch.allclose(norms, fd.norm(dim=-1), rtol=1e-5, atol=1e-7)


def test_feasibility_probability_equals_the_label_posterior():
    X, _, Z = _data(2, 14, 2)
    ok = X[:, 0] < 0.6
    model = fit_feasibility(X, ok)
    post = model.posterior(Z)
    ref = torch.distributions.Normal(0.0, 1.0).cdf(
        post.mean.squeeze(-1) / post.variance.squeeze(-1).sqrt()
    )
    assert torch.allclose(feasibility_probability(model, Z), ref, rtol=1e-8, atol=1e-12)


def test_other_models_go_through_their_own_posterior():
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize

    from codesign_bo import InvalidInputError

    X, R, Z = _data(4, 8, 2)
    model = SingleTaskGP(X * 10.0, R.unsqueeze(-1), input_transform=Normalize(d=2)).eval()
    assert not GPPredictor.supports(model)
    with pytest.raises(InvalidInputError, match="model"):
        GPPredictor(model)
    z = (10.0 * Z).unsqueeze(-2)
    ours = log_expected_improvement(model, best_f=float(R.max()))
    assert torch.allclose(ours(z), LogExpectedImprovement(model, best_f=float(R.max()))(z))
    assert posterior_mean_gradient_norm(model, 10.0 * Z[:3]).shape == (3,)
