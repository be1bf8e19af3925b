"""SecureUAV-v0: API contract, recompilation guards, invariants (hypothesis) and edge cases."""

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
from jaxdt.envs import actions
from jaxdt.envs.secure_uav import INFO_KEYS

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def compiled(**overrides):
    """One env + jitted functions per static configuration, shared by all tests."""
    env, params = jaxdt.make(**overrides)
    return {
        "env": env,
        "params": params,
        "reset": jax.jit(env.reset),
        "step": jax.jit(env.step),
        "transition": jax.jit(env.transition),
        "exo": jax.jit(env.sample_exogenous),
        "sample": jax.jit(env.action_space(params).sample),
    }


DEFAULT = {}
SMALL = {"num_gus": 6, "num_uavs": 2, "episode_length": 5}


def _rollout_state(c, key, steps):
    obs, state = c["reset"](key, c["params"])
    for _ in range(steps):
        key, ka, ks = jax.random.split(key, 3)
        obs, state, *_ = c["step"](ks, state, c["sample"](ka), c["params"])
    return state


# --- API -------------------------------------------------------------------------------------


def test_make_reset_step_shapes_and_info_names():
    c = compiled(**DEFAULT)
    env, params = c["env"], c["params"]
    obs, state = c["reset"](jax.random.PRNGKey(0), params)
    assert obs.shape == env.observation_space(params).shape == (env.obs_size,)
    action = c["sample"](jax.random.PRNGKey(1))
    assert bool(env.action_space(params).contains(action))
    obs, state, reward, terminated, truncated, info = c["step"](
        jax.random.PRNGKey(2), state, action, params
    )
    assert set(INFO_KEYS) <= set(info)
    for k in INFO_KEYS:
        assert info[k].shape == () and info[k].dtype == jnp.float32, k
    assert reward.shape == () and terminated.dtype == jnp.bool_ and truncated.dtype == jnp.bool_
    chex.assert_tree_all_finite((obs, reward, {k: info[k] for k in INFO_KEYS}))


def test_unknown_name_and_field_give_clear_errors():
    with pytest.raises(ValueError, match="unknown environment"):
        jaxdt.make("NoSuchEnv-v9")
    with pytest.raises(ValueError, match="unknown scenario field"):
        jaxdt.make(num_guss=3)
    with pytest.raises(ValueError, match=r"jamming_power_dbm=.*allowed"):
        jaxdt.make(jamming_power_dbm=float("nan"))
    with pytest.raises(ValueError, match=r"jam_scheme='sometimes'"):
        jaxdt.make(jam_scheme="sometimes")
    with pytest.raises(ValueError, match="fixed_jammer"):
        jaxdt.make(num_uavs=2, fixed_jammer=2)
    with pytest.raises(ValueError, match="follower_apply"):
        jaxdt.make(follower="learned")


def test_truncation_after_T_slots_and_branch_free_auto_reset():
    c = compiled(**SMALL)
    params = c["params"]
    obs, state = c["reset"](jax.random.PRNGKey(0), params)
    key = jax.random.PRNGKey(1)
    for t in range(1, 6):
        key, ka, ks = jax.random.split(key, 3)
        obs, state, r, terminated, truncated, info = c["step"](ks, state, c["sample"](ka), params)
        assert not bool(terminated)
        assert bool(truncated) == (t == 5)
    # after the 5th slot the env has reset itself: time 0, fresh queues, empty buffers
    assert int(state.time) == 0
    np.testing.assert_allclose(state.queue, params.initial_queue_mbit)
    np.testing.assert_allclose(state.buffer, 0.0)
    # the pre-reset observation is kept for bootstrapping
    assert info["final_observation"].shape == obs.shape


