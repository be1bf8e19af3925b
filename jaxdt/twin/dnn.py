"""The DNN twin: the model-free baseline of the paper's GPR-vs-DNN comparison (Sec. V, Fig. dt3).

A small ensemble of MLPs (flax linen) regresses the same buffers as ``jaxdt.twin.gpr``, with the
same call conventions, so either can build a twin: ``fit(X, Y, mask) -> DNNModel`` and
``predict(model, Xq) -> (mean, var)``.

* Inputs are standardised per dimension and targets per output over the valid rows.
* The loss is the masked MSE: mask [N] weights each row, so a padded buffer trains exactly as the
  unpadded one would (padded rows have zero weight and zeroed values) and every fill level shares
  one compilation.
* E members with independent initialisations (and, with minibatches, independent batches) are
  trained at once: the parameters are stacked on a leading axis and ``vmap``ped; Adam is
  element-wise, so one optimiser over the stack is E independent optimisers.
* The whole training is one jitted ``lax.scan`` over ``num_steps`` Adam steps (full batch by
  default, or ``batch_size`` rows drawn per step from the valid ones).
* ``var`` is the spread of the members' predictions. An ensemble's variance is a heuristic
  measure of disagreement, not a Bayesian posterior variance like (26): it is not calibrated,
  it depends on the initialisation scale and the number of members, and it can be small far
  from the data where the members happen to extrapolate alike.

Shapes: N rows (the buffer capacity), d inputs, K outputs, M queries, E members.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxdt import rng
from jaxdt.twin import models


class MLP(nn.Module):
    """x [..., d] -> [..., K]: Dense + tanh hidden layers, linear output."""

    hidden: Sequence[int]
    outputs: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.tanh(nn.Dense(width)(x))
        return nn.Dense(self.outputs)(x)


@struct.dataclass
class DNNModel:
    """A trained ensemble, as a pytree.

    params: the members' flax parameters, every leaf with a leading [E] axis;
    x_offset, x_scale: [d] (inputs are (X - x_offset) / x_scale); y_mean, y_std: [K];
    losses: [num_steps] the training loss (masked MSE in standardised units, mean over members)
    at each step; hidden: the hidden widths; single_output: Y was [N].
    """

    params: Any
    x_offset: jax.Array
    x_scale: jax.Array
    y_mean: jax.Array
    y_std: jax.Array
    losses: jax.Array
    hidden: tuple = struct.field(pytree_node=False, default=(64, 64))
    single_output: bool = struct.field(pytree_node=False, default=False)

    @property
    def ensemble(self) -> int:
        """E, the number of members."""
        return jax.tree.leaves(self.params)[0].shape[0]


def _units(X: jax.Array, Y: jax.Array, m: jax.Array):
    """Per-dimension input offset/scale [d] and per-output target mean/std [K] of the valid rows."""
    n = jnp.maximum(jnp.sum(m), 1.0)
    x_offset = (m @ X) / n
    x_scale = jnp.sqrt(m @ jnp.square(X - x_offset) / n)
    y_mean = (m @ Y) / n
    y_std = jnp.sqrt(m @ jnp.square(Y - y_mean) / n)
    # degenerate buffers (empty, one row, a constant column) keep unit scales
    return x_offset, jnp.where(x_scale > 0, x_scale, 1.0), y_mean, jnp.where(y_std > 0, y_std, 1.0)


def _init(net: MLP, key: jax.Array, d: int, ensemble: int):
    """E members' parameters, stacked: LeCun-normal kernels N(0, 1/fan_in), zero biases.

    flax's default initialiser draws a truncated normal per layer (and under vmap per member);
    on the CPU each threefry draw costs seconds of compile time, so all kernels of all members
    come from one flat normal draw instead.
    """
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, d)))
    leaves, treedef = jax.tree.flatten(shapes)
    sizes = [math.prod(leaf.shape) for leaf in leaves if leaf.ndim == 2]
    flat = rng.normal(key, (ensemble, sum(sizes)))
    out, start = [], 0
    for leaf in leaves:
        if leaf.ndim == 2:  # a Dense kernel [fan_in, fan_out]
            size = math.prod(leaf.shape)
            w = flat[:, start : start + size].reshape((ensemble, *leaf.shape))
            out.append(w / math.sqrt(leaf.shape[0]))
            start += size
        else:
            out.append(jnp.zeros((ensemble, *leaf.shape), leaf.dtype))
    return jax.tree.unflatten(treedef, out)


def _member_loss(net: MLP, params, x: jax.Array, y: jax.Array, w: jax.Array) -> jax.Array:
    """Weighted MSE of one member: sum_n w_n mean_k (f(x_n) - y_n)^2 / sum_n w_n."""
    err = jnp.mean(jnp.square(net.apply(params, x) - y), axis=-1)
    return jnp.sum(w * err) / jnp.maximum(jnp.sum(w), 1.0)


def _fit(X, Y, mask, key, lr, num_steps: int, hidden: tuple, ensemble: int, batch_size: int | None):
    """Jitted body of `fit`: X [N, d], Y [N, K], mask [N] bool."""
    valid = mask[:, None]
    X, Y = jnp.where(valid, X, 0.0), jnp.where(valid, Y, 0.0)  # padded rows cannot leak (even NaN)
    m = mask.astype(X.dtype)
    x_offset, x_scale, y_mean, y_std = _units(X, Y, m)
    x = jnp.where(valid, (X - x_offset) / x_scale, 0.0)
    y = jnp.where(valid, (Y - y_mean) / y_std, 0.0)

    net = MLP(hidden, Y.shape[1])
    k_init, k_batch = jax.random.split(key)
    params = _init(net, k_init, X.shape[1], ensemble)
    schedule = optax.cosine_decay_schedule(lr, num_steps, alpha=0.1)
    opt = optax.adam(schedule)

    def total_loss(params, k):
        if batch_size is None:  # full batch: every member sees every valid row
            per_member = jax.vmap(lambda p: _member_loss(net, p, x, y, m))(params)
        else:  # each member draws its own rows, uniformly among the valid ones
            logits = jnp.where(mask, 0.0, -jnp.inf)
            logits = jnp.where(jnp.any(mask), logits, 0.0)  # an empty buffer: weights are all 0

            def member(p, k):
                idx = jax.random.categorical(k, logits, shape=(batch_size,))
                return _member_loss(net, p, x[idx], y[idx], m[idx])

            per_member = jax.vmap(member)(params, jax.random.split(k, ensemble))
        # members are independent: the sum's gradient w.r.t. member e is member e's own gradient
        return jnp.sum(per_member), jnp.mean(per_member)

    def step(carry, k):
        params, state = carry
        grads, loss = jax.grad(total_loss, has_aux=True)(params, k)
        updates, state = opt.update(grads, state, params)
        return (optax.apply_updates(params, updates), state), loss

    # full batch needs no keys: skip the threefry draw (it dominates compile time on the CPU)
    keys = None if batch_size is None else jax.random.split(k_batch, num_steps)
    (params, _), losses = jax.lax.scan(step, (params, opt.init(params)), keys, length=num_steps)
    return DNNModel(params, x_offset, x_scale, y_mean, y_std, losses, hidden=hidden)


_fit_jit = jax.jit(_fit, static_argnames=("num_steps", "hidden", "ensemble", "batch_size"))


def _as_arrays(X, Y, mask):
    """-> float32 X [N, d], Y [N, K], bool mask [N]; and whether Y was [N]."""
    X = jnp.asarray(X, jnp.float32)
    Y = jnp.asarray(Y, jnp.float32)
    single = Y.ndim == 1
    Y = Y[:, None] if single else Y
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"expected X [N, d] and Y [N] or [N, K], got {X.shape} and {Y.shape}")
    mask = jnp.ones(X.shape[0], bool) if mask is None else jnp.asarray(mask, bool)
    if mask.shape != (X.shape[0],):
        raise ValueError(f"mask must be [N] = [{X.shape[0]}], got {mask.shape}")
    return X, Y, mask, single


def fit(
    X,
    Y,
    mask=None,
    *,
    num_steps: int = 2000,
    hidden: Sequence[int] = (64, 64),
    ensemble: int = 4,
    key: jax.Array | None = None,
    lr: float = 1e-2,
    batch_size: int | None = None,
) -> DNNModel:
    """Train an ensemble of MLPs on a buffer, in float32.

    X: [N, d] inputs; Y: [N] or [N, K] targets; mask: [N] bool, True for valid rows (None: all).
    N is the buffer capacity: every fill level reuses one compilation per
    (N, d, K, num_steps, hidden, ensemble, batch_size); lr and the data are traced.
    num_steps: Adam steps (learning rate lr, cosine-decayed to lr / 10); hidden: hidden widths;
    ensemble: E members (E >= 1; E = 1 has zero variance); key: PRNG key of the initialisations
    and minibatches (default PRNGKey(0)); batch_size: rows per member per step drawn (with
    replacement) from the valid rows, None = full batch (deterministic given key).
    Jittable (all arguments but the static ones may be traced).
    """
    if num_steps < 1 or ensemble < 1:
        raise ValueError(f"num_steps={num_steps} and ensemble={ensemble} must be >= 1")
    X, Y, mask, single = _as_arrays(X, Y, mask)
    key = jax.random.PRNGKey(0) if key is None else key
    model = _fit_jit(
        X,
        Y,
        mask,
        key,
        jnp.asarray(lr, jnp.float32),
        num_steps=num_steps,
        hidden=tuple(int(h) for h in hidden),
        ensemble=int(ensemble),
        batch_size=batch_size,
    )
    return model.replace(single_output=single)


def _members(model: DNNModel, Xq: jax.Array) -> jax.Array:
    """Each member's standardised prediction at Xq [M, d]. -> [E, M, K]."""
    net = MLP(model.hidden, model.y_mean.shape[0])
    xq = (jnp.asarray(Xq, jnp.float32) - model.x_offset) / model.x_scale
    return jax.vmap(lambda p: net.apply(p, xq))(model.params)


