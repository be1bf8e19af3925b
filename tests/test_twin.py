"""The digital twin: TwinUAV's API and invariants, recompilation, no leak of the hidden world,
and the models it is built from (channel map, demand posterior, EA motion), Sec. V-A.

Compilations dominate the runtime, so every fit shares one of two static shapes: channel GPs
on CAPACITY = 300 slots (6 GUs) and motion GPs on MOTION_CAPACITY = 64 transitions. The twins
the env tests run on are conditioned on real reports with fixed hyperparameters (no
optimiser: cheap to compile); the tests of the models below fit them.
"""

from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxdt
from jaxdt.envs import eavesdropper
from jaxdt.envs.secure_uav import INFO_KEYS
from jaxdt.envs.twin import TwinModel, TwinUAV
from jaxdt.envs.world import fading_free_gain_db, sample_world
from jaxdt.twin import buffer as fusion
from jaxdt.twin import dnn, gpr, models

SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SMALL = {"num_gus": 6, "num_uavs": 2, "episode_length": 8, "follower": "follow_nearest"}
CAPACITY = 300  # channel-GP buffer slots
MOTION_CAPACITY = 64
GRID = 24
GP_STEPS = 30
FIXED = gpr.GPParams(amplitude=1.0, length_scale=0.5, noise=0.01)  # standardised units
SLOTS = 40  # real slots behind each twin
TWIN_KEYS = INFO_KEYS + ("mismatch",)


@functools.cache
def real():
    return jaxdt.make(**SMALL)


def true_gain_db(world, pts, params) -> np.ndarray:
    """The fading-free G2U gain (dB) of every GU at receivers pts [R, 2]. -> [R, Q]."""
    return np.asarray(fading_free_gain_db(world, jnp.asarray(pts, jnp.float32), params))


# --- building twins from the real env's reports --------------------------------------------


@functools.cache
def _deploy(slots: int):
    """Random actions in the real env for ``slots`` slots; every report enters the buffer."""
    env, params = real()
    space = env.action_space(params)

    def slot(carry, key):
        state, buf, counts, t = carry
        k_act, k_exo, k_reset = jax.random.split(key, 3)
        exo = env.sample_exogenous(k_exo, state, params)
        new, out, _ = env.transition(state, space.sample(k_act), exo, params)
        payload = fusion.ChannelSample.from_slot(
            new.g2u_db, out.collected, state.ea_pos, new.uav_pos, new.ea_pos
        )
        buf = fusion.insert(buf, new.uav_pos, t, payload, 25.0, 10_000)
        served = (jnp.sum(out.collected, axis=1) > 0).astype(jnp.float32)
        counts = counts + jnp.stack([served * exo.arrivals / params.packet_mbit, served])
        _, fresh = env.reset_env(k_reset, params)
        new = jax.tree.map(
            lambda a, b: jnp.where(new.time >= params.max_steps_in_episode, a, b), fresh, new
        )
        return (new, buf, counts, t + 1), None

    @jax.jit
    def deploy(key):
        k_reset, k_run = jax.random.split(key)
        _, state = env.reset(k_reset, params)
        q, z = env.cfg.num_gus, env.cfg.num_uavs
        buf = fusion.FusionBuffer.empty(CAPACITY, fusion.ChannelSample.example(q, z))
        carry = (state, buf, jnp.zeros((2, q)), jnp.zeros((), jnp.int32))
        (_, buf, counts, _), _ = jax.lax.scan(slot, carry, jax.random.split(k_run, slots))
        return buf, counts

    return deploy


def fit_motion_from(buf, **gp_options) -> models.MotionModel:
    """The EA-motion GP on the MOTION_CAPACITY most recent transitions (one per slot)."""
    keep = np.asarray(fusion.one_per_slot(buf))
    idx = np.argsort(-np.where(keep, np.asarray(buf.time), -1), kind="stable")[:MOTION_CAPACITY]
    p = buf.payload
    return models.fit_motion(
        np.asarray(p.ea_prev)[idx],
        np.asarray(p.uav_positions)[idx],
        np.asarray(p.ea_pos)[idx],
        keep[idx],
        float(real()[1].area_size),
        **gp_options,
    )