@pytest.mark.parametrize("times", [(0, 1, 2, 3), (0, 4, 2, 4), (4, 4, 4, 4)])
def test_batched_auto_reset_equals_stepping_each_env_alone(times):
    """Under vmap the resets are computed only when some env is done (a custom batching rule):
    nobody done, some done (desynchronised episodes), everyone done; and nested vmaps."""
    c = compiled(**SMALL)
    env, params = c["env"], c["params"]
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    _, state = jax.vmap(env.reset, (0, None))(keys, params)
    state = state.replace(time=jnp.asarray(times, jnp.int32))  # T = 5: time 4 truncates now
    actions_ = jax.vmap(c["sample"])(jax.random.split(jax.random.PRNGKey(3), 4))
    step_keys = jax.random.split(jax.random.PRNGKey(4), 4)
    batched = jax.jit(jax.vmap(env.step, (0, 0, 0, None)))(step_keys, state, actions_, params)
    nested = jax.jit(jax.vmap(jax.vmap(env.step, (0, 0, 0, None)), (0, 0, 0, None)))(
        *jax.tree.map(lambda x: x.reshape(2, 2, *x.shape[1:]), (step_keys, state, actions_)), params
    )
    nested = jax.tree.map(lambda x: x.reshape(4, *x.shape[2:]), nested)
    for i in range(4):
        pick = lambda x, i=i: x[i]  # noqa: E731
        alone = c["step"](
            step_keys[i], jax.tree.map(pick, state), jax.tree.map(pick, actions_), params
        )
        assert bool(alone[4]) == (times[i] == 4)
        for out in (batched, nested):
            for a, b in zip(jax.tree.leaves(jax.tree.map(pick, out)), jax.tree.leaves(alone)):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    assert [int(t) for t in batched[1].time] == [t + 1 if t < 4 else 0 for t in times]


def test_gymnax_log_wrapper_runs_on_it():
    from gymnax.wrappers import LogWrapper

    env, params = jaxdt.make(**SMALL)
    wrapped = LogWrapper(env)
    n = 4

    @jax.jit
    def run(key):
        obs, state = jax.vmap(wrapped.reset, (0, None))(jax.random.split(key, n), params)

        def body(state, k):
            ka, ks = jax.random.split(k)
            a = jax.vmap(env.action_space(params).sample)(jax.random.split(ka, n))
            obs, state, r, te, tr, info = jax.vmap(wrapped.step, (0, 0, 0, None))(
                jax.random.split(ks, n), state, a, params
            )
            return state, (r, info["returned_episode"], info["returned_episode_returns"])

        return jax.lax.scan(body, state, jax.random.split(key, 12))

    _, (rewards, done, returns) = run(jax.random.PRNGKey(0))
    assert done.shape == (12, n) and bool(done[4].all()) and bool(done[9].all())
    # the logged return equals the sum of that episode's rewards
    np.testing.assert_allclose(returns[4], rewards[:5].sum(0), rtol=1e-5, atol=1e-5)


def test_params_are_data_vmapped_scenarios_in_one_compile():
    c = compiled(**SMALL)
    env = c["env"]
    base = c["params"]
    powers = jnp.array([18.0, 24.0, 30.0])
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (3,) + jnp.shape(x)), base)
    batch = batch.replace(jamming_power_dbm=powers, jam_scheme=jnp.array([1, 1, 1]))
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    obs, state = jax.vmap(env.reset)(keys, batch)
    action = jax.vmap(c["sample"])(keys)
    obs, state, r, *_, info = jax.vmap(env.step)(keys, state, action, batch)
    assert r.shape == (3,)
    chex.assert_tree_all_finite(r)


def test_no_recompilation_for_new_keys_params_values_and_rollout_lengths():
    env, params = jaxdt.make(**SMALL)
    step = jax.jit(chex.assert_max_traces(env.step, n=1))
    reset = jax.jit(chex.assert_max_traces(env.reset, n=1))
    sample = jax.jit(env.action_space(params).sample)
    for length, power in [(3, 18.0), (7, 30.0), (2, 24.0)]:
        p = params.replace(jamming_power_dbm=jnp.asarray(power), lam=jnp.asarray(power / 10))
        key = jax.random.PRNGKey(length)
        obs, state = reset(key, p)
        for _ in range(length):
            key, ka, ks = jax.random.split(key, 3)
            obs, state, *_ = step(ks, state, sample(ka), p)


# --- constraints (1)-(3) for every action of the space, and out-of-range ones -------------


