"""Tests of jaxdt.twin.dnn, the DNN twin baseline: accuracy, masking, compilation, gpr's shapes.

Compilations dominate the runtime (seconds each on 2 cores), so the fits share a few static
configurations: capacity C = 256 and N = 200 single-output fits of STEPS steps, and one small
multi-output configuration.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdt.twin import dnn, gpr, models

CAPACITY = 256
N = 200
STEPS = 1000
TRACES = {"fit": 0}


@pytest.fixture(scope="module", autouse=True)
def count_traces():
    """Route `fit` through a jitted body that counts its traces."""
    original = dnn._fit_jit

    def fit_body(*args, **kwargs):
        TRACES["fit"] += 1
        return dnn._fit(*args, **kwargs)

    dnn._fit_jit = jax.jit(
        fit_body, static_argnames=("num_steps", "hidden", "ensemble", "batch_size")
    )
    yield
    dnn._fit_jit = original


def field(X):
    """A smooth 2-D test function of inputs in [0, 10]^2 (as in test_gpr)."""
    return 3.0 + np.sin(0.7 * X[:, 0]) * np.cos(0.4 * X[:, 1]) + 0.05 * X[:, 0]


@pytest.fixture(scope="module")
def data():
    """N noisy samples, the same N scattered through a C-slot buffer (garbage elsewhere), queries."""
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 10, (N, 2))
    y = field(X) + 0.05 * rng.normal(size=N)
    slots = np.sort(rng.choice(CAPACITY, N, replace=False))
    X_pad = np.full((CAPACITY, 2), np.nan)
    y_pad = np.full(CAPACITY, 1e6)
    X_pad[slots], y_pad[slots] = X, y
    valid = np.zeros(CAPACITY, bool)
    valid[slots] = True
    Xq = rng.uniform(0, 10, (500, 2))
    return dict(X=X, y=y, X_pad=X_pad, y_pad=y_pad, valid=valid, Xq=Xq)


@pytest.fixture(scope="module")
def fits(data):
    """The same ensemble trained unpadded, padded (same key) and unpadded with another key."""
    d = data
    return {
        "unpadded": dnn.fit(d["X"], d["y"], num_steps=STEPS),
        "padded": dnn.fit(d["X_pad"], d["y_pad"], d["valid"], num_steps=STEPS),
        "other_key": dnn.fit(d["X"], d["y"], num_steps=STEPS, key=jax.random.PRNGKey(7)),
    }


def test_fits_a_smooth_function_well_below_the_target_variance(data, fits):
    truth = field(data["Xq"])
    for name in ("unpadded", "padded"):
        mean, var = dnn.predict(fits[name], data["Xq"])
        mse = float(np.mean((np.asarray(mean) - truth) ** 2))
        assert mse < 0.05 * truth.var(), (name, mse, truth.var())
        assert np.isfinite(np.asarray(var)).all() and (np.asarray(var) >= 0).all()
    # training converged: the last loss (standardised units) is a small fraction of the first
    losses = np.asarray(fits["unpadded"].losses)
    assert losses.shape == (STEPS,) and np.isfinite(losses).all()
    assert losses[-1] < 0.05 * losses[0]


def test_padded_rows_have_zero_weight(data, fits):
    d = data
    model = fits["unpadded"]
    # the same parameters score exactly the same loss on the padded and the unpadded buffer
    np.testing.assert_allclose(
        dnn.loss(model, d["X_pad"], d["y_pad"], d["valid"]),
        dnn.loss(model, d["X"], d["y"]),
        rtol=1e-6,
    )
    # same key: the same initialisation, so the same first loss and the same standardisation
    pad, unpad = fits["padded"], fits["unpadded"]
    np.testing.assert_allclose(pad.losses[0], unpad.losses[0], rtol=1e-5)
    for a, b in [
        (pad.x_offset, unpad.x_offset),
        (pad.x_scale, unpad.x_scale),
        (pad.y_mean, unpad.y_mean),
        (pad.y_std, unpad.y_std),
    ]:
        np.testing.assert_allclose(a, b, rtol=1e-5)
    # and, up to float32 rounding amplified by training, the same predictions: far closer than
    # two ensembles of different keys
    m_pad, _ = dnn.predict(pad, d["Xq"])
    m_unpad, _ = dnn.predict(unpad, d["Xq"])
    m_other, _ = dnn.predict(fits["other_key"], d["Xq"])
    gap = float(np.max(np.abs(np.asarray(m_pad) - np.asarray(m_unpad))))
    assert gap < 0.02 * float(np.std(d["y"]))
    assert gap < 0.2 * float(np.max(np.abs(np.asarray(m_other) - np.asarray(m_unpad))))


def test_one_compilation_for_every_fill_level(data, fits):
    d = data
    before = TRACES["fit"]
    rng = np.random.default_rng(3)
    for fill in (1, 40, 130, CAPACITY):
        mask = np.zeros(CAPACITY, bool)
        mask[rng.choice(CAPACITY, fill, replace=False)] = True
        X = np.where(mask[:, None], rng.uniform(0, 10, (CAPACITY, 2)), np.nan)
        model = dnn.fit(
            X,
            np.where(mask, field(np.nan_to_num(X)), np.nan),
            mask,
            num_steps=STEPS,
            lr=1e-2 * (1 + fill / CAPACITY),
        )  # a new learning rate is data too
        mean, var = dnn.predict(model, d["Xq"][:8])
        assert np.isfinite(np.asarray(mean)).all() and np.isfinite(np.asarray(var)).all()
    # the padded fixture already compiled this configuration
    assert TRACES["fit"] == before


def test_shapes_match_gpr_and_channel_map_matches_the_gp_map():
    rng = np.random.default_rng(4)
    X = rng.uniform(0, 2000, (40, 2))
    Y = np.stack(
        [-80 + 0.01 * X[:, 0], -90 + 5 * np.sin(X[:, 1] / 300), -85 - 0.005 * X[:, 1]], axis=1
    )
    mask = np.arange(40) < 30
    Xq = rng.uniform(0, 2000, (7, 2))
    fixed = gpr.GPParams(amplitude=1.0, length_scale=0.5, noise=0.05)
    small = dict(num_steps=50, hidden=(16,), ensemble=3)
    for y in (Y[:, 0], Y):
        gm, gv = gpr.predict(gpr.fit(X, y, mask, init=fixed, num_steps=0), Xq)
        model = dnn.fit(X, y, mask, **small)
        dm, dv = dnn.predict(model, Xq)
        assert dm.shape == gm.shape and dv.shape == gv.shape
        assert dnn.variance_per_output(model, dv).shape == (
            7,
            np.shape(y)[1] if np.ndim(y) == 2 else 1,
        )
    assert model.ensemble == 3
    # fit_channel_map_dnn builds the very pytree the twin env reads from a GP map
    gp_map, _ = models.fit_channel_map(X, Y, mask, 2000.0, 8, init=fixed, num_steps=0)
    dnn_map, _ = dnn.fit_channel_map_dnn(X, Y, mask, 2000.0, 8, **small)
    assert jax.tree.structure(gp_map) == jax.tree.structure(dnn_map)
    for a, b in zip(jax.tree.leaves(gp_map), jax.tree.leaves(dnn_map)):
        assert a.shape == b.shape and a.dtype == b.dtype
    gain, var = models.query_channel(dnn_map, jnp.asarray(Xq, jnp.float32))
    assert gain.shape == (3, 7) and var.shape == (7,)
    # the map's nodes are the model's predictions
    mean, _ = dnn.predict(model, models.grid_points(2000.0, 8))
    np.testing.assert_allclose(np.asarray(dnn_map.mean_db).reshape(64, 3), mean, rtol=1e-5)
    with pytest.raises(ValueError, match="mask"):
        dnn.fit(X, Y, mask[:10], **small)
    with pytest.raises(ValueError, match="expected X"):
        dnn.fit(X[:, 0], Y, **small)


def test_ensemble_variance_larger_far_from_data(data, fits):
    rng = np.random.default_rng(5)
    near = data["X"]  # the training inputs
    far = rng.uniform(20, 30, (200, 2))  # outside [0, 10]^2, beyond the data
    for model in (fits["unpadded"], fits["other_key"]):
        _, v_near = dnn.predict(model, near)
        _, v_far = dnn.predict(model, far)
        assert float(np.mean(v_far)) > 10 * float(np.mean(v_near))


def test_minibatch_training_learns_and_is_jittable(data):
    d = data
    model = dnn.fit(d["X_pad"], d["y_pad"], d["valid"], num_steps=300, batch_size=32)
    mean, _ = dnn.predict(model, d["Xq"])
    truth = field(d["Xq"])
    assert float(np.mean((np.asarray(mean) - truth) ** 2)) < 0.2 * truth.var()
    # predict is jittable and vmappable over stacked models
    both = jax.tree.map(lambda *a: jnp.stack(a), model, model)
    m2, v2 = jax.jit(jax.vmap(dnn.predict, in_axes=(0, None)))(both, d["Xq"][:5])
    assert m2.shape == (2, 5) and v2.shape == (2, 5)
    np.testing.assert_allclose(m2[1], dnn.predict(model, d["Xq"][:5])[0], rtol=1e-5)