@functools.cache
def twin(seed: int, channel: str = "gpr") -> TwinModel:
    """A twin conditioned on the reports of SLOTS real slots (random actions, key ``seed``)."""
    env, params = real()
    buf, counts = _deploy(SLOTS)(jax.random.PRNGKey(seed))
    fixed = {"init": FIXED, "num_steps": 0}
    X, Y, mask = (np.asarray(a) for a in fusion.as_arrays(buf, lambda p: p.gains_db))
    area = float(params.area_size)
    if channel == "gpr":
        cmap, _ = models.fit_channel_map(X, Y, mask, area, GRID, **fixed)
    else:
        cmap, _ = dnn.fit_channel_map_dnn(
            X, Y, mask, area, GRID, num_steps=100, hidden=(16,), ensemble=2
        )
    prior = models.DemandPosterior.prior(env.cfg.num_gus)
    demand = models.update_demand(prior, counts[0], counts[1])
    return TwinModel(channel=cmap, motion=fit_motion_from(buf, **fixed), demand=demand)


@functools.cache
def compiled():
    """The twin env and its jitted functions, shared by all tests. Twins are data: reset and
    step fail if anything makes them trace twice."""
    env = TwinUAV(real()[0].cfg)

    def transition(key, state, action, params):  # one slot with its draws, for the invariants
        exo = env.sample_exogenous(key, state, params)
        return env.transition(state, action, exo, params)

    return {
        "env": env,
        "reset": jax.jit(chex.assert_max_traces(env.reset, n=1)),
        "step": jax.jit(chex.assert_max_traces(env.step, n=1)),
        "transition": jax.jit(transition),
        "sample": jax.jit(env.action_space().sample),
    }


def twin_params(model: TwinModel):
    env = compiled()["env"]
    return env.make_params(env.cfg, model)


def _rollout_state(c, params, key, steps):
    obs, state = c["reset"](key, params)
    for _ in range(steps):
        key, ka, ks = jax.random.split(key, 3)
        obs, state, *_ = c["step"](ks, state, c["sample"](ka), params)
    return state


# --- the twin env: the real env's API and invariants -------------------------------------


def test_twin_reset_step_shapes_and_info_names():
    c = compiled()
    env, params = c["env"], twin_params(twin(0))
    assert env.name == "SecureUAV-Twin-v0"
    obs, state = c["reset"](jax.random.PRNGKey(0), params)
    assert (
        obs.shape == env.observation_space(params).shape == (env.obs_size,) == (real()[0].obs_size,)
    )
    assert state.g2u_db.shape == (6, 2)
    action = c["sample"](jax.random.PRNGKey(1))
    assert bool(env.action_space(params).contains(action))
    obs, state, reward, terminated, truncated, info = c["step"](
        jax.random.PRNGKey(2), state, action, params
    )
    assert set(TWIN_KEYS) <= set(info)
    for k in TWIN_KEYS:
        assert info[k].shape == () and info[k].dtype == jnp.float32, k
    assert reward.shape == () and terminated.dtype == jnp.bool_ and truncated.dtype == jnp.bool_
    chex.assert_tree_all_finite((obs, reward, {k: info[k] for k in TWIN_KEYS}))
    assert float(info["mismatch"]) > 0.0  # the twin is uncertain somewhere; the real env reports 0
    assert float(info["bonus"]) == pytest.approx(float(params.twin.kappa) * float(info["mismatch"]))


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), warmup=st.integers(0, 9), which=st.sampled_from([0, 1]))
def test_twin_conservation_and_rates_per_step(seed, warmup, which):
    c = compiled()
    params = twin_params(twin(which))
    key = jax.random.PRNGKey(seed)
    state = _rollout_state(c, params, key, warmup)
    ka, ke = jax.random.split(jax.random.fold_in(key, 7))
    new, out, ex = c["transition"](ke, state, c["sample"](ka), params)
    ex = {k: float(v) for k, v in ex.items()}
    tol = 1e-4 * (1.0 + float(jnp.sum(state.queue)) + float(jnp.sum(state.buffer)))
    # data is never created or lost: queues and buffers
    assert ex["queued"] - float(jnp.sum(state.queue)) == pytest.approx(
        ex["generated"] - ex["collected"], abs=tol
    )
    assert ex["buffered"] - float(jnp.sum(state.buffer)) == pytest.approx(
        ex["collected"] - ex["delivered"] - ex["dropped"], abs=tol
    )
    for name in (
        "rate_gu",
        "rate_gu_e",
        "rate_uu",
        "rate_uu_e",
        "collected",
        "sent",
        "leak_gu",
        "leak_uav",
    ):
        arr = np.asarray(getattr(out, name))
        assert np.isfinite(arr).all() and (arr >= 0).all(), name
    assert np.isfinite(ex["mismatch"]) and ex["mismatch"] >= 0.0
    assert (np.asarray(new.queue) >= 0).all() and (np.asarray(new.buffer) >= 0).all()
    assert (np.asarray(new.buffer) <= float(params.uav_buffer_mbit) + 1e-4).all()
    lam = float(params.lam)
    assert ex["secure_throughput"] == pytest.approx(
        ex["throughput"] - lam * ex["eavesdropped"], abs=1e-4
    )
    assert ex["reward"] == pytest.approx(
        ex["secure_throughput"] - ex["penalty_collision"] - ex["penalty_speed"], abs=1e-4
    )
    # (2b) for the LE-UAVs and the modelled EA-UAV; everyone stays inside the area
    max_step = float(params.v_max * params.t_fly)
    assert (
        np.linalg.norm(np.asarray(new.uav_pos - state.uav_pos), axis=1) <= max_step * (1 + 1e-5)
    ).all()
    assert float(jnp.linalg.norm(new.ea_pos - state.ea_pos)) <= max_step * (1 + 1e-5)
    for pos in (new.uav_pos, new.ea_pos):
        assert (np.asarray(pos) >= 0).all() and (np.asarray(pos) <= float(params.area_size)).all()
    # the channels the UAVs "measure" in the twin are the map's posterior mean
    expected, _ = models.query_channel(params.twin.channel, new.uav_pos)
    np.testing.assert_allclose(new.g2u_db, expected, rtol=1e-6)


