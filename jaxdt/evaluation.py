"""The evaluation protocol: a trained policy in the real env for E held-out episodes.

Every bar, table entry and final number of a figure is an evaluation number from here (learning
curves stay training deployments). One protocol for all methods makes them comparable:

- **Held-out keys.** ``heldout_key(seed)`` = ``fold_in(PRNGKey(seed), EVAL_KEY_OFFSET)``. Training
  draws every key from ``PRNGKey(cfg.seed)`` by ``split``, and ``fold_in`` only with small
  integers (the seed index of ``jaxdt.sweep``, 1 or 7 for a side's stream), never with
  ``EVAL_KEY_OFFSET``: the evaluation root is a derivation of the seed that no training
  computation makes, and a threefry collision with any training key has probability of order
  2^-64 per key pair. The episodes are ``split(heldout_key(seed), E)``.
- **Paired episodes.** The episode keys depend on the seed alone, never on the method or the
  mode: the greedy and the sampled policy, and every method compared at a seed, meet the same
  E initial states and the same per-slot key stream (the exogenous draws differ only where the
  trajectories do). Their per-episode differences are therefore paired.
- **Greedy and sampled.** ``make_act(actor, head, deterministic=True)`` acts with the
  distribution's mode (each head's mode), ``False`` samples; both are reported, and the gap
  greedy - sampled per episode, because a policy that only works through its sampling noise is a
  different finding from one that works deterministically.
- **Full episodes, one program.** Each episode runs ``episode_length`` slots (default
  ``params.max_steps_in_episode``, the env's T) from ``env.reset``; all E episodes are ``vmap``-ed
  and all modes run in one ``jax.jit`` program (no Python loop over episodes or slots).

The per-episode value of a metric is its mean over the episode's slots (slots after a
termination, which SecureUAV never signals, are left out). The CI over episodes measures the
episode noise of one policy; claims across seeds use the per-seed means (``evaluate_batch``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxdt import stats
from jaxdt.rollout import PolicyAct

# 0x5EED_E7A1 ("seed eval"): the fold_in datum that separates the evaluation keys of a seed from
# its training keys; changing it changes every evaluation number.
EVAL_KEY_OFFSET = 0x5EED_E7A1

# the env's per-slot scalars the protocol reports: info keys of SecureUAV's step, plus the reward
METRICS = ("secure_throughput", "throughput", "eavesdropped", "reward")
MODES = ("greedy", "sampled")


def heldout_key(seed: int) -> jax.Array:
    """The evaluation root key of ``seed``: disjoint from training's ``PRNGKey(seed)`` tree."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), EVAL_KEY_OFFSET)


Act = PolicyAct  # the one policy -> action (jaxdt.rollout)


def make_act(actor, head, deterministic: bool) -> Act:
    """``act(actor_params, obs, key) -> env action``: the mode if ``deterministic``, else a sample.

    actor, head: from ``jaxdt.rl.ppo.make_actor_critic(pcfg, env, params)`` (its 1st and 3rd).
    """
    return PolicyAct(actor, head, bool(deterministic))


def make_acts(actor, head) -> dict[str, Act]:
    """Both modes, as ``evaluate`` takes them: ``{"greedy": mode, "sampled": sample}``."""
    return {"greedy": make_act(actor, head, True), "sampled": make_act(actor, head, False)}


def acts_for(env, params, pcfg) -> dict[str, Act]:
    """``make_acts`` for the networks ``ppo.make_train(pcfg, env, params)`` trains."""
    from jaxdt.rl import ppo

    actor, _, head = ppo.make_actor_critic(pcfg, env, params)
    return make_acts(actor, head)


def _as_modes(acts) -> tuple[tuple[str, Callable], ...]:
    if callable(acts) and not isinstance(acts, Mapping):
        raise TypeError("evaluate takes {mode: act}, e.g. make_acts(actor, head) for both modes")
    return tuple((str(name), fn) for name, fn in acts.items())


