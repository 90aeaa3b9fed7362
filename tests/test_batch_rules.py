"""The batch rules of bo/batch.py: shapes, bounds, no duplicates, seeds, pending points, optima,
the selection math of local penalization on its own, and the ``batch_rule`` setting."""

from __future__ import annotations

import pytest
import torch

from codesign_bo import BatchBayesianOptimizer, InvalidInputError, Space
from codesign_bo.bo import batch as B
from codesign_bo.bo.acquisition import log_expected_improvement
from codesign_bo.bo.optimizer import BATCH_RULE_NAMES

RULES = list(B.BATCH_RULES)


def _problem(d: int, n_obs: int = 6, pending: int = 0, seed: int = 0) -> B.BatchProblem:
    X = B.space_filling(d, n_obs + pending, seed, min_distance=1e-6)
    X, P = X[:n_obs], X[n_obs:]
    R = -((X - 0.3) ** 2).sum(-1)
    model, _ = B.fit_surrogate(X, R)
    base = log_expected_improvement(model, float(R.max()))
    return B.BatchProblem(model, X, R, base, pending=P, taken=torch.cat([X, P]))


def test_the_rule_names_are_the_public_contract():
    assert tuple(B.BATCH_RULES) == BATCH_RULE_NAMES
    assert BATCH_RULE_NAMES == ("local-penalization", "qlognei", "thompson", "random")


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("d", [1, 3])
def test_shape_bounds_no_duplicates_and_seed_determinism(rule, d):
    problem = _problem(d, pending=2)
    a = B.choose_batch(rule, problem, 3, seed=7)
    b = B.choose_batch(rule, problem, 3, seed=7)
    assert a.X.shape == (3, d) and a.X.dtype == torch.float64
    assert bool(((a.X >= 0) & (a.X <= 1)).all())
    assert torch.equal(a.X, b.X)  # same seed, same batch
    assert a.diagnostics == b.diagnostics
    assert torch.pdist(a.X).min() > problem.min_distance  # no two alike
    assert torch.cdist(a.X, problem.taken).min() > problem.min_distance  # nothing taken again
    if rule != "local-penalization" or d > 1:  # the 1-D grid is deterministic by design
        c = B.choose_batch(rule, problem, 3, seed=8)
        assert not torch.equal(a.X, c.X)


@pytest.mark.parametrize("rule", ["local-penalization", "qlognei"])
def test_a_pending_point_at_the_best_spot_pushes_the_batch_away(rule):
    X = torch.tensor([[0.0], [0.2], [0.6], [0.8], [1.0]], dtype=torch.float64)
    R = -((X.squeeze(-1) - 0.4) ** 2)
    model, _ = B.fit_surrogate(X, R, noise_free=True)
    base = log_expected_improvement(model, float(R.max()))
    free = B.BatchProblem(model, X, R, base, pending=X[:0], taken=X)
    x0 = B.choose_batch(rule, free, 1, seed=0).X[0]
    assert abs(float(x0[0]) - 0.4) < 0.05  # the unpenalized choice: the gap's middle
    pend = x0[None]
    busy = B.BatchProblem(model, X, R, base, pending=pend, taken=torch.cat([X, pend]))
    x1 = B.choose_batch(rule, busy, 1, seed=0).X[0]
    assert abs(float(x1[0] - x0[0])) > 0.02, (x0, x1)


def test_local_penalization_greedy_steps_recomputed_by_hand():
    """Each point's recorded value is log EI plus the log penalizers of the earlier points
    (Eq. 16 in log form, Prop. 1 with sigma at the centre), and maximizes it on the 1-D grid."""
    X = torch.tensor([[0.05], [0.3], [0.55], [0.7], [0.95]], dtype=torch.float64)
    R = torch.sin(7 * X.squeeze(-1))
    model, _ = B.fit_surrogate(X, R)
    base = log_expected_improvement(model, float(R.max()))
    problem = B.BatchProblem(model, X, R, base, pending=X[:0], taken=X)
    choice = B.local_penalization(problem, 3, seed=1)
    L, M = choice.diagnostics["L"], float(R.max())
    post = model.posterior(choice.X.unsqueeze(-2))
    mu, sd = post.mean.reshape(-1), post.variance.sqrt().reshape(-1)
    r = ((M - mu) / L).clamp_min(0)
    assert choice.diagnostics["radii"] == pytest.approx(r.tolist(), rel=1e-9, abs=1e-12)
    assert choice.diagnostics["widths"] == pytest.approx((sd / L).tolist(), rel=1e-9)
    grid = torch.linspace(0, 1, B.GRID_1D + 1, dtype=torch.float64).reshape(-1, 1, 1)
    for k in range(3):

        def value(p, k=k):
            with torch.no_grad():
                v = base(p)
            for j in range(k):
                dist = (p.reshape(-1) - choice.X[j, 0]).abs()
                v = v + torch.special.log_ndtr((dist - r[j]) / (sd[j] / L))
            return v

        got = choice.diagnostics["log_acquisition"][k]
        assert got == pytest.approx(float(value(choice.X[k].reshape(1, 1, 1))), rel=1e-6)
        assert got >= float(value(grid).max()) - 1e-9


