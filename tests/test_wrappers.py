"""The Gymnasium wrapper: gymnasium's own env checker (Dict and flat Box actions), truncation at T,
the flat decoding, and rewards equal to the JAX env's for the same seed and actions."""

from __future__ import annotations

import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import jaxdt  # noqa: E402
from jaxdt.wrappers import GymnasiumEnv  # noqa: E402

SMALL = dict(num_gus=4, num_uavs=2, episode_length=6)


@pytest.fixture(scope="module")
def envs():
    return {
        flat: GymnasiumEnv("SecureUAV-v0", seed=3, flatten=flat, **SMALL) for flat in (False, True)
    }


@pytest.mark.parametrize("flat", [False, True])
def test_gymnasium_env_checker_passes(envs, flat):
    env = envs[flat]
    assert isinstance(env, gymnasium.Env)
    with warnings.catch_warnings():
        # only the unbounded observation Box is warned about (normalised, but not clipped, rates)
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env, skip_render_check=True)
    space = env.action_space
    if flat:
        assert isinstance(space, gymnasium.spaces.Box) and space.shape == (2 * 2 + 2 + 2 + 4,)
        assert (space.low == -1).all() and (space.high == 1).all()
    else:
        assert isinstance(space, gymnasium.spaces.Dict)
        assert set(space.spaces) == {"move", "mode", "next_hop", "assoc"}
        assert space["move"].shape == (2, 2) and list(space["assoc"].nvec) == [3] * 4


def test_episode_truncates_at_T_with_python_types(envs):
    env = envs[False]
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape and info == {}
    for t in range(1, SMALL["episode_length"] + 1):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
        assert all(type(v) is float for v in info.values()) and "ea_reward" in info
        assert obs.dtype == np.float32 and np.isfinite(obs).all()
        assert not terminated and truncated == (t == SMALL["episode_length"])
    # the last observation is the episode's own (time feature = T/T), not a reset one
    assert obs[-1] == pytest.approx(1.0)


def test_flat_decoding_covers_every_choice(envs):
    env = envs[True]
    n = env.action_space.shape[0]
    low = env.decode_flat(-np.ones(n))
    high = env.decode_flat(np.ones(n))
    assert (low["move"] == -1).all() and (high["move"] == 1).all()
    assert (low["mode"] == 0).all() and (high["mode"] == 1).all()
    assert (low["assoc"] == 0).all() and (high["assoc"] == 2).all()  # Z + 1 = 3 choices
    mid = env.decode_flat(np.r_[np.zeros(4), -0.2, 0.2, -0.2, 0.2, -0.5, 0.0, 0.5, 0.9])
    assert mid["mode"].tolist() == [0, 1] and mid["next_hop"].tolist() == [0, 1]
    assert mid["assoc"].tolist() == [0, 1, 2, 2]


@pytest.mark.parametrize("flat", [False, True])
def test_rewards_equal_the_jax_env(envs, flat):
    env = envs[flat]
    jenv, params = jaxdt.make("SecureUAV-v0", **SMALL)
    env.action_space.seed(5)
    actions = [env.action_space.sample() for _ in range(SMALL["episode_length"] + 2)]
    obs, _ = env.reset(seed=11)
    got = []
    for a in actions[: SMALL["episode_length"]]:
        obs, reward, _, truncated, info = env.step(a)
        got.append((reward, info["ea_reward"], info["secure_throughput"]))
    assert truncated

    key = jax.random.PRNGKey(11)
    key, k = jax.random.split(key)
    _, state = jenv.reset(k, params)
    want = []
    for a in actions[: SMALL["episode_length"]]:
        ja = env.decode_flat(a) if flat else a
        ja = {
            name: jnp.asarray(v, jnp.float32 if name == "move" else jnp.int32)
            for name, v in ja.items()
        }
        key, k = jax.random.split(key)
        _, state, reward, _, _, info = jenv.step(k, state, ja, params)
        want.append((float(reward), float(info["ea_reward"]), float(info["secure_throughput"])))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert np.abs(np.asarray(want)[:, 0]).sum() > 0  # a non-trivial comparison


def test_bad_arguments_are_explained():
    env, params = jaxdt.make("SecureUAV-v0", **SMALL)
    with pytest.raises(ValueError, match="overrides"):
        GymnasiumEnv(env, num_gus=3)
    with pytest.raises(ValueError, match="params"):
        GymnasiumEnv("SecureUAV-v0", params=params)
    with pytest.raises(RuntimeError, match="reset"):
        GymnasiumEnv(env, params=params).step(None)


def test_missing_gymnasium_names_the_fix(monkeypatch):
    import builtins

    from jaxdt import wrappers

    real_import = builtins.__import__

    def no_gymnasium(name, *args, **kwargs):
        if name == "gymnasium" or name.startswith("gymnasium."):
            raise ImportError("No module named 'gymnasium'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_gymnasium)
    with pytest.raises(ImportError, match="pip install gymnasium"):
        wrappers._gymnasium()


@pytest.mark.parametrize("name", jaxdt.registered())
def test_gymnasium_make_finds_every_jaxdt_env(name):
    env = gymnasium.make(f"jaxdt/{name}", seed=3, flatten=True, **SMALL)
    inner = env.unwrapped
    assert (
        isinstance(inner, GymnasiumEnv)
        and inner.flatten
        and inner.jax_env.cfg.num_gus == SMALL["num_gus"]
    )
    assert env.spec.id == f"jaxdt/{name}" and env.spec.max_episode_steps is None
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    for t in range(1, SMALL["episode_length"] + 1):
        *_, truncated, _ = env.step(env.action_space.sample())
        assert truncated == (t == SMALL["episode_length"])


def test_gymnasium_make_imports_jaxdt_itself():
    # a fresh process: the "module:" prefix makes gymnasium import (and so register) jaxdt.wrappers
    code = (
        "import gymnasium\n"
        "env = gymnasium.make('jaxdt.wrappers:jaxdt/SecureUAV-v0', num_gus=4, num_uavs=2)\n"
        "assert env.unwrapped.jax_env.cfg.num_gus == 4\n"
        "assert 'jaxdt/SecureUAV-RandomWorld-v0' in gymnasium.registry\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
