"""The noise-aware inner and outer loops on known noisy functions (posterior best, unbiased
estimates, learned noise, Eq. 24 on estimates) and unchanged behaviour when off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from codesign_bo import BatchBayesianOptimizer, ConvergenceRule, Space
from codesign_bo.errors import InvalidInputError
from codesign_bo.nested.inner import OnlineTuner
from codesign_bo.nested.protocols import WindowResult
from codesign_bo.nested.windows import WindowSchedule

THETA = Space({"theta": (0.0, 20.0)})
SCHEDULE = WindowSchedule(settle_s=20.0, perform_s=40.0, experiment_s=1200.0)
NOISE_HALF_WIDTH = 0.5  # uniform noise of +-0.5 on J ~ 16 (3 %), as measured in issue 16
TRUE_NOISE_SD = NOISE_HALF_WIDTH / math.sqrt(3.0)


def true_j(theta: float, theta_star: float) -> float:
    return 16.0 + 0.02 * (theta - theta_star) ** 2


class NoisyWindows:
    """A session answering the window at theta with J(theta) plus uniform noise."""

    def __init__(self, theta_star: float, rng: np.random.Generator) -> None:
        self.theta_star, self.rng = theta_star, rng

    def run_window(self, control, settle_s, perform_s):
        noise = self.rng.uniform(-NOISE_HALF_WIDTH, NOISE_HALF_WIDTH)
        return WindowResult(True, true_j(control["theta"], self.theta_star) + noise)

    def close(self):
        pass


def _inner_runs(n_seeds: int, **settings):
    out = []
    for seed in range(n_seeds):
        rng = np.random.default_rng(1000 + seed)
        theta_star = float(rng.uniform(6.0, 14.0))
        tuner = OnlineTuner(THETA, SCHEDULE, seed=seed, **settings)  # 20 windows
        res = tuner.run(NoisyWindows(theta_star, rng))
        theta = res.best_control["theta"]
        out.append((res, theta_star, res.best_cost - true_j(theta, theta_star)))
    return out


@pytest.fixture(scope="module")
def inner_raw():
    return _inner_runs(16)


@pytest.fixture(scope="module")
def inner_aware():
    return _inner_runs(16, noise_aware=True)


def _mean_se(x):
    x = np.asarray(x, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))


def test_raw_best_is_biased_low(inner_raw):
    mean, se = _mean_se([b for _, _, b in inner_raw])
    assert mean < -2 * se  # the winner's curse the issue measured
    assert all(
        r.best_cost_se is None and "best_cost_se" not in r.to_dict() for r, _, _ in inner_raw
    )


def test_noise_aware_inner_estimate_is_unbiased(inner_aware, inner_raw):
    mean, se = _mean_se([b for _, _, b in inner_aware])
    raw_mean, _ = _mean_se([b for _, _, b in inner_raw])
    assert abs(mean) < 2 * se, (mean, se)
    assert abs(mean) < abs(raw_mean) / 2


def test_noise_aware_inner_learns_the_noise_and_finds_the_minimizer(inner_aware):
    noise = np.median([r.noise_sd for r, _, _ in inner_aware])
    assert 0.5 * TRUE_NOISE_SD < noise < 2.0 * TRUE_NOISE_SD, noise
    dist = np.median([abs(r.best_control["theta"] - ts) for r, ts, _ in inner_aware])
    assert dist < 2.0, dist
    for r, _, _ in inner_aware:
        flown = [w.control for w in r.windows if w.success]
        assert r.best_control in flown  # the best among the settings flown
        assert r.best_sample_cost == min(w.cost for w in r.windows if w.success)
        assert 0 < r.best_cost_se < TRUE_NOISE_SD  # the mean of several samples


def test_noise_aware_inner_estimate_is_the_posterior_mean_at_the_best():
    rng = np.random.default_rng(3)
    tuner = OnlineTuner(THETA, SCHEDULE, seed=3, max_windows=8, noise_aware=True)
    res = tuner.run(NoisyWindows(9.0, rng))
    opt = BatchBayesianOptimizer(THETA, seed=0, noise_aware=True, failures="worst")
    ok = [w for w in res.windows if w.success]
    # the same data, told as outside data: the estimate only depends on them (cold fit)
    opt.tell([w.control for w in ok], [w.cost for w in ok], allow_unasked=True)
    means, sds = opt.predict([w.control for w in ok])
    k = int(np.argmin(means))
    assert ok[k].control == res.best_control
    assert means[k] == pytest.approx(res.best_cost, rel=1e-3)
    assert sds[k] == pytest.approx(res.best_cost_se, rel=0.2)


def test_confirm_window_reflies_the_chosen_setting():
    rng = np.random.default_rng(5)
    tuner = OnlineTuner(
        THETA, SCHEDULE, seed=5, max_windows=8, noise_aware=True, confirm_window=True
    )
    res = tuner.run(NoisyWindows(11.0, rng))
    assert res.confirmed is True
    assert len(res.windows) <= 8
    last = res.windows[-1]
    assert last.control == res.best_control
    assert last.control in [w.control for w in res.windows[:-1]]
    # without noise-awareness the confirmation window's own cost is the result
    rng = np.random.default_rng(5)
    plain = OnlineTuner(THETA, SCHEDULE, seed=5, max_windows=8, confirm_window=True)
    res = plain.run(NoisyWindows(11.0, rng))
    assert res.best_cost == res.windows[-1].cost and res.confirmed


# ------------------------------------------------------------------ outer loop
X_SPACE = Space({"x": (0.0, 1.0)})


def _quadratic_data(seed: int, n: int = 12):
    rng = np.random.default_rng(seed)
    xs = np.linspace(0.02, 0.98, n) + rng.uniform(-0.02, 0.02, n)
    sd = rng.uniform(0.05, 0.2, n)  # each design's estimate has its own standard error
    truth = 1.0 + (xs - 0.37) ** 2
    return xs, truth, truth + sd * rng.standard_normal(n), sd


def test_outer_gp_takes_the_estimates_variances():
    xs, _truth, y, sd = _quadratic_data(0)
    opt = BatchBayesianOptimizer(X_SPACE, seed=0, noise_aware=True)
    opt.tell([{"x": float(x)} for x in xs], list(y), allow_unasked=True, variances=list(sd**2))
    opt.posterior_best()
    model = next(iter(opt._fits.values()))[0]
    from gpytorch.likelihoods import FixedNoiseGaussianLikelihood

    assert isinstance(model.likelihood, FixedNoiseGaussianLikelihood)
    scale = float(model.outcome_transform.stdvs.reshape(()))
    noise = model.likelihood.noise.detach().reshape(-1).numpy() * scale**2
    np.testing.assert_allclose(noise, sd**2, rtol=1e-9)
    assert opt.posterior_best().noise_sd is None  # given, not learned


def test_noise_aware_outer_best_is_unbiased_and_raw_best_is_not():
    aware, raw, dist = [], [], []
    for seed in range(30):
        xs, truth, y, sd = _quadratic_data(seed)
        opt = BatchBayesianOptimizer(X_SPACE, seed=seed, noise_aware=True)
        designs = [{"x": float(x)} for x in xs]
        opt.tell(designs, list(y), allow_unasked=True, variances=list(sd**2))
        pb = opt.posterior_best()
        k = next(i for i, d in enumerate(designs) if d == pb.design)
        aware.append(pb.cost - truth[k])
        dist.append(abs(pb.design["x"] - 0.37))
        j = int(np.argmin(y))
        raw.append(y[j] - truth[j])
    mean, se = _mean_se(aware)
    raw_mean, raw_se = _mean_se(raw)
    assert raw_mean < -2 * raw_se, (raw_mean, raw_se)  # measured: -0.244 +- 0.019
    # choosing the lowest of 12 posterior means still selects a little (measured -0.049 +-
    # 0.013 here, where the estimates' errors are a third of the function's spread near its
    # minimum): a fifth of the raw best's bias
    assert abs(mean) < abs(raw_mean) / 4, (mean, se, raw_mean)
    assert np.median(dist) < 0.1


def test_eq24_on_the_estimates():
    opt = BatchBayesianOptimizer(
        X_SPACE, seed=0, noise_aware=True, convergence=ConvergenceRule(epsilon=1e-3, n=2)
    )
    rng = np.random.default_rng(0)
    for _ in range(5):
        batch = opt.ask()
        opt.tell(batch, [1 + (d["x"] - 0.4) ** 2 + 0.1 * rng.standard_normal() for d in batch])
    seq = opt.best_per_iteration()
    assert len(seq) == 5
    for i, value in enumerate(seq):  # the posterior best with the data up to iteration i
        assert value == opt._estimate(i).cost
    assert seq[-1] == opt.best[1] == opt.posterior_best().cost
    # a raw best that stopped moving is no convergence while the estimate is uncertain
    status = opt.status()
    assert not status.converged and opt.posterior_best().se > 1e-3
    plain = ConvergenceRule(epsilon=1e-3, n=2)
    assert plain.is_converged([1.0, 0.9, 0.9, 0.9])
    assert not plain.is_converged([1.0, 0.9, 0.9, 0.9], standard_error=0.05)
    assert plain.is_converged([1.0, 0.9, 0.9, 0.9], standard_error=1e-4)


def test_noise_aware_optimizer_rebuilds_exactly():
    opt = BatchBayesianOptimizer(X_SPACE, batch_size=2, seed=4, noise_aware=True)
    for _ in range(3):
        batch = opt.ask()
        opt.tell(batch, [(d["x"] - 0.2) ** 2 for d in batch], variances=[1e-3, 4e-3])
    state = opt.state_dict()
    assert state["settings"]["noise_aware"] is True
    assert all("variance" in h for h in state["history"])
    again = BatchBayesianOptimizer.from_state_dict(state)
    assert again.ask() == opt.ask()
    assert again.posterior_best() == opt.posterior_best()


def test_off_is_unchanged_and_variances_are_ignored():
    def run(**kw):
        opt = BatchBayesianOptimizer(X_SPACE, batch_size=2, seed=7, **kw)
        for _ in range(3):
            batch = opt.ask()
            opt.tell(
                batch,
                [(d["x"] - 0.6) ** 2 for d in batch],
                **({"variances": [0.5, 0.5]} if "noise_aware" in kw else {}),
            )
        return opt

    plain, off = run(), run(noise_aware=False)
    assert off.ask() == plain.ask()
    assert off.best == plain.best and off.status() == plain.status()
    assert "noise_aware" not in plain.state_dict()["settings"]
    assert "variance" not in plain.history[0]


@pytest.mark.parametrize("variances", [[-1.0], [math.nan], ["a"], [1.0, 2.0], [math.inf]], ids=repr)
def test_bad_variances_are_refused(variances):
    opt = BatchBayesianOptimizer(X_SPACE, seed=0, noise_aware=True)
    (d,) = opt.ask(1)
    with pytest.raises(InvalidInputError, match="variances"):
        opt.tell([d], [1.0], variances=variances)
    assert opt.pending == [d]


def test_bad_settings_are_refused():
    with pytest.raises(InvalidInputError, match="noise_aware"):
        BatchBayesianOptimizer(X_SPACE, noise_aware="yes")
    with pytest.raises(InvalidInputError, match="confirm_window"):
        OnlineTuner(THETA, SCHEDULE, confirm_window=1)
    from codesign_bo import NestedCoDesign
    from codesign_bo.plants.toy import FirstOrderToyPlant

    with pytest.raises(InvalidInputError, match="noise_aware"):
        NestedCoDesign(FirstOrderToyPlant(), strategy="doe-es", noise_aware=True)


# ------------------------------------------------------------------ nested loop
def _toy_codesign(plant, store=None, **kw):
    from codesign_bo import NestedCoDesign

    return NestedCoDesign(
        plant,
        batch_size=2,
        schedule=WindowSchedule(settle_s=12.0, perform_s=10.0, experiment_s=110.0),
        executor="serial",
        store=store,
        convergence=ConvergenceRule(epsilon=1e-2, relative=True, max_iterations=2),
        seed=3,
        **kw,
    )


def test_nested_noise_aware_follows_the_plant_and_survives_a_resume(tmp_path):
    from codesign_bo.journal import optimizer_rows
    from codesign_bo.plants.toy import FirstOrderToyPlant, NoisyToyPlant
    from codesign_bo.settings import CoDesignSettings
    from codesign_bo.store import Store

    plain = _toy_codesign(FirstOrderToyPlant())
    assert not plain.noise_aware and plain.config()["noise_aware"] is False
    # a run stored before the setting existed matches it at its default
    assert CoDesignSettings.default_config()["noise_aware"] is False
    noisy = _toy_codesign(NoisyToyPlant(seed=3), store=tmp_path / "s.sqlite")
    assert noisy.noise_aware and noisy.confirm_window and noisy.config()["noise_aware"]
    result = noisy.run()
    assert result.best_cost_se is not None and "best_cost_se" in result.to_dict()
    with Store(tmp_path / "s.sqlite") as store:
        run = store.find_run("codesign")
        history, _ = optimizer_rows(store, run.id)
        evals = {e.id: e for e in store.evaluations(run.id)}
    done = [h for h in history if h["state"] == "complete"]
    assert done and all(
        h["variance"] == pytest.approx(evals[h["id"]].result["best_cost_se"] ** 2) for h in done
    )
    for h in done:  # each design's cost is its inner loop's estimate, flown to the budget
        r = evals[h["id"]].result
        assert r["confirmed"] and r["best_cost_se"] > 0 and h["cost"] == r["best_cost"]
    again = _toy_codesign(NoisyToyPlant(seed=3), store=tmp_path / "s.sqlite").run(resume=True)
    assert (again.best_design, again.best_cost, again.best_cost_se) == (
        result.best_design,
        result.best_cost,
        result.best_cost_se,
    )


# ---------------------------------------------------------------- far-worse windows
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from codesign_bo.bo.optimizer import OUTLIER_CAP, capped_costs  # noqa: E402
from codesign_bo.nested.inner import MIN_WINDOWS_FOR_SE  # noqa: E402


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=0, max_size=40))
def test_capping_only_lowers_the_far_worse_and_keeps_the_order(costs):
    out = capped_costs(costs)
    assert len(out) == len(costs)
    assert all(o <= c for o, c in zip(out, costs, strict=True))
    if len(costs) < 3:
        assert out == costs
        return
    med = float(np.median(costs))
    assert all(o == c for o, c in zip(out, costs, strict=True) if c <= med)  # the better half
    for i in range(len(costs)):  # monotone: a worse cost never becomes a better one
        for j in range(len(costs)):
            if costs[i] <= costs[j]:
                assert out[i] <= out[j]
    assert max(out) == out[int(np.argmax(costs))]  # the worst stays the worst


#: The windows of the flight behind bat-lab's runaway estimate (seed 21, mismatch none, design
#: 28 of the noise-aware co-design): trim pitch (deg) and J; its four failed windows left out.
FLIGHT_28 = [(0.82, 23.43), (4.89, 19.28), (4.62, 19.74), (4.4, 18.97), (3.99, 17.99),
             (3.31, 19.36), (20.0, 423.36)]  # fmt: skip


def test_a_far_worse_window_is_not_taken_for_noise():
    """That flight's GP took the window of J = 423 for noise (a learned noise sd of 5.6 here,
    67 with its failures): it reported J = 16.6 +- 3.4 here, 6.2 +- 38 in the run, below every
    window flown.  Capped, the noise is the windows' scatter and the estimate stays with them."""
    opt = BatchBayesianOptimizer(Space({"theta_sp": (0.0, 20.0)}), seed=0, noise_aware=True)
    opt.tell([{"theta_sp": t} for t, _ in FLIGHT_28], [j for _, j in FLIGHT_28],
             allow_unasked=True)  # fmt: skip
    pb = opt.posterior_best()
    normal = [j for _, j in FLIGHT_28 if j < 100]
    assert min(normal) - 0.5 < pb.cost < max(normal)
    assert pb.se < 0.5 and pb.noise_sd < 1.0
    assert pb.design["theta_sp"] < 20.0