def _check_constraints(dec, num_gus, num_uavs):
    x, phi, jam = np.asarray(dec.x), np.asarray(dec.phi), np.asarray(dec.jam)
    assert x.shape == (num_gus, num_uavs) and phi.shape == (num_uavs, num_uavs + 1)
    assert set(np.unique(x)) <= {0.0, 1.0} and set(np.unique(phi)) <= {0.0, 1.0}
    assert (x.sum(1) <= 1).all()  # (1) each GU at most one UAV
    assert (phi.sum(1) <= 1).all()  # (1) each UAV at most one next hop
    for z in range(num_uavs):
        assert phi[z, z + 1] == 0  # no self-loop: the next hop is in F \ {z}
        if jam[z]:  # (3) a jamming UAV collects, forwards and receives nothing
            assert x[:, z].sum() == 0 and phi[z].sum() == 0 and phi[:, z + 1].sum() == 0


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), scheme=st.sampled_from([0, 1, 2]))
def test_sampled_actions_decode_to_valid_ones(seed, scheme):
    c = compiled(**DEFAULT)
    params = c["params"].replace(jam_scheme=jnp.asarray(scheme))
    action = c["sample"](jax.random.PRNGKey(seed))
    assert bool(c["env"].action_space(params).contains(action))
    dec = jax.jit(actions.decode)(action, params)
    _check_constraints(dec, 30, 3)
    jam = np.asarray(dec.jam)
    if scheme == 2:
        assert jam.sum() == 0
    if scheme == 1:
        assert jam.tolist() == [1.0, 0.0, 0.0]


@SETTINGS
@given(
    move=st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=6, max_size=6),
    mode=st.lists(st.integers(-5, 5), min_size=3, max_size=3),
    hop=st.lists(st.integers(-5, 9), min_size=3, max_size=3),
    assoc=st.lists(st.integers(-3, 9), min_size=30, max_size=30),
)
def test_arbitrary_integer_actions_still_decode_to_valid_ones(move, mode, hop, assoc):
    c = compiled(**DEFAULT)
    action = {
        "move": jnp.asarray(move, jnp.float32).reshape(3, 2),
        "mode": jnp.asarray(mode, jnp.int32),
        "next_hop": jnp.asarray(hop, jnp.int32),
        "assoc": jnp.asarray(assoc, jnp.int32),
    }
    dec = jax.jit(actions.decode)(action, c["params"])
    _check_constraints(dec, 30, 3)
    step = np.linalg.norm(np.asarray(dec.step), axis=1)
    assert (step <= np.sqrt(2) * 100.0 + 1e-3).all()


SCHEDULE = {"association": "schedule"}


@SETTINGS
@given(
    mode=st.lists(st.integers(0, 1), min_size=3, max_size=3),
    schedule=st.lists(st.integers(-3, 40), min_size=3, max_size=3),
)
def test_a_per_uav_schedule_serves_at_most_one_gu_per_uav_and_one_uav_per_gu(mode, schedule):
    """association="schedule" [I-24]: UAV z serves GU schedule[z]-1 (0 = idle), Sigma_q x <= 1
    per UAV and (1) per GU; a GU picked twice goes to the lowest-indexed UAV; jammers serve
    nobody (3)."""
    c = compiled(**SCHEDULE)
    action = {
        "move": jnp.zeros((3, 2)),
        "mode": jnp.asarray(mode, jnp.int32),
        "next_hop": jnp.zeros(3, jnp.int32),
        "schedule": jnp.asarray(schedule, jnp.int32),
    }
    dec = jax.jit(actions.decode)(action, c["params"])
    _check_constraints(dec, 30, 3)
    x = np.asarray(dec.x)
    assert (x.sum(0) <= 1).all()  # each UAV at most one GU
    taken = set()
    for z, k in enumerate(np.clip(schedule, 0, 30)):
        expect = np.zeros(30)
        if k > 0 and not mode[z] and k not in taken:
            expect[k - 1] = 1.0
            taken.add(k)
        np.testing.assert_array_equal(x[:, z], expect, err_msg=f"UAV {z}")