def test_new_twin_is_new_data_not_a_new_compile():
    c = compiled()
    step, reset = c["step"], c["reset"]  # each raises if traced twice
    outcomes = []
    for model in (twin(0), twin(1), twin(0, "dnn")):  # a DNN twin plugs in unchanged
        params = twin_params(model)
        key = jax.random.PRNGKey(3)
        obs, state = reset(key, params)
        rewards = []
        for _ in range(4):
            key, ka, ks = jax.random.split(key, 3)
            obs, state, reward, *_ = step(ks, state, c["sample"](ka), params)
            rewards.append(float(reward))
        outcomes.append(
            (np.asarray(obs), np.asarray(state.g2u_db), np.asarray(state.ea_pos), rewards)
        )
    assert step._cache_size() == 1 and reset._cache_size() == 1
    # same keys and actions, different twins: different measured channels, EA moves and rewards
    for a, b in zip(outcomes[0], outcomes[1]):
        assert not np.allclose(a, b)
    # the DNN twin shares the GP twin's motion model: only the channels (and what follows) differ
    for k in (0, 1, 3):
        assert not np.allclose(outcomes[0][k], outcomes[2][k])
    np.testing.assert_allclose(outcomes[0][2], outcomes[2][2])


def test_nothing_of_the_hidden_world_leaks_into_the_twin():
    c = compiled()
    real_env, real_params = real()
    params = twin_params(twin(0))
    # make_params blanks the world (same structure and shapes, all zeros)
    assert jax.tree.structure(params.world) == jax.tree.structure(real_params.world)
    for blank, hidden in zip(jax.tree.leaves(params.world), jax.tree.leaves(real_params.world)):
        assert blank.shape == hidden.shape and not np.any(np.asarray(blank))
    # any world in the params (and hence the state), the true one included: identical outcomes
    other = sample_world(jax.random.PRNGKey(99), real_env.cfg, real_params)
    runs = []
    for world in (params.world, real_params.world, other):
        p = params.replace(world=world)
        key = jax.random.PRNGKey(5)
        obs, state = c["reset"](key, p)
        trace = [obs]
        for _ in range(10):  # crosses the auto-reset after episode_length = 8 slots
            key, ka, ks = jax.random.split(key, 3)
            obs, state, reward, terminated, truncated, info = c["step"](
                ks, state, c["sample"](ka), p
            )
            trace.append((obs, reward, truncated, info, state.replace(world=None)))
        runs.append(trace)
    for run in runs[1:]:
        chex.assert_trees_all_equal(runs[0], run)