def episode_length_of(env, params, episode_length: int | None) -> int:
    """The slots of one evaluation episode: ``episode_length`` or the env's T (a Python int).

    An episode is never longer than T: the env would then run past its time limit unreset."""
    max_steps = getattr(params, "max_steps_in_episode", None)
    if max_steps is not None:
        full = int(np.min(np.asarray(jax.device_get(max_steps))))  # [] or [S] per seed
    else:
        full = int(env.cfg.episode_length)
    if episode_length is None:
        return full
    if not 1 <= int(episode_length) <= full:
        raise ValueError(f"episode_length={episode_length} outside [1, T={full}]")
    return int(episode_length)


def _episode(env, act, mask_fn, length, metrics, params, actor_params, key):
    """One episode from ``env.reset``: -> {metric: [] mean over its slots} for ``metrics``
    ("reward" or info keys of the env's step)."""
    k_reset, k_slots = jax.random.split(key)
    obs, state = env.reset(k_reset, params)

    def slot(carry, k):
        obs, state, alive = carry
        k_act, k_env = jax.random.split(k)
        mask = None if mask_fn is None else mask_fn(state, params)
        action = (
            act(actor_params, obs, k_act) if mask is None else act(actor_params, obs, k_act, mask)
        )
        # step_env: one episode needs no auto-reset (T slots from reset; length <= T is checked)
        obs, state, reward, terminated, info = env.step_env(k_env, state, action, params)
        values = {m: (reward if m == "reward" else info[m]) for m in metrics}
        weight = alive.astype(jnp.float32)
        rec = {m: weight * jnp.asarray(v, jnp.float32) for m, v in values.items()}
        return (obs, state, jnp.logical_and(alive, jnp.logical_not(terminated))), (rec, weight)

    carry = (obs, state, jnp.asarray(True))
    _, (rec, weight) = jax.lax.scan(slot, carry, jax.random.split(k_slots, length))
    count = jnp.maximum(jnp.sum(weight), 1.0)
    return {m: jnp.sum(v) / count for m, v in rec.items()}


def _episodes(env, modes, mask_fn, episodes, length, metrics, params, actor_params, key):
    """All modes on the same E episode keys: -> {mode: {metric: [E]}}."""
    keys = jax.random.split(key, episodes)
    return {
        name: jax.vmap(
            functools.partial(_episode, env, act, mask_fn, length, metrics, params, actor_params)
        )(keys)
        for name, act in modes
    }


_STATIC = ("env", "modes", "mask_fn", "episodes", "length", "metrics")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _run(params, actor_params, key, *, env, modes, mask_fn, episodes, length, metrics):
    return _episodes(env, modes, mask_fn, episodes, length, metrics, params, actor_params, key)


@functools.partial(jax.jit, static_argnames=(*_STATIC, "params_axis"))
def _run_batch(
    params, actor_params, keys, *, env, modes, mask_fn, episodes, length, metrics, params_axis
):
    fn = functools.partial(_episodes, env, modes, mask_fn, episodes, length, metrics)
    return jax.vmap(fn, in_axes=(params_axis, 0, 0))(params, actor_params, keys)


def _summarise(per_episode: dict, axis: int) -> dict:
    """{mode: {metric: array}} -> the report: mean and ci95 over ``axis``, plus the gap."""
    out = {}
    for name, metrics in per_episode.items():
        out[name] = {}
        for m, v in metrics.items():
            mean, half = stats.mean_ci(v, axis=axis)
            out[name][m] = {"values": v, "mean": mean, "ci95": half}
    if "greedy" in per_episode and "sampled" in per_episode:
        out["gap"] = {}
        for m in per_episode["greedy"]:
            v = per_episode["greedy"][m] - per_episode["sampled"][m]  # paired: same episodes
            mean, half = stats.mean_ci(v, axis=axis)
            out["gap"][m] = {"values": v, "mean": mean, "ci95": half}
    return out