def test_the_schedule_head_is_the_action_space_and_mask_of_its_env():
    c = compiled(**SCHEDULE)
    env, params = c["env"], c["params"]
    space = env.action_space(params)
    assert "assoc" not in space.spaces and space.spaces["schedule"].nvec.tolist() == [31] * 3
    action = c["sample"](jax.random.PRNGKey(0))
    assert bool(space.contains(action))
    obs, state = c["reset"](jax.random.PRNGKey(1), params)
    *_, reward, _, _, info = c["step"](jax.random.PRNGKey(2), state, action, params)
    assert np.isfinite(float(reward)) and float(info["collected"]) >= 0.0
    # padding: a padded GU cannot be scheduled, a padded UAV schedules nobody [I-18]
    padded = params.replace(
        gu_mask=params.gu_mask.at[-4:].set(0.0), uav_mask=params.uav_mask.at[-1].set(0.0)
    )
    mask = np.asarray(env.action_mask(state, padded)["schedule"])
    assert mask.shape == (3, 31)
    assert mask[:2, :27].all() and not mask[:2, 27:].any()
    assert mask[2].tolist() == [True] + [False] * 30


# --- conservation and rates, per step, from random states ------------------------------------


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), warmup=st.integers(0, 6), lam=st.floats(0.0, 5.0))
def test_conservation_and_rates_per_step(seed, warmup, lam):
    c = compiled(**DEFAULT)
    params = c["params"].replace(lam=jnp.asarray(lam, jnp.float32))
    key = jax.random.PRNGKey(seed)
    state = _rollout_state(c, key, warmup)
    ka, ke = jax.random.split(jax.random.fold_in(key, 7))
    exo = c["exo"](ke, state, params)
    new, out, ex = c["transition"](state, c["sample"](ka), exo, params)
    ex = {k: float(v) for k, v in ex.items()}
    tol = 1e-4 * (1.0 + float(jnp.sum(state.queue)) + float(jnp.sum(state.buffer)))
    # data is never created or lost: queues and buffers
    assert ex["queued"] - float(jnp.sum(state.queue)) == pytest.approx(
        ex["generated"] - ex["collected"], abs=tol
    )
    assert ex["buffered"] - float(jnp.sum(state.buffer)) == pytest.approx(
        ex["collected"] - ex["delivered"] - ex["dropped"], abs=tol
    )
    # relays cancel: what UAVs sent to UAVs is what UAVs received from UAVs
    to_uavs = float(
        jnp.sum(out.sent * (1.0 - jax.jit(actions.decode)(c["sample"](ka), params).phi[:, 0]))
    )
    assert float(jnp.sum(out.relayed_in)) == pytest.approx(to_uavs, abs=tol)
    # rates finite and >= 0; no negative queue or buffer; buffer cap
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
    assert (np.asarray(new.queue) >= 0).all() and (np.asarray(new.buffer) >= 0).all()
    assert (np.asarray(new.buffer) <= float(params.uav_buffer_mbit) + 1e-4).all()
    # intercepted data never exceeds what was transmitted
    assert ex["eavesdropped"] <= ex["collected"] + float(jnp.sum(out.sent)) + 1e-4
    # (15) and (18)
    assert ex["secure_throughput"] == pytest.approx(
        ex["throughput"] - lam * ex["eavesdropped"], abs=1e-4
    )
    assert ex["reward"] == pytest.approx(
        ex["secure_throughput"] - ex["penalty_collision"] - ex["penalty_speed"], abs=1e-4
    )
    # (2b): the flown step never exceeds t_f v_m, and everyone stays inside the area
    max_step = float(params.v_max * params.t_fly)
    assert (
        np.linalg.norm(np.asarray(new.uav_pos - state.uav_pos), axis=1) <= max_step * (1 + 1e-5)
    ).all()
    assert float(jnp.linalg.norm(new.ea_pos - state.ea_pos)) <= max_step * (1 + 1e-5)
    for pos in (new.uav_pos, new.ea_pos):
        assert (np.asarray(pos) >= 0).all() and (np.asarray(pos) <= float(params.area_size)).all()