# --- the channel map ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def channel_fits():
    """Channel maps from 30 and 300 noisy fading-free samples, uniform over the area."""
    _, params = real()
    area = float(params.area_size)
    rng = np.random.default_rng(0)
    X = rng.uniform(0.0, area, (CAPACITY, 2))
    Y = true_gain_db(params.world, X, params) + 0.3 * rng.normal(size=(CAPACITY, 6))
    out = {}
    for n in (30, 300):
        mask = np.arange(CAPACITY) < n
        cmap, gp = models.fit_channel_map(X, Y, mask, area, GRID, num_steps=GP_STEPS)
        out[n] = dict(cmap=cmap, gp=gp, X=X[:n])
    return out


def test_channel_map_error_falls_as_samples_grow(channel_fits):
    _, params = real()
    pts = np.random.default_rng(1).uniform(0.0, float(params.area_size), (1000, 2))
    truth = true_gain_db(params.world, pts, params)
    err = {}
    for n, fit in channel_fits.items():
        mean, _ = gpr.predict(fit["gp"], pts)
        grid_mean, _ = models.query_channel(fit["cmap"], jnp.asarray(pts, jnp.float32))
        err[n] = {
            "rel": float(models.relative_error(truth, np.asarray(mean))),
            "db": float(np.mean(np.abs(truth - np.asarray(mean)))),
            "grid_db": float(np.mean(np.abs(truth - np.asarray(grid_mean).T))),
        }
    for k in ("rel", "db", "grid_db"):
        assert err[300][k] < 0.5 * err[30][k], (k, err)
    assert err[300]["db"] < 1.0 and err[300]["rel"] < 0.01, err


def test_gp_variance_small_at_samples_large_far_from_them(channel_fits):
    for fit in channel_fits.values():
        var_at = np.asarray(gpr.predict(fit["gp"], fit["X"])[1])  # float64: keep it in NumPy
        prior = float(fit["gp"].params.amplitude) ** 2
        assert float(np.mean(var_at)) < 0.05 * prior
        # inside the area, the points farthest from every sample ...
        nodes = models.grid_points(2000.0, 40)
        gap = np.min(np.linalg.norm(nodes[:, None, :] - fit["X"][None, :, :], axis=-1), axis=1)
        _, var_nodes = gpr.predict(fit["gp"], nodes)
        far = np.asarray(var_nodes)[gap >= np.quantile(gap, 0.95)]
        assert float(np.mean(far)) > 3 * float(np.mean(var_at))
        # ... and far outside it, where the posterior falls back to the prior
        _, var_out = gpr.predict(fit["gp"], np.array([[8000.0, 8000.0], [-6000.0, 1000.0]]))
        np.testing.assert_allclose(var_out, prior, rtol=0.05)


def test_grid_interpolation_stays_close_to_the_exact_posterior(channel_fits):
    for fit in channel_fits.values():
        e = models.interpolation_error(fit["cmap"], fit["gp"], 2000.0, num=1000)
        assert e["mean_abs_db"] < 0.25 and e["max_abs_db"] < 1.5, e
        assert e["var_abs"] < 0.02, e


# --- the demand posterior ----------------------------------------------------------------


def test_demand_conjugate_update_by_hand():
    prior = models.DemandPosterior(
        shape=jnp.array([2.0, 1.0, 0.5]), rate=jnp.array([1.0, 4.0, 0.5])
    )
    packets, slots = jnp.array([10.0, 0.0, 3.0]), jnp.array([5.0, 2.0, 0.0])
    post = models.update_demand(prior, packets, slots)
    np.testing.assert_allclose(post.shape, [12.0, 1.0, 3.5])
    np.testing.assert_allclose(post.rate, [6.0, 6.0, 0.5])
    np.testing.assert_allclose(post.mean, [2.0, 1.0 / 6.0, 7.0])
    np.testing.assert_allclose(post.variance, [12.0 / 36.0, 1.0 / 36.0, 14.0])
    # forgetting discounts the old evidence before adding the new
    post = models.update_demand(prior, packets, slots, forget=0.5)
    np.testing.assert_allclose(post.shape, [11.0, 0.5, 3.25])
    np.testing.assert_allclose(post.rate, [5.5, 4.0, 0.25])
    # the default prior: mean 1 packet/slot worth 1 slot
    prior = models.DemandPosterior.prior(4, mean=1.0, strength=1.0)
    np.testing.assert_allclose(prior.mean, 1.0)
    np.testing.assert_allclose(prior.variance, 1.0)