def _predict(model: DNNModel, Xq: jax.Array):
    f = _members(model, Xq)  # [E, M, K]
    e = f.shape[0]
    mean = model.y_mean + jnp.mean(f, axis=0) * model.y_std
    # sample variance over members (ddof = 1), averaged over outputs, standardised units
    var = jnp.sum(jnp.square(f - jnp.mean(f, axis=0)), axis=0) / max(e - 1, 1)
    var = jnp.mean(var, axis=-1)
    if model.single_output:
        return mean[:, 0], var * model.y_std[0] ** 2
    return mean, var


_predict_jit = jax.jit(_predict)


def predict(model: DNNModel, Xq) -> tuple[jax.Array, jax.Array]:
    """The ensemble's mean and spread at queries Xq [M, d], with gpr.predict's conventions.

    mean: [M] if the model was fitted on Y [N], else [M, K], in Y's units (the members' average).
    var: [M], the members' sample variance (a heuristic, not a posterior: see the module
    docstring). With one output, in Y's units squared; with K > 1, in standardised units,
    averaged over the outputs (``variance_per_output`` scales it per output, as for the GP).
    Jittable and vmappable over stacked models.
    """
    return _predict_jit(model, Xq)


def variance_per_output(model: DNNModel, var: jax.Array) -> jax.Array:
    """predict's var [M] -> [M, K] in each output's units squared (the gpr convention)."""
    common = var / model.y_std[0] ** 2 if model.single_output else var
    return common[:, None] * jnp.square(model.y_std)