def test_routing_loop_moves_data_but_never_creates_it():
    """UAV 0 -> UAV 1 and UAV 1 -> UAV 0: buffers swap contents, nothing reaches the BS."""
    c = compiled(**DEFAULT)
    params = c["params"]
    obs, state = c["reset"](jax.random.PRNGKey(3), params)
    state = state.replace(buffer=jnp.array([5.0, 2.0, 0.0]), queue=jnp.zeros(30))
    action = {
        "move": jnp.zeros((3, 2)),
        "mode": jnp.zeros(3, jnp.int32),
        "next_hop": jnp.array(
            [1, 1, 0], jnp.int32
        ),  # 0 -> UAV 1, 1 -> UAV 0 (first other), 2 -> BS
        "assoc": jnp.zeros(30, jnp.int32),
    }
    exo = c["exo"](jax.random.PRNGKey(4), state, params).replace(arrivals=jnp.zeros(30))
    new, out, ex = c["transition"](state, action, exo, params)
    assert float(ex["delivered"]) == 0.0 and float(ex["dropped"]) == 0.0
    assert float(jnp.sum(new.buffer)) == pytest.approx(7.0, abs=1e-5)
    np.testing.assert_allclose(out.relayed_in[:2], out.sent[::-1][1:], rtol=1e-6)


def test_fixed_world_is_the_same_every_episode_and_random_world_is_not():
    c = compiled(**DEFAULT)
    _, s1 = c["reset"](jax.random.PRNGKey(1), c["params"])
    _, s2 = c["reset"](jax.random.PRNGKey(2), c["params"])
    np.testing.assert_array_equal(s1.world.gu_pos, s2.world.gu_pos)
    random_params = c["params"].replace(randomize_world=jnp.asarray(True))
    _, s3 = c["reset"](jax.random.PRNGKey(1), random_params)
    _, s4 = c["reset"](jax.random.PRNGKey(2), random_params)
    assert not np.allclose(s3.world.gu_pos, s4.world.gu_pos)


def test_ideal_observation_adds_true_queues_and_rates():
    env, params = jaxdt.make(observation="ideal", **SMALL)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    partial, _ = jaxdt.make(**SMALL)
    assert obs.shape[0] == partial.obs_size + 2 * 6
    np.testing.assert_allclose(
        obs[partial.obs_size : partial.obs_size + 6], state.queue / params.uav_buffer_mbit
    )


# --- edges: no NaN anywhere ------------------------------------------------------------------


@pytest.mark.parametrize(
    "overrides",
    [
        {"num_gus": 1, "num_uavs": 1},
        {"num_gus": 200, "num_uavs": 3},
        {"num_gus": 12, "num_uavs": 10},
    ],
    ids=["1gu-1uav", "200gus", "10uavs"],
)
def test_no_nan_at_the_edges(overrides):
    env, params = jaxdt.make(episode_length=6, **overrides)

    @jax.jit
    def run(key):
        obs, state = env.reset(key, params)

        def body(carry, k):
            obs, state = carry
            ka, ks = jax.random.split(k)
            obs, state, r, te, tr, info = env.step(
                ks, state, env.action_space(params).sample(ka), params
            )
            return (obs, state), (obs, r, {k: info[k] for k in INFO_KEYS})

        return jax.lax.scan(body, (obs, state), jax.random.split(key, 8))

    _, outs = run(jax.random.PRNGKey(0))
    chex.assert_tree_all_finite(outs)


@pytest.mark.parametrize("follower", ["best_response", "static", "patrol", "follow_nearest"])
def test_degenerate_geometry_gu_under_uav_and_ea_on_top_of_uav(follower):
    env, params = jaxdt.make(num_gus=4, num_uavs=2, follower=follower)
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    world = state.world.replace(gu_pos=state.world.gu_pos.at[0].set(state.uav_pos[0]))
    state = state.replace(world=world, ea_pos=state.uav_pos[1])
    action = {
        "move": jnp.zeros((2, 2)),
        "mode": jnp.array([0, 1], jnp.int32),
        "next_hop": jnp.zeros(2, jnp.int32),
        "assoc": jnp.array([1, 1, 2, 0], jnp.int32),
    }
    exo = env.sample_exogenous(jax.random.PRNGKey(1), state, params)
    new, out, ex = jax.jit(env.transition)(state, action, exo, params)
    chex.assert_tree_all_finite((new, out, ex))
    obs = env.get_obs(new, params)
    chex.assert_tree_all_finite(obs)