def test_duplicate_guard_replaces_a_taken_choice_with_the_best_new_point():
    X = torch.tensor([[0.1], [0.5], [0.9]], dtype=torch.float64)
    R = -((X.squeeze(-1) - 0.3) ** 2)
    model, _ = B.fit_surrogate(X, R)
    base = log_expected_improvement(model, float(R.max()))
    # every grid point of the 1-D search is "taken" within a huge min_distance except [0.97, 1]
    problem = B.BatchProblem(
        model,
        X,
        R,
        base,
        pending=X[:0],
        taken=torch.tensor([[0.0]], dtype=torch.float64),
        min_distance=0.97,
    )
    choice = B.local_penalization(problem, 1, seed=0)
    assert float(choice.X[0, 0]) > 0.97


def test_thompson_without_pending_still_excludes_taken_points():
    problem = _problem(2, n_obs=5)
    X = B.thompson(problem, 8, seed=3).X
    assert torch.cdist(X, problem.taken).min() > problem.min_distance
    assert len(torch.unique(X, dim=0)) == 8


BOWL_SPACE = Space({"x1": (-2.0, 3.0), "x2": (0.0, 4.0)})


def bowl(d):
    """A simple function: minimum 0 at (1, 2)."""
    return (d["x1"] - 1.0) ** 2 + 0.5 * (d["x2"] - 2.0) ** 2


# (rule, batches of 3 after the 2 initial designs, largest cost allowed; the bowl's range is ~9)
BUDGETS = [
    ("local-penalization", 5, 0.05),
    ("qlognei", 5, 0.05),
    ("thompson", 5, 0.1),
    ("random", 15, 0.5),
]


@pytest.mark.parametrize(("rule", "iterations", "budget"), BUDGETS)
def test_each_rule_finds_the_optimum_of_a_bowl_within_its_budget(rule, iterations, budget):
    opt = BatchBayesianOptimizer(BOWL_SPACE, batch_size=3, seed=0, batch_rule=rule)
    for _ in range(iterations + 1):
        designs = opt.ask()
        opt.tell(designs, [bowl(d) for d in designs])
    assert opt.batches[-1]["rule"] == rule
    assert len(opt.history) == 2 + 3 * iterations
    assert opt.best[1] < budget


@pytest.mark.parametrize("rule", RULES)
def test_state_dict_keeps_the_rule_and_ask_on_is_exact(rule):
    from codesign_bo.execution import SerialExecutor

    def strip(rec):
        return {k: v for k, v in rec.items() if k != "wall_time_s"}

    local = BatchBayesianOptimizer(BOWL_SPACE, batch_size=2, seed=4, batch_rule=rule)
    remote = BatchBayesianOptimizer(BOWL_SPACE, batch_size=2, seed=4, batch_rule=rule)
    for _ in range(3):
        da, db = local.ask(), remote.ask_on(SerialExecutor())
        assert da == db and strip(local.batches[-1]) == strip(remote.batches[-1])
        local.tell(da, [bowl(d) for d in da])
        remote.tell(db, [bowl(d) for d in db])
    state = local.state_dict()
    assert state["settings"]["batch_rule"] == rule
    rebuilt = BatchBayesianOptimizer.from_state_dict(state)
    assert rebuilt.batch_rule == rule and rebuilt.ask() == local.ask()


@pytest.mark.parametrize("bad", ["lp", "", None, 3, "Thompson"])
def test_an_unknown_batch_rule_is_refused_by_name(bad):
    with pytest.raises(InvalidInputError, match="batch_rule"):
        BatchBayesianOptimizer(BOWL_SPACE, batch_rule=bad)


def test_a_state_without_batch_rule_rebuilds_with_local_penalization():
    opt = BatchBayesianOptimizer(BOWL_SPACE, batch_size=2, seed=0)
    state = opt.state_dict()
    del state["settings"]["batch_rule"]
    assert BatchBayesianOptimizer.from_state_dict(state).batch_rule == "local-penalization"


def test_a_warm_start_no_fit_can_leave_falls_back_to_the_cold_fit(monkeypatch):
    """BoTorch's ModelFittingError from the warm-started fit: the cold fit decides (a lab-only
    bat-lab run had ended there); when every fit fails the error is still raised."""
    from botorch.exceptions.errors import ModelFittingError

    X = B.space_filling(2, 8, 0, min_distance=1e-6)
    R = -((X - 0.3) ** 2).sum(-1)
    _, first = B.fit_surrogate(X[:4], R[:4])
    previous = {**first, "cold_fit_n": 4}  # 8 < 2 * 5: a warm fit alone, normally
    real = B._sur.fit_gp

    def warm_fails(*args, init=None, **kwargs):
        if init is not None:
            raise ModelFittingError("All attempts to fit the model have failed.")
        return real(*args, **kwargs)

    _, normal = B.fit_surrogate(X[:7], R[:7], previous=previous)
    assert normal["start"] == "warm"
    monkeypatch.setattr(B._sur, "fit_gp", warm_fails)
    model, info = B.fit_surrogate(X[:7], R[:7], previous=previous)
    assert info["start"] == "cold" and info["cold_fit_n"] == 7
    cold = real(X[:7], R[:7])
    assert B._sur.gp_hyperparameters(model) == B._sur.gp_hyperparameters(cold)

    def all_fail(*args, **kwargs):
        raise ModelFittingError("All attempts to fit the model have failed.")

    monkeypatch.setattr(B._sur, "fit_gp", all_fail)
    with pytest.raises(ModelFittingError):
        B.fit_surrogate(X[:7], R[:7], previous=previous)
