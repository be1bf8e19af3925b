"""Action distributions chosen from the action space, built from distrax parts.

``make_distribution_head(space)`` reads a space by duck typing (gymnax's and ``jaxdt.spaces``
alike) and returns a *head*: a small frozen description of what the actor must output and how
that output becomes a distribution. Every head has

- ``param_size``: width of the actor's observation-dependent output (logits, Gaussian means);
- ``log_std_init``: initial values of the state-independent log-stds (empty for discrete heads);
- ``distribution(params, log_std, mask=None)``: a ``distrax.Distribution`` over *raw* actions;
- ``to_action(raw)``: the action the environment receives.

Space -> distribution:

- ``Discrete(n)``: ``distrax.Categorical`` over ``n`` logits.
- ``MultiDiscrete(nvec)``: one categorical per entry, logits padded to ``max(nvec)`` (padding is
  masked), joined by ``distrax.Independent``.
- ``Box(low, high)``: a tanh-squashed diagonal Gaussian. The learner samples, stores and scores
  the *pre-squash* Gaussian value ``u``; the environment receives
  ``low + (high - low) * (tanh(u) + 1) / 2``. The change of variables adds
  ``-sum log|da/du|`` to the log-prob, a term that does not depend on the policy's parameters,
  so PPO's ratio ``pi_new(a) / pi_old(a)`` is the same in ``u`` and in ``a`` and we never invert
  ``tanh`` (``atanh`` of a saturated float32 action is infinite). ``squashed_distribution``
  gives the action-space density (a ``distrax.Transformed``) for anyone who needs it. The
  entropy a Box head reports is the pre-squash Gaussian's (the squashed one has no closed form);
  it is exact for the ``u``-space distribution that the learner optimises. Unbounded dimensions
  (infinite ``low``/``high``) are left unsquashed.
- ``Dict(spaces)``: ``distrax.Joint`` of the components: log-prob and entropy are sums.

Masks (categorical components only): a boolean array shaped like the logits, ``[..., n]`` for
``Discrete`` and ``[..., *nvec.shape, max(nvec)]`` for ``MultiDiscrete``, ``True`` = allowed; a
``Dict`` head takes a dict of masks keyed like the space (missing keys are unmasked). Masked
logits are set to ``MASKED_LOGIT``: such actions are never sampled and carry no probability, so
log-probs and entropies are those of the categorical renormalised over the allowed actions.
At least one action per categorical must be allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import distrax
import jax
import jax.numpy as jnp
import numpy as np

# Finite, not -inf: exp() underflows to exactly 0 while gradients stay NaN-free.
MASKED_LOGIT = -1e9
# Bounds on a Gaussian log-std: keeps exp() finite and the density from collapsing to a spike.
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


# --- the component distributions ---------------------------------------------------------------
def masked_logits(logits: jax.Array, mask: jax.Array | None) -> jax.Array:
    """``logits`` with disallowed entries (``mask == False``) set to ``MASKED_LOGIT``."""
    if mask is None:
        return logits
    return jnp.where(mask, logits, MASKED_LOGIT)


# Category counts up to this get SmallCategorical's unrolled normalisation.
MAX_UNROLLED_CATEGORIES = 8


def _unrolled_sum(x: jax.Array) -> jax.Array:
    """x [..., n] -> [...]: the sum over the last axis as n - 1 elementwise adds."""
    total = x[..., 0]
    for i in range(1, x.shape[-1]):
        total = total + x[..., i]
    return total


def _unrolled_log_softmax(logits: jax.Array) -> jax.Array:
    """``jax.nn.log_softmax(logits, axis=-1)`` [..., n] with the max and the sum unrolled."""
    shift = logits[..., 0]
    for i in range(1, logits.shape[-1]):
        shift = jnp.maximum(shift, logits[..., i])
    shifted = logits - jax.lax.stop_gradient(shift)[..., None]
    return shifted - jnp.log(_unrolled_sum(jnp.exp(shifted)))[..., None]


class SmallCategorical(distrax.Categorical):
    """``distrax.Categorical`` over a few categories (``n <= MAX_UNROLLED_CATEGORIES``).

    Why not distrax's own: it normalises the logits with ``jax.nn.log_softmax`` when it is
    built and again in ``entropy``. Here those are reductions over a trailing axis of 2-4 (the
    30 GU-association heads of 4 choices, mode, next hop), which XLA's CPU backend runs far below
    its peak, and a large share of a PPO training step on SecureUAV-v0. Unrolling the max and the
    sum into elementwise ops over the n category slices, and normalising once, measured faster
    (docs/PERFORMANCE.md). Everything else (sampling, ``log_prob``, ``mode``, KL) is
    distrax's code, run on these normalised logits; tests/test_distributions.py checks every
    method against ``distrax.Categorical``.
    """

    def __init__(self, logits: jax.Array):
        # distrax's checks; its own normalisation is then unused, so jit drops it.
        super().__init__(logits=logits)
        self._normalised = _unrolled_log_softmax(jnp.asarray(logits))

    @property
    def logits(self) -> jax.Array:
        return self._normalised

    @property
    def probs(self) -> jax.Array:
        return jnp.exp(self._normalised)

    def entropy(self) -> jax.Array:
        log_p = self._normalised
        p = jnp.exp(log_p)
        # As distrax: an impossible category (p == 0, e.g. masked) adds exactly 0, never NaN.
        return -_unrolled_sum(jnp.where(p == 0.0, 0.0, p * log_p))


def categorical(logits: jax.Array, mask: jax.Array | None = None) -> distrax.Categorical:
    """A categorical over the last axis of ``logits`` [..., n]; ``mask`` [..., n] bool."""
    logits = masked_logits(logits, mask)
    if logits.shape[-1] <= MAX_UNROLLED_CATEGORIES:
        return SmallCategorical(logits)
    return distrax.Categorical(logits=logits)


def diag_gaussian(mean: jax.Array, log_std: jax.Array) -> distrax.MultivariateNormalDiag:
    """A diagonal Gaussian over the last axis; ``log_std`` is clipped to the allowed range."""
    std = jnp.exp(jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX))
    return distrax.MultivariateNormalDiag(mean, jnp.broadcast_to(std, mean.shape))


def _squash_bijector(low: np.ndarray, high: np.ndarray) -> distrax.Bijector:
    """u -> low + (high - low) * (tanh(u) + 1) / 2, elementwise over a vector event."""
    mid, half = (high + low) / 2.0, (high - low) / 2.0
    affine = distrax.ScalarAffine(shift=jnp.asarray(mid), scale=jnp.asarray(half))
    return distrax.Block(distrax.Chain([affine, distrax.Tanh()]), ndims=1)


# --- heads ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CategoricalHead:
    """``Discrete`` (``shape == ()``) or ``MultiDiscrete`` (``shape == nvec.shape``)."""

    nvec: tuple[int, ...]  # categories per entry, flattened; (n,) for Discrete
    shape: tuple[int, ...]  # shape of one action; () for Discrete

    @property
    def max_n(self) -> int:
        return max(self.nvec)

    @property
    def param_size(self) -> int:
        return len(self.nvec) * self.max_n

    @property
    def log_std_init(self) -> tuple[float, ...]:
        return ()

    def _padding_mask(self) -> np.ndarray:
        """[*shape, max_n] bool: True where the category exists (entries with nvec < max_n)."""
        valid = np.arange(self.max_n)[None, :] < np.asarray(self.nvec)[:, None]
        return valid.reshape(*self.shape, self.max_n)

    def distribution(self, params, log_std=None, mask=None) -> distrax.Distribution:
        """``params`` [..., param_size] logits -> distribution over int actions [..., *shape]."""
        logits = params.reshape(*params.shape[:-1], *self.shape, self.max_n)
        padding = self._padding_mask()
        allowed = None if padding.all() else jnp.asarray(padding)
        if mask is not None:
            allowed = mask if allowed is None else jnp.logical_and(allowed, mask)
        dist = categorical(logits, allowed)
        if self.shape:
            return distrax.Independent(dist, reinterpreted_batch_ndims=len(self.shape))
        return dist

    def to_action(self, raw: jax.Array) -> jax.Array:
        return raw


@dataclasses.dataclass(frozen=True)
class SquashedGaussianHead:
    """``Box``: a diagonal Gaussian over ``u`` [d], squashed into ``[low, high]`` by ``to_action``."""

    low: tuple[float, ...]  # flattened, one per dimension (may be -inf)
    high: tuple[float, ...]  # flattened (may be +inf)
    shape: tuple[int, ...]  # shape of one action
    init_log_std: float = 0.0

    @property
    def param_size(self) -> int:
        return len(self.low)

    @property
    def log_std_init(self) -> tuple[float, ...]:
        return (self.init_log_std,) * len(self.low)

    def _bounds(self):
        low, high = np.asarray(self.low, np.float32), np.asarray(self.high, np.float32)
        bounded = np.isfinite(low) & np.isfinite(high)
        return np.where(bounded, low, -1.0), np.where(bounded, high, 1.0), bounded

    def distribution(self, params, log_std, mask=None) -> distrax.Distribution:
        """``params`` [..., d] means, ``log_std`` [d] -> Gaussian over raw ``u`` [..., d]."""
        del mask  # continuous components take no mask
        return diag_gaussian(params, log_std)

    def to_action(self, raw: jax.Array) -> jax.Array:
        """u [..., d] -> action [..., *shape] inside the box (unbounded dimensions pass through)."""
        low, high, bounded = self._bounds()
        squashed = low + (high - low) * (jnp.tanh(raw) + 1.0) / 2.0
        action = jnp.where(bounded, squashed, raw)
        return action.reshape(*raw.shape[:-1], *self.shape)

    def squashed_distribution(self, params, log_std) -> distrax.Transformed:
        """The action-space density of ``to_action(u)`` (all dimensions must be bounded)."""
        low, high, bounded = self._bounds()
        if not bounded.all():
            raise ValueError("squashed_distribution needs finite low and high in every dimension")
        return distrax.Transformed(diag_gaussian(params, log_std), _squash_bijector(low, high))


@dataclasses.dataclass(frozen=True)
class DictHead:
    """``Dict(spaces)``: independent components; log-prob and entropy are sums over keys."""

    heads: tuple[tuple[str, object], ...]  # (key, head) in the space's order

    @property
    def param_size(self) -> int:
        return sum(h.param_size for _, h in self.heads)

    @property
    def log_std_init(self) -> tuple[float, ...]:
        return sum((h.log_std_init for _, h in self.heads), ())

    def _split(self, x, sizes):
        offsets = np.cumsum([0, *sizes])
        return [x[..., a:b] for a, b in zip(offsets[:-1], offsets[1:])]

    def distribution(self, params, log_std=None, mask=None) -> distrax.Joint:
        """``params`` [..., param_size]; ``mask`` a dict of per-key masks or None."""
        mask = {} if mask is None else mask
        p_parts = self._split(params, [h.param_size for _, h in self.heads])
        sizes = [len(h.log_std_init) for _, h in self.heads]
        s_parts = self._split(log_std, sizes) if log_std is not None else [None] * len(sizes)
        return distrax.Joint(
            {
                key: head.distribution(p, s, mask.get(key))
                for (key, head), p, s in zip(self.heads, p_parts, s_parts)
            }
        )

    def to_action(self, raw: Mapping) -> dict:
        return {key: head.to_action(raw[key]) for key, head in self.heads}


def make_distribution_head(action_space, init_log_std: float = 0.0):
    """The head for ``action_space`` (gymnax or ``jaxdt.spaces``), recognised by its attributes.

    ``spaces`` (a mapping) -> ``DictHead``; ``nvec`` -> MultiDiscrete; ``n`` -> Discrete;
    ``low``/``high``/``shape`` -> Box. Box bounds must be concrete (not traced) values.
    """
    if isinstance(getattr(action_space, "spaces", None), Mapping):
        return DictHead(
            tuple(
                (key, make_distribution_head(sub, init_log_std))
                for key, sub in action_space.spaces.items()
            )
        )
    if hasattr(action_space, "nvec"):
        nvec = np.asarray(action_space.nvec, dtype=np.int64)
        return CategoricalHead(tuple(int(n) for n in nvec.reshape(-1)), tuple(nvec.shape))
    if hasattr(action_space, "n"):
        return CategoricalHead((int(action_space.n),), ())
    if all(hasattr(action_space, a) for a in ("low", "high", "shape")):
        shape = tuple(int(s) for s in action_space.shape)
        size = math.prod(shape)
        low = np.broadcast_to(np.asarray(action_space.low, np.float64), shape).reshape(size)
        high = np.broadcast_to(np.asarray(action_space.high, np.float64), shape).reshape(size)
        return SquashedGaussianHead(
            tuple(float(v) for v in low), tuple(float(v) for v in high), shape, init_log_std
        )
    raise TypeError(f"make_distribution_head: unsupported action space {action_space!r}")