def test_demand_posterior_converges_to_the_true_rate():
    rates = np.array([0.3, 1.0, 2.5, 5.0])
    counts = np.random.default_rng(0).poisson(rates, size=(4000, 4)).astype(np.float32)
    post = models.DemandPosterior.prior(4)
    sd = []
    for chunk in np.split(counts, 8):  # sequential updates, as the rounds of DT-SLAM
        post = models.update_demand(post, jnp.asarray(chunk.sum(0)), jnp.full(4, float(len(chunk))))
        sd.append(np.sqrt(np.asarray(post.variance)))
    # sequential = batch update (conjugacy, forget = 1); the posterior concentrates on the rate
    batch = models.update_demand(
        models.DemandPosterior.prior(4), jnp.asarray(counts.sum(0)), jnp.full(4, 4000.0)
    )
    np.testing.assert_allclose(post.shape, batch.shape, rtol=1e-5)
    np.testing.assert_allclose(post.rate, batch.rate, rtol=1e-5)
    assert (np.diff(np.stack(sd), axis=0) < 0).all()
    np.testing.assert_allclose(post.mean, rates, rtol=0.05)
    assert (np.abs(np.asarray(post.mean) - rates) < 4 * sd[-1]).all()


# --- the EA-UAV motion model -------------------------------------------------------------

HOVER = np.array([[500.0, 500.0], [1500.0, 1400.0]])


def chase_nearest(rng, n):
    """The EA-UAV anywhere in the area, the LE-UAVs hovering near HOVER; it flies at full speed
    (t_f v_m = 100 m) towards the nearest one."""
    _, params = real()
    ea = rng.uniform(0.0, float(params.area_size), (n, 2))
    uav = HOVER + rng.uniform(-30.0, 30.0, (n, 2, 2))
    nxt = jax.vmap(eavesdropper.follow_nearest, (0, 0, None))(
        jnp.asarray(ea, jnp.float32), jnp.asarray(uav, jnp.float32), params
    )
    return ea, uav, np.asarray(nxt)


def test_motion_model_beats_zero_displacement():
    _, params = real()
    area = float(params.area_size)
    rng = np.random.default_rng(0)
    ea, uav, nxt = chase_nearest(rng, MOTION_CAPACITY)
    model = models.fit_motion(
        ea, uav, nxt, np.ones(MOTION_CAPACITY, bool), area, num_steps=GP_STEPS
    )
    ea_q, uav_q, nxt_q = chase_nearest(rng, 400)

    @jax.jit
    def predict(e, u):  # one query per call, as inside a rollout
        return jax.vmap(lambda e, u: models.predict_motion(model, e, u, area))(e, u)

    disp, var = predict(jnp.asarray(ea_q, jnp.float32), jnp.asarray(uav_q, jnp.float32))
    assert disp.shape == (400, 2) and var.shape == (400,)
    true = nxt_q - ea_q
    mse = float(np.mean(np.sum((np.asarray(disp) - true) ** 2, axis=1)))
    mse_zero = float(np.mean(np.sum(true**2, axis=1)))
    assert mse < 0.3 * mse_zero, (mse, mse_zero)
    assert np.isfinite(np.asarray(var)).all() and (np.asarray(var) >= 0).all()


def test_posterior_samples_option_draws_channels_motion_and_rates():
    """TwinUAV(sample_posterior=True): same API, finite, and different from the posterior mean
    (a twin conditioned on real reports, as every test here builds it)."""
    cfg = compiled()["env"].cfg
    mean_env, sample_env = TwinUAV(cfg), TwinUAV(cfg, sample_posterior=True)
    tp = mean_env.make_params(cfg, twin(0))
    key = jax.random.PRNGKey(3)
    _, s0 = mean_env.reset(key, tp)
    action = mean_env.action_space(tp).sample(key)
    outs = []
    for e in (mean_env, sample_env):
        exo = jax.jit(e.sample_exogenous)(key, s0, tp)
        new, out, ex = jax.jit(e.transition)(s0, action, exo, tp)
        chex.assert_tree_all_finite((new, ex))
        outs.append((new, exo))
    assert not np.allclose(outs[0][0].g2u_db, outs[1][0].g2u_db)
    assert not np.allclose(outs[0][0].ea_pos, outs[1][0].ea_pos)
