"""Tests of jaxdt.twin.gpr, eqs. (23)-(26), against NumPy/SciPy, scikit-learn and tinygp.

Compilations dominate the runtime, so the fits share a few shapes: capacity C = 150
with fit_subset = 128 (cold fits), C = 30 (the unpadded reference) and small fits
with fixed hyperparameters (num_steps=0, no optimiser).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.spatial
import tinygp
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel

from jaxdt.twin import gpr

CAPACITY = 150
SUBSET = 128
FIXED = gpr.GPParams(amplitude=1.3, length_scale=0.6, noise=0.05)
TRACES = {"fit": 0, "predict": 0}


@pytest.fixture(scope="module", autouse=True)
def count_traces():
    """Route the public entry points through jitted bodies that count their traces."""
    original = gpr._fit_jit, gpr._predict_jit

    def fit_body(*args, **kwargs):
        TRACES["fit"] += 1
        return gpr._fit(*args, **kwargs)

    def predict_body(*args):
        TRACES["predict"] += 1
        return gpr._predict(*args)

    gpr._fit_jit = jax.jit(fit_body, static_argnames=("num_steps", "fit_subset", "tol"))
    gpr._predict_jit = jax.jit(predict_body)
    yield
    gpr._fit_jit, gpr._predict_jit = original


def field(X):
    """A smooth 2-D test function of inputs in [0, 10]^2."""
    return 3.0 + np.sin(0.7 * X[:, 0]) * np.cos(0.4 * X[:, 1]) + 0.05 * X[:, 0]


def sample_gp(rng, n, length_scale, amplitude, noise_std):
    """n noisy draws at uniform inputs in [0, 10]^2 of a GP with kernel (23)."""
    X = rng.uniform(0, 10, (n, 2))
    K = amplitude**2 * np.exp(
        -0.5 * scipy.spatial.distance.cdist(X, X, "sqeuclidean") / length_scale**2
    )
    f = np.linalg.cholesky(K + 1e-8 * np.eye(n)) @ rng.normal(size=n)
    return X, f + noise_std * rng.normal(size=n)


@pytest.fixture(scope="module")
def buffer():
    """A C = 150 buffer, 30 valid slots scattered through it, garbage in the rest."""
    rng = np.random.default_rng(1)
    X = rng.uniform(0, 10, (CAPACITY, 2))
    y = field(X) + 0.05 * rng.normal(size=CAPACITY)
    valid = np.zeros(CAPACITY, bool)
    valid[rng.choice(CAPACITY, 30, replace=False)] = True
    X_pad, y_pad = X.copy(), y.copy()
    X_pad[~valid], y_pad[~valid] = np.nan, 1e6
    return dict(X=X, y=y, valid=valid, X_pad=X_pad, y_pad=y_pad)


def cold_fit(X, y, mask=None):
    return gpr.fit(X, y, mask, fit_subset=SUBSET)


def host(tree):
    """Float64 NumPy copies, so test arithmetic stays float64 outside `jax.enable_x64`."""
    return jax.tree.map(np.asarray, tree)


def test_posterior_matches_direct_solve_and_sklearn():
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 10, (40, 2))
    y = field(X) + 0.1 * rng.normal(size=40)
    Xq = rng.uniform(-2, 12, (25, 2))
    model = gpr.fit(X, y, init=FIXED, num_steps=0)
    mean, var = gpr.predict(model, Xq)
    assert mean.shape == (25,) and var.shape == (25,)

    # Direct solve of (25)-(26) in the original units.
    x_scale = np.sqrt(np.mean(X.var(axis=0)))
    np.testing.assert_allclose(model.x_scale, x_scale, rtol=1e-12)
    ell = FIXED.length_scale * x_scale

    def k(a, b):
        return FIXED.amplitude**2 * np.exp(
            -0.5 * scipy.spatial.distance.cdist(a, b, "sqeuclidean") / ell**2
        )

    y_mean, y_std = y.mean(), y.std()
    factor = scipy.linalg.cho_factor(k(X, X) + FIXED.noise * np.eye(40), lower=True)
    k_qx = k(Xq, X)
    mean_ref = y_mean + y_std * k_qx @ scipy.linalg.cho_solve(factor, (y - y_mean) / y_std)
    var_ref = y_std**2 * (
        FIXED.amplitude**2 - np.sum(k_qx * scipy.linalg.cho_solve(factor, k_qx.T).T, axis=1)
    )
    np.testing.assert_allclose(mean, mean_ref, rtol=1e-5)
    np.testing.assert_allclose(var, var_ref, rtol=1e-5, atol=1e-12)

    # scikit-learn with the same fixed hyperparameters: sigma^2 as its `alpha`, so its
    # predictive variance is the latent one, as ours.
    kernel = ConstantKernel(FIXED.amplitude**2, "fixed") * RBF(ell, "fixed")
    sk = GaussianProcessRegressor(kernel, alpha=FIXED.noise, normalize_y=True, optimizer=None)
    sk.fit(X, y)
    sk_mean, sk_std = sk.predict(Xq, return_std=True)
    np.testing.assert_allclose(mean, sk_mean, rtol=1e-5)
    np.testing.assert_allclose(var, sk_std**2, rtol=1e-5, atol=1e-12)
    # (24) on the standardised data, as scikit-learn's normalize_y computes it.
    np.testing.assert_allclose(
        gpr.log_marginal_likelihood(FIXED, X, y), sk.log_marginal_likelihood_value_, rtol=1e-8
    )
    np.testing.assert_allclose(
        gpr.log_marginal_likelihood(model, X, y), sk.log_marginal_likelihood_value_, rtol=1e-8
    )


def test_multi_output_shares_one_factor_and_equals_separate_conditionings():
    rng = np.random.default_rng(2)
    X = rng.uniform(0, 10, (40, 2))
    Y = np.stack([field(X), 10.0 * np.cos(0.3 * X[:, 1]), -50.0 + X[:, 0]], axis=1)
    Xq = rng.uniform(0, 10, (20, 2))
    joint = gpr.fit(X, Y, init=FIXED, num_steps=0)
    assert joint.chol.shape == (40, 40) and joint.alpha.shape == (40, 3)
    mean, var = gpr.predict(joint, Xq)
    assert mean.shape == (20, 3) and var.shape == (20,)
    per_output = gpr.variance_per_output(joint, var)
    assert per_output.shape == (20, 3)
    total_lml = 0.0
    for k in range(3):
        single = gpr.fit(X, Y[:, k], init=FIXED, num_steps=0)
        np.testing.assert_allclose(single.chol, joint.chol, rtol=1e-12)
        mean_k, var_k = gpr.predict(single, Xq)
        np.testing.assert_allclose(mean[:, k], mean_k, rtol=1e-10)
        np.testing.assert_allclose(per_output[:, k], var_k, rtol=1e-10)
        np.testing.assert_allclose(gpr.variance_per_output(single, var_k)[:, 0], var_k, rtol=1e-12)
        total_lml += gpr.log_marginal_likelihood(FIXED, X, Y[:, k])
    # The joint objective is the sum of the K standardised likelihoods.
    np.testing.assert_allclose(gpr.log_marginal_likelihood(FIXED, X, Y), total_lml, rtol=1e-10)


def test_outputs_share_hyperparameters_fitted_on_the_summed_likelihood(buffer):
    b, valid = buffer, buffer["valid"]
    other = 5.0 * np.cos(0.5 * b["X"][:, 1]) + 0.2 * np.random.default_rng(8).normal(size=CAPACITY)
    Y = np.stack([b["y"], other], axis=1)
    Y_pad = np.where(valid[:, None], Y, np.nan)
    joint = cold_fit(b["X_pad"], Y_pad, valid)
    # Two copies of one output: the same objective per target, so the same fit.
    twice = cold_fit(b["X_pad"], np.stack([b["y_pad"]] * 2, axis=1), valid)
    once = cold_fit(b["X_pad"], b["y_pad"], valid)
    for name in ("amplitude", "length_scale", "noise"):
        np.testing.assert_allclose(
            getattr(twice.params, name), getattr(once.params, name), rtol=1e-6
        )
    # The joint hyperparameters beat each output's own on the summed likelihood (24).
    best = gpr.log_marginal_likelihood(joint.params, b["X_pad"], Y_pad, valid)
    for k in range(2):
        own = cold_fit(b["X_pad"], Y_pad[:, k], valid)
        assert gpr.log_marginal_likelihood(own.params, b["X_pad"], Y_pad, valid) < best


def test_fit_recovers_known_length_scale():
    X, y = sample_gp(
        np.random.default_rng(3), CAPACITY, length_scale=1.5, amplitude=2.0, noise_std=0.1
    )
    model = cold_fit(X, y)
    p, x_scale, y_std = host((model.params, model.x_scale, model.y_std))
    fitted = p.length_scale * x_scale
    assert abs(fitted - 1.5) / 1.5 < 0.3, fitted
    noise_std = np.sqrt(p.noise) * y_std[0]
    assert 0.05 < noise_std < 0.2, noise_std
    # It is a maximum: no nearby hyperparameters score higher on the data.
    best = gpr.log_marginal_likelihood(model, X, y)
    for factor in (0.8, 1.25):
        for moved in (
            p.replace(length_scale=p.length_scale * factor),
            p.replace(noise=p.noise * factor),
            p.replace(amplitude=p.amplitude * factor),
        ):
            assert gpr.log_marginal_likelihood(moved, X, y) < best


def test_padded_fit_equals_unpadded_fit(buffer):
    b, valid = buffer, buffer["valid"]
    padded = cold_fit(b["X_pad"], b["y_pad"], valid)
    dense = cold_fit(b["X"][valid], b["y"][valid])
    for name in ("amplitude", "length_scale", "noise"):
        np.testing.assert_allclose(
            getattr(padded.params, name), getattr(dense.params, name), rtol=1e-6
        )
    np.testing.assert_allclose(
        gpr.log_marginal_likelihood(padded, b["X_pad"], b["y_pad"], valid),
        gpr.log_marginal_likelihood(dense, b["X"][valid], b["y"][valid]),
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        gpr.log_marginal_likelihood(FIXED, b["X_pad"], b["y_pad"], valid),
        gpr.log_marginal_likelihood(FIXED, b["X"][valid], b["y"][valid]),
        rtol=1e-12,
    )
    Xq = np.random.default_rng(4).uniform(-1, 11, (50, 2))
    for got, want in zip(gpr.predict(padded, Xq), gpr.predict(dense, Xq)):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-10)


def test_one_compilation_for_every_fill_level(buffer):
    b = buffer
    Xq = np.random.default_rng(5).uniform(0, 10, (64, 2))
    before = dict(TRACES)
    for n in (0, 1, 60, 150):
        mask = np.arange(CAPACITY) < n
        mean, var = host(gpr.predict(cold_fit(b["X"], b["y"], mask), Xq))
        assert np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)
    # At most one trace each (none if an earlier test compiled this capacity already).
    assert TRACES["fit"] - before["fit"] <= 1
    assert TRACES["predict"] - before["predict"] <= 1


def test_closed_form_gradient_equals_autodiff_of_tinygp(buffer):
    b, valid = buffer, buffer["valid"]
    Y = np.stack([b["y"], np.cos(b["X"][:, 1])], axis=1)
    with jax.enable_x64(True):
        X, Y, mask, _ = gpr._as_arrays(b["X"], Y, valid)
        m = mask.astype(X.dtype)
        x, ys = gpr._standardise(X, Y, m, gpr._units(X, Y, m))
        r2 = gpr._sq_dist(x, x)

        def reference(log_p, ys_valid):
            """-(24) by plain tinygp on the valid points only, differentiated by autodiff."""
            amp2, ell, noise = jnp.exp(log_p)
            kernel = amp2 * tinygp.kernels.ExpSquared(scale=ell)
            gp = tinygp.GaussianProcess(kernel, x[mask], diag=noise)
            return -jnp.sum(jax.vmap(gp.log_probability, in_axes=1)(ys_valid))

        closed_form = jax.jit(jax.value_and_grad(gpr._neg_lml))
        autodiff = jax.jit(jax.value_and_grad(reference))
        for log_p in (jnp.log(jnp.array([1.0, 0.3, 0.05])), jnp.log(jnp.array([2.5, 1.2, 1e-3]))):
            for k in (1, 2):  # one output, and two sharing the factor
                value, grad = closed_form(log_p, (x, ys[:, :k], m, r2))
                value_ref, grad_ref = autodiff(log_p, ys[mask, :k])
                np.testing.assert_allclose(value, value_ref, rtol=1e-10)
                np.testing.assert_allclose(grad, grad_ref, rtol=1e-7, atol=1e-9)


def test_clustered_and_duplicate_inputs_stay_finite():
    rng = np.random.default_rng(6)
    base = rng.uniform(0, 10, (30, 2))
    X = np.concatenate([np.repeat(base, 4, axis=0), 5.0 + 1e-9 * rng.normal(size=(30, 2))])
    y = np.concatenate([field(X[:120]) + rng.normal(size=120), rng.normal(size=30)])
    Xq = rng.uniform(0, 10, (40, 2))
    cases = {
        "duplicates and a tight cluster": (X, y),
        "all inputs equal": (np.ones((CAPACITY, 2)), rng.normal(size=CAPACITY)),
        "constant targets": (X, np.full(CAPACITY, 7.0)),
    }
    for name, (Xc, yc) in cases.items():
        model = cold_fit(Xc, yc)
        leaves = jax.tree.leaves(model) + list(gpr.predict(model, np.concatenate([Xq, Xc[:10]])))
        assert all(np.all(np.isfinite(np.asarray(a))) for a in leaves), name
        assert np.asarray(model.params.noise) >= gpr.LOWER[2] * (1 - 1e-9), name


def test_variance_nonnegative_small_near_data_large_far_away(buffer):
    b = buffer
    model = cold_fit(b["X"], b["y"])
    p, y_std = host((model.params, model.y_std))
    prior = p.amplitude**2 * y_std[0] ** 2
    at_data = np.asarray(gpr.predict(model, b["X"])[1])
    assert np.all(at_data >= 0) and np.all(at_data < 0.1 * prior)
    # Moving away from the data along a ray, the variance grows to the prior's.
    ray = np.array([5.0, 5.0]) + np.linspace(0, 300, 61)[:, None] * np.array([0.6, 0.8])
    var = np.asarray(gpr.predict(model, ray)[1])
    assert np.all(var >= 0)
    assert var[0] < 0.1 * prior
    assert np.all(np.diff(var[var.size // 10 :]) >= -1e-12 * prior)
    np.testing.assert_allclose(var[-1], prior, rtol=1e-9)


def test_warm_start_keeps_hyperparameters_in_original_units(buffer):
    b = buffer
    first = gpr.fit(b["X"][:40], b["y"][:40], init=FIXED, num_steps=0)
    # Same data, no steps: the warm start reproduces the model.
    again = gpr.fit(b["X"][:40], b["y"][:40], init=first, num_steps=0)
    np.testing.assert_allclose(again.chol, first.chol, rtol=1e-12)
    # Data of another spread: l, alpha^2 and sigma^2 carry over in the original units.
    X, y = 0.5 * b["X"][40:80], 3.0 * b["y"][40:80]
    moved = gpr.fit(X, y, init=first, num_steps=0)
    new, old = host(moved), host(first)
    assert not np.isclose(new.x_scale, old.x_scale) and not np.isclose(new.y_std, old.y_std)
    np.testing.assert_allclose(
        new.params.length_scale * new.x_scale, old.params.length_scale * old.x_scale, rtol=1e-10
    )
    np.testing.assert_allclose(
        new.params.amplitude * new.y_std, old.params.amplitude * old.y_std, rtol=1e-10
    )
    np.testing.assert_allclose(
        new.params.noise * new.y_std**2, old.params.noise * old.y_std**2, rtol=1e-10
    )


def test_model_is_a_pytree_for_jit_vmap_and_float32(buffer):
    b = buffer
    models = [gpr.fit(b["X"][:40] + s, b["y"][:40], init=FIXED, num_steps=0) for s in (0.0, 1.0)]
    Xq = np.random.default_rng(7).uniform(0, 10, (16, 2))
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *[gpr.astype(m, jnp.float32) for m in models])
    mean32, var32 = jax.jit(jax.vmap(gpr.predict, in_axes=(0, None)))(
        stacked, jnp.asarray(Xq, jnp.float32)
    )
    assert mean32.dtype == jnp.float32 and mean32.shape == (2, 16) and var32.shape == (2, 16)
    for i, model in enumerate(models):
        mean, var = host(gpr.predict(model, Xq))
        assert mean.dtype == np.float64
        np.testing.assert_allclose(mean32[i], mean, rtol=1e-4)
        np.testing.assert_allclose(var32[i], var, rtol=1e-2, atol=1e-4 * float(np.max(var)))


def test_rejects_inconsistent_shapes():
    with pytest.raises(ValueError):
        gpr.fit(np.zeros((5, 2)), np.zeros(4))
    with pytest.raises(ValueError):
        gpr.fit(np.zeros((5, 2)), np.zeros(5), mask=np.ones(4, bool))


@pytest.mark.parametrize("fill", [100, 600, 1500])
def test_padded_equals_unpadded_at_every_fill(fill):
    """Above fit_subset too: the hyperparameter subset is chosen among the valid points in
    their order, so empty slots interleaved between them (as after evictions) change
    nothing. Single- and multi-output; a small subset keeps the O(S^3) steps cheap."""
    rng = np.random.default_rng(fill)
    X = rng.uniform(0, 10, (fill, 2))
    Y = np.stack([field(X), -2.0 * field(X[:, ::-1])], axis=1) + 0.1 * rng.normal(size=(fill, 2))
    capacity = fill + fill // 3 + 7
    slots = np.sort(rng.choice(capacity, fill, replace=False))  # empty slots in between
    valid = np.zeros(capacity, bool)
    valid[slots] = True
    X_pad = rng.normal(size=(capacity, 2)) * 1e3  # junk in empty slots must not leak
    Y_pad = np.full((capacity, 2), np.nan)
    X_pad[slots], Y_pad[slots] = X, Y
    opts = dict(num_steps=6, fit_subset=min(256, fill - 1), key=jax.random.PRNGKey(3))
    Xq = rng.uniform(0, 10, (40, 2))
    for cols in (0, slice(None)):  # one output [N], two outputs [N, 2]
        padded = gpr.fit(X_pad, Y_pad[:, cols], valid, **opts)
        dense = gpr.fit(X, Y[:, cols], **opts)
        for name in ("amplitude", "length_scale", "noise"):
            np.testing.assert_allclose(
                getattr(padded.params, name), getattr(dense.params, name), rtol=1e-6
            )
        (m_pad, v_pad), (m_dense, v_dense) = gpr.predict(padded, Xq), gpr.predict(dense, Xq)
        span = float(np.ptp(np.asarray(m_dense)))
        np.testing.assert_allclose(m_pad, m_dense, rtol=0, atol=1e-6 * span)
        np.testing.assert_allclose(v_pad, v_dense, rtol=1e-6, atol=1e-9)


def test_subset_depends_on_valid_points_alone():
    key = jax.random.PRNGKey(0)
    mask = np.zeros(40, bool)
    mask[[1, 4, 5, 9, 20, 21, 30, 33, 38]] = True
    dense = np.asarray(gpr.subset_indices(jnp.ones(9, bool), key, 5))
    padded = np.asarray(gpr.subset_indices(jnp.asarray(mask), key, 5))
    np.testing.assert_array_equal(np.flatnonzero(mask)[dense], padded)
    # with fewer valid points than the subset, padded slots come last
    assert set(np.asarray(gpr.subset_indices(jnp.asarray(mask), key, 12))[:9]) == set(
        np.flatnonzero(mask)
    )