def test_a_flight_too_short_to_estimate_its_noise_reports_no_standard_error():
    rng = np.random.default_rng(7)
    for n in (MIN_WINDOWS_FOR_SE - 1, MIN_WINDOWS_FOR_SE):
        tuner = OnlineTuner(THETA, SCHEDULE, seed=0, noise_aware=True, max_windows=n)
        res = tuner.run(NoisyWindows(10.0, rng))
        assert (res.best_cost_se is None) == (n < MIN_WINDOWS_FOR_SE)


def test_an_estimate_without_a_variance_gets_the_others_median_not_zero():
    sd = {}
    for v in (None, 0.0, 0.04):
        opt = BatchBayesianOptimizer(Space({"x": (0.0, 1.0)}), seed=0, noise_aware=True)
        xs = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
        costs = [16.0 + 40.0 * (x - 0.5) ** 2 for x in xs]
        variances = [0.04] * 4 + [v] + [0.04] * 4
        opt.tell([{"x": x} for x in xs], costs, variances=variances, allow_unasked=True)
        sd[v] = opt.predict([{"x": 0.5}])[1][0]
    assert sd[None] == pytest.approx(sd[0.04])  # as uncertain as the others' estimates
    assert sd[0.0] < sd[None] / 2  # an exact value told as such stays exact
    assert OUTLIER_CAP == 5.0