def loss(model: DNNModel, X, Y, mask=None) -> jax.Array:
    """Each member's masked MSE (the training loss, standardised units) on rows X, Y. -> [E]."""
    X, Y, mask, _ = _as_arrays(X, Y, mask)
    net = MLP(model.hidden, model.y_mean.shape[0])
    valid = mask[:, None]
    x = jnp.where(valid, (X - model.x_offset) / model.x_scale, 0.0)
    y = jnp.where(valid, (Y - model.y_mean) / model.y_std, 0.0)
    m = mask.astype(jnp.float32)
    return jax.vmap(lambda p: _member_loss(net, p, x, y, m))(model.params)


def fit_channel_map_dnn(X, Y, mask, area_size: float, grid_size: int = 48, **options):
    """The DNN twin's channel map, the same ChannelMap pytree as ``models.fit_channel_map``.

    X: [C, 2] UAV positions (m); Y: [C, Q] measured gains (dB); mask: [C]; options: ``fit``'s.
    -> (ChannelMap (float32), the DNNModel). ``var`` is the ensemble spread in standardised
    units (shared by all GUs) and ``y_std`` each GU's target scale, as for the GP map, so the
    twin env and its mismatch term use a DNN twin unchanged.
    """
    model = fit(X, Y, mask, **options)
    nodes = models.grid_points(area_size, grid_size)
    mean, var = predict(model, nodes)
    q = np.shape(Y)[1]
    cmap = models.ChannelMap(
        mean_db=jnp.asarray(mean, jnp.float32).reshape(grid_size, grid_size, q),
        var=jnp.asarray(var, jnp.float32).reshape(grid_size, grid_size),
        y_std=jnp.asarray(model.y_std, jnp.float32),
        cell=jnp.asarray(area_size / (grid_size - 1), jnp.float32),
    )
    return cmap, model