def test_best_response_moves_towards_the_transmitters():
    """With one transmitting GU far from the EA-UAV, the best response closes in on it."""
    env, params = jaxdt.make(num_gus=2, num_uavs=1, follower="best_response")
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    # far enough that the EA-UAV hears the GU at a fraction of the UAV's rate (no saturation)
    world = state.world.replace(gu_pos=jnp.array([[1800.0, 1800.0], [100.0, 100.0]]))
    state = state.replace(
        world=world,
        ea_pos=jnp.array([300.0, 1800.0]),
        uav_pos=jnp.array([[1800.0, 1750.0]]),
        queue=jnp.array([50.0, 0.0]),
    )
    action = {
        "move": jnp.zeros((1, 2)),
        "mode": jnp.zeros(1, jnp.int32),
        "next_hop": jnp.zeros(1, jnp.int32),
        "assoc": jnp.array([1, 0], jnp.int32),
    }
    exo = env.sample_exogenous(jax.random.PRNGKey(1), state, params)
    new, out, ex = jax.jit(env.transition)(state, action, exo, params)
    before = jnp.linalg.norm(state.ea_pos - world.gu_pos[0])
    after = jnp.linalg.norm(new.ea_pos - world.gu_pos[0])
    assert float(before - after) > 50.0  # moved most of its 100 m step towards the source
    static_env, static_params = jaxdt.make(num_gus=2, num_uavs=1, follower="static")
    _, _, ex_static = jax.jit(static_env.transition)(state, action, exo, static_params)
    assert float(ex["eavesdropped"]) > float(ex_static["eavesdropped"])


def test_jamming_reduces_eavesdropping():
    """Same slot, same draws: a second UAV jamming cuts what the EA-UAV intercepts."""
    env, params = jaxdt.make(num_gus=3, num_uavs=2, follower="static")
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    state = state.replace(ea_pos=state.uav_pos[0] + 30.0, queue=jnp.full(3, 20.0))
    base = {
        "move": jnp.zeros((2, 2)),
        "next_hop": jnp.zeros(2, jnp.int32),
        "assoc": jnp.array([1, 1, 0], jnp.int32),
    }
    exo = env.sample_exogenous(jax.random.PRNGKey(1), state, params)
    tr = jax.jit(env.transition)
    _, _, quiet = tr(state, {**base, "mode": jnp.array([0, 0], jnp.int32)}, exo, params)
    _, _, jammed = tr(state, {**base, "mode": jnp.array([0, 1], jnp.int32)}, exo, params)
    assert float(jammed["eavesdropped"]) < 0.5 * float(quiet["eavesdropped"])
    assert float(jammed["collected"]) == pytest.approx(float(quiet["collected"]), rel=1e-5)


def test_best_response_beats_its_own_candidates_and_nearly_matches_a_dense_grid():
    """The default grid's pick scores at least as well as every coarse candidate (staying
    included) and, averaged over random states, within 1% of a 4 x 16 + refine grid
    (benchmarks/best_response.py measures this at scale)."""
    from jaxdt.envs import eavesdropper
    from jaxdt.envs.secure_uav import bs_position, fly

    env, params = jaxdt.make("SecureUAV-v0", num_gus=10)
    space = env.action_space(params)
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    _, state = jax.vmap(env.reset, (0, None))(keys, params)
    act = jax.vmap(space.sample)(keys)
    # a few random slots so buffers, queues and positions are not the take-off ones
    for k in jax.random.split(jax.random.PRNGKey(4), 3):
        _, state, *_ = jax.vmap(env.step, (0, 0, 0, None))(
            jax.random.split(k, 64), state, act, params
        )
    bs = bs_position(params)
    dense = env.cfg.replace(ea_rings=4, ea_angles=16)

    @jax.jit
    @jax.vmap
    def scores(st, a):
        dec = actions.decode(a, params)
        uav = fly(st.uav_pos, dec, params)
        plan = eavesdropper.expected_plan(
            st.world, st.ea_pos, uav, st.queue, st.buffer, dec, params, bs
        )
        grid = eavesdropper.clip_to_area(
            st.ea_pos
            + params.v_max
            * params.t_fly
            * eavesdropper.polar_offsets(env.cfg.ea_rings, env.cfg.ea_angles),
            params,
        )
        picks = jnp.stack(
            [
                eavesdropper.best_response(
                    c, st.world, st.ea_pos, uav, st.queue, st.buffer, dec, params, bs
                )
                for c in (env.cfg, dense)
            ]
        )
        return (
            eavesdropper.safe_scores(picks, st.world, uav, plan, dec, params),
            eavesdropper.safe_scores(grid, st.world, uav, plan, dec, params),
        )

    picked, grid = scores(state, act)
    default, fine = picked[:, 0], picked[:, 1]
    assert jnp.all(default >= grid.max(axis=1) - 1e-5 * jnp.abs(grid.max(axis=1)))
    active = fine > 1e-6
    assert int(active.sum()) > 32
    assert float(jnp.mean(default[active] / fine[active])) > 0.99