def evaluate(
    env,
    params,
    act,
    actor_params,
    key,
    *,
    episodes: int = 64,
    episode_length: int | None = None,
    mask_fn: Callable | None = None,
    metrics: tuple[str, ...] = METRICS,
) -> dict:
    """Run a policy for ``episodes`` held-out episodes in ``env`` (the real env, ``params``).

    act: ``{mode: act}`` (``make_acts(actor, head)`` for greedy and sampled); actor_params: the
    actor's parameters (``params["actor"]`` of a PPO run); key: ``heldout_key(seed)``;
    mask_fn: optional ``fn(state, params) -> action mask`` (``env.action_mask`` where GUs/UAVs
    are padded), passed to ``act`` as its 4th argument.

    -> ``{"episodes": E, "episode_length": T, mode: {metric: {"values": [E], "mean": float,
    "ci95": float}}, "gap": same, greedy - sampled}`` for each of ``metrics`` ("reward" or info
    keys of the env's step; default ``METRICS``), as NumPy; the gap is there when both modes
    are. ``summary(result)`` gives the JSON the results need.
    """
    modes = _as_modes(act)
    length = episode_length_of(env, params, episode_length)
    per = _run(
        params,
        actor_params,
        key,
        env=env,
        modes=modes,
        mask_fn=mask_fn,
        episodes=int(episodes),
        length=length,
        metrics=tuple(metrics),
    )
    per = jax.tree.map(np.asarray, per)
    out = _summarise(per, axis=0)
    return {"episodes": int(episodes), "episode_length": length, **_floats(out)}


def evaluate_batch(
    env,
    params,
    act,
    actor_params,
    keys,
    *,
    episodes: int = 64,
    episode_length: int | None = None,
    mask_fn: Callable | None = None,
    params_axis: int | None = None,
    metrics: tuple[str, ...] = METRICS,
) -> dict:
    """``evaluate`` for S seeds at once (one program, vmapped over seeds then episodes).

    actor_params: pytree with a leading seed axis [S, ...]; keys: [S] (``heldout_key`` of each
    seed, e.g. ``jax.vmap(heldout_key)(jnp.arange(S))``); params_axis: 0 if ``params`` has a
    leading seed axis too (a world per seed), None to share one.

    -> ``{"episodes", "episode_length", "seeds": S, mode: {metric: {"episodes": [S, E],
    "values": [S] per-seed means, "mean": float, "ci95": float over seeds}}, "gap": same}``.
    The per-seed values are what ``stats.paired`` compares across methods.
    """
    modes = _as_modes(act)
    length = episode_length_of(env, params, episode_length)
    per = _run_batch(
        params,
        actor_params,
        keys,
        env=env,
        modes=modes,
        mask_fn=mask_fn,
        episodes=int(episodes),
        length=length,
        metrics=tuple(metrics),
        params_axis=params_axis,
    )
    per = jax.tree.map(np.asarray, per)
    per_seed = jax.tree.map(lambda v: v.mean(axis=1), per)
    out = _floats(_summarise(per_seed, axis=0))
    for name, metrics in out.items():
        source = (
            per[name] if name in per else {m: per["greedy"][m] - per["sampled"][m] for m in metrics}
        )
        for m in metrics:
            metrics[m]["episodes"] = source[m]
    return {"episodes": int(episodes), "episode_length": length, "seeds": len(keys), **out}


def _floats(out: dict) -> dict:
    """Scalar means and CIs as Python floats (arrays stay arrays)."""
    return {
        name: {
            m: {k: (float(v) if np.ndim(v) == 0 else v) for k, v in entry.items()}
            for m, entry in metrics.items()
        }
        for name, metrics in out.items()
    }


def summary(result: dict, metric: str = "secure_throughput") -> dict:
    """The result file's ``"eval"`` entry of one method: ``{mode: {"mean", "ci95"}}`` for each
    mode and the gap, for ``metric`` (Mbit/slot for the throughputs), JSON-ready."""
    return {
        name: {
            "mean": float(result[name][metric]["mean"]),
            "ci95": float(result[name][metric]["ci95"]),
        }
        for name in (*MODES, "gap")
        if name in result
    }