def test_the_standard_error_never_collapses_below_that_of_the_mean_of_the_data():
    """bat-lab runs reported standard errors of 0.0003 and 0.0007 and stopped early: the outer
    GP's output scale had gone to zero.  The floor is the standard error of the observations'
    weighted mean, sqrt(1 / sum(1 / var_i))."""
    opt = BatchBayesianOptimizer(Space({"x": (0.0, 1.0)}), seed=0, noise_aware=True)
    xs = [0.1, 0.3, 0.5, 0.7, 0.9]
    opt.tell([{"x": x} for x in xs], [16.0] * 5, variances=[0.04] * 5, allow_unasked=True)
    assert opt.predict([{"x": 0.5}])[1][0] < 0.01  # the latent posterior alone: collapsed
    assert opt.posterior_best().se == pytest.approx(math.sqrt(0.04 / 5), rel=1e-6)
    # learned noise: at least noise_sd / sqrt(n)
    rng = np.random.default_rng(3)
    learned = BatchBayesianOptimizer(THETA, seed=0, noise_aware=True)
    thetas = np.linspace(0.0, 20.0, 12)
    learned.tell([{"theta": float(t)} for t in thetas],
                 [16.0 + float(rng.normal(0.0, 0.3)) for _ in thetas], allow_unasked=True)  # fmt: skip
    pb = learned.posterior_best()
    assert pb.se >= pb.noise_sd / math.sqrt(12) - 1e-12