def test_poisson_sampler_inverts_the_poisson_cdf_exactly():
    """world.poisson_inverse_cdf(u, rate) = scipy's poisson.ppf(u, rate), on both of its code
    paths (unrolled two-chain pmf; the fori_loop for long supports), up to float32 rounding
    of the CDF at a handful of u's that sit on a CDF step."""
    from scipy import stats

    from jaxdt.envs.world import FULL_UNROLL, poisson_inverse_cdf

    u = np.asarray(jax.random.uniform(jax.random.PRNGKey(7), (4000,)), np.float64)
    for rate, max_count in [(0.3, 20), (1.0, 43), (9.0, 43), (60.0, 2 * FULL_UNROLL)]:
        got = np.asarray(
            jax.jit(poisson_inverse_cdf, static_argnums=2)(
                jnp.asarray(u, jnp.float32), jnp.full(u.shape, rate, jnp.float32), max_count
            )
        )
        want = stats.poisson.ppf(u, rate)
        assert np.all(np.abs(got - want) <= 1.0)
        assert np.mean(got != want) < 2e-3, (rate, np.mean(got != want))
        assert abs(got.mean() - rate) < 4 * np.sqrt(rate / u.size) + 1e-9


def test_peak_arrival_rate_is_validated():
    with pytest.raises(ValueError, match="base_rate \\+ hotspot_rate \\* num_hotspots"):
        jaxdt.make("SecureUAV-v0", base_rate=50.0, hotspot_rate=20.0, num_hotspots=2)


def test_the_served_observation_counts_the_slots_since_each_gu_was_served():
    """``observation="served"`` [I-25]: since_served is 0 where a UAV collected this slot, one
    more elsewhere, 0 again after a reset; the observation appends it / T; nothing else changes
    (the partial observation is its prefix, the transition the same)."""
    over = {"num_gus": 5, "num_uavs": 2, "episode_length": 30}
    c, p = compiled(**over, observation="served"), compiled(**over)
    env, params = c["env"], c["params"]
    assert env.obs_size == p["env"].obs_size + 5
    key = jax.random.PRNGKey(0)
    obs, state = c["reset"](key, params)
    assert not np.asarray(state.since_served).any() and not np.asarray(obs[-5:]).any()
    served_any = unserved_any = False
    for _ in range(12):
        key, ka, ke = jax.random.split(key, 3)
        action = c["sample"](ka)
        exo = c["exo"](ke, state, params)
        new, out, _ = c["transition"](state, action, exo, params)
        served = np.asarray(out.collected).sum(axis=1) > 0
        expect = np.where(served, 0.0, np.asarray(state.since_served) + 1.0)
        np.testing.assert_array_equal(np.asarray(new.since_served), expect)
        obs = np.asarray(env.get_obs(new, params))
        np.testing.assert_allclose(obs[-5:], expect / 30.0, rtol=1e-6)
        np.testing.assert_array_equal(obs[:-5], np.asarray(p["env"].get_obs(new, params)))
        served_any, unserved_any = served_any or served.any(), unserved_any or (~served).any()
        state = new
    assert served_any and unserved_any  # both branches were taken
    assert np.asarray(state.since_served).max() > 1.0
    _, again = c["reset"](key, params)
    assert not np.asarray(again.since_served).any()
