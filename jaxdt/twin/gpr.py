"""Gaussian-process regression of the digital twin: Section V-A, eqs. (23)-(26).

A channel map (or any smooth network state) is modelled as f ~ GP(0, k) with the
squared-exponential kernel (23) on standardised targets; alpha, l and the noise
sigma^2 maximise the log marginal likelihood (24); the twin then queries the
posterior mean (25) and variance (26) from one cached Cholesky factor.

Shapes: C is the capacity of the fixed-size sample buffer, n <= C its valid slots,
d the input dimension, K the number of outputs sharing the inputs, M the queries.

Empty buffer slots are masked exactly: tinygp has no mask, so the kernel is
multiplied by the validity of both points, padded slots get unit diagonal and zero
targets, and each padded slot's -0.5*log(2*pi) is added back. A padded fit then
equals the unpadded fit, and every fill level shares one compilation.

Precision: `fit` and `log_marginal_likelihood` always compute in float64 (inside
`jax.enable_x64`, never switched on globally). `predict` computes in the model's
dtype; cast with `astype(model, jnp.float32)` to query from float32 code.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import optax.tree_utils as otu
import tinygp
from flax import struct
from jax.scipy import linalg

# Box on (alpha^2, l, sigma^2) for targets of unit variance and inputs of unit spread.
# The noise floor keeps K's smallest eigenvalue >= 1e-4, so duplicated or clustered
# inputs still factorise (cond(K) <= C * 1e3 / 1e-4, fine in float64).
LOWER = (1e-3, 1e-3, 1e-4)
UPPER = (1e3, 1e2, 1e1)
_LOG_LO = np.log(LOWER)
_LOG_HI = np.log(UPPER)
_LOG_2PI = math.log(2.0 * math.pi)
# Length scales tried at a cold start, in scaled inputs (unit spread per dimension):
# the SE likelihood can have a short-l/low-noise and a long-l/high-noise optimum.
_LENGTH_GRID = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0)


@struct.dataclass
class GPParams:
    """Hyperparameters, in standardised units (targets of unit variance, scaled inputs).

    amplitude: [] alpha of (23); length_scale: [] l of (23); noise: [] sigma^2 of (24).
    """

    amplitude: jax.Array
    length_scale: jax.Array
    noise: jax.Array


@struct.dataclass
class GPModel:
    """A GP conditioned on a buffer: everything (25)-(26) need, as a pytree.

    params: fitted GPParams; x: [C, d] scaled inputs (zero on padded slots);
    mask: [C] bool validity; chol: [C, C] lower Cholesky factor of
    k(X, X) + sigma^2 I (unit diagonal on padded slots); alpha: [C, K] the factor's
    solve (k(X, X) + sigma^2 I)^{-1} Y of the standardised targets;
    x_offset: [d], x_scale: [] (inputs are (X - x_offset) / x_scale, one scale so
    the kernel stays isotropic); y_mean, y_std: [K]; single_output: Y was [N].
    """

    params: GPParams
    x: jax.Array
    mask: jax.Array
    chol: jax.Array
    alpha: jax.Array
    x_offset: jax.Array
    x_scale: jax.Array
    y_mean: jax.Array
    y_std: jax.Array
    single_output: bool = struct.field(pytree_node=False, default=False)


class _Masked(tinygp.kernels.Kernel):
    """k((x, m), (x', m')) = m m' k(x, x'): a padded slot (m = 0) decouples from all."""

    kernel: tinygp.kernels.Kernel

    def evaluate(self, X1, X2):
        (x1, m1), (x2, m2) = X1, X2
        return m1 * m2 * self.kernel.evaluate(x1, x2)


def _kernel(params: GPParams) -> tinygp.kernels.Kernel:
    """Eq. (23): k(x, x') = alpha^2 exp(-|x - x'|^2 / (2 l^2))."""
    return _Masked(params.amplitude**2 * tinygp.kernels.ExpSquared(scale=params.length_scale))


def _gp(params: GPParams, x: jax.Array, m: jax.Array) -> tinygp.GaussianProcess:
    """Prior over C slots ([C, d] inputs, [C] float mask); factorises k(X, X) + sigma^2 I."""
    diag = jnp.where(m > 0, params.noise, 1.0)
    return tinygp.GaussianProcess(_kernel(params), (x, m), diag=diag)


def _lml(params: GPParams, x: jax.Array, ys: jax.Array, m: jax.Array) -> jax.Array:
    """Eq. (24) summed over the K columns of ys [C, K] (zero on padded slots), valid slots only."""
    gp = _gp(params, x, m)  # one Cholesky, shared by the K outputs
    log_p = jax.vmap(gp.log_probability, in_axes=1)(ys)
    n_pad = m.shape[0] - jnp.sum(m)
    return jnp.sum(log_p) + ys.shape[1] * 0.5 * n_pad * _LOG_2PI


def _params(log_p: jax.Array) -> GPParams:
    """[3] (log alpha^2, log l, log sigma^2) -> GPParams."""
    return GPParams(jnp.exp(0.5 * log_p[0]), jnp.exp(log_p[1]), jnp.exp(log_p[2]))


def _log_params(params: GPParams) -> jax.Array:
    return jnp.stack(
        [2 * jnp.log(params.amplitude), jnp.log(params.length_scale), jnp.log(params.noise)]
    )


def _bounded(u: jax.Array) -> jax.Array:
    """Unconstrained [3] -> log-parameters inside [log LOWER, log UPPER]."""
    return _LOG_LO + (_LOG_HI - _LOG_LO) * jax.nn.sigmoid(u)


def _unbounded(log_p: jax.Array) -> jax.Array:
    frac = (log_p - _LOG_LO) / (_LOG_HI - _LOG_LO)
    return jax.scipy.special.logit(jnp.clip(frac, 1e-6, 1 - 1e-6))


# Autodiff through tinygp's Cholesky costs about twice the closed form below (the
# Cholesky VJP needs several [C, C] triangular solves), and the fit's time is almost
# all gradient evaluations, so the gradient comes from the forward pass's factor:
# d(24)/d theta = 0.5 tr((a a^T - K^{-1}) dK/d theta), a = K^{-1} y.
@jax.custom_vjp
def _neg_lml(log_p: jax.Array, data: tuple) -> jax.Array:
    """-(24) at log-parameters [3]; data = (x [C, d], ys [C, K], m [C], r2 [C, C]).

    Differentiable in log_p only: data gets a zero cotangent.
    """
    x, ys, m, _ = data
    return -_lml(_params(log_p), x, ys, m)


def _neg_lml_fwd(log_p, data):
    x, ys, m, _ = data
    params = _params(log_p)
    gp = _gp(params, x, m)
    n_pad = m.shape[0] - jnp.sum(m)
    value = jnp.sum(jax.vmap(gp.log_probability, in_axes=1)(ys))
    value += ys.shape[1] * 0.5 * n_pad * _LOG_2PI
    a = gp.solver.solve_triangular(gp.solver.solve_triangular(ys), transpose=True)
    k_signal = gp.solver.covariance() - jnp.diag(gp.noise.diagonal())
    return -value, (params, gp.solver.scale_tril, a, k_signal, data)


def _neg_lml_bwd(res, g):
    params, chol, a, k_signal, data = res
    _, ys, m, r2 = data
    k_inv = linalg.cho_solve((chol, True), jnp.eye(chol.shape[0], dtype=chol.dtype))
    q = a @ a.T - ys.shape[1] * k_inv  # sum over the K outputs
    # dK/dlog(alpha^2) = K_f, dK/dlog(l) = K_f * r^2 / l^2, dK/dlog(sigma^2) = sigma^2 I_valid.
    grad = 0.5 * jnp.stack(
        [
            jnp.sum(q * k_signal),
            jnp.sum(q * k_signal * r2) / params.length_scale**2,
            params.noise * jnp.sum(jnp.diag(q) * m),
        ]
    )
    return -g * grad, jax.tree.map(jnp.zeros_like, data)


_neg_lml.defvjp(_neg_lml_fwd, _neg_lml_bwd)


def _sq_dist(x1: jax.Array, x2: jax.Array) -> jax.Array:
    """[A, d], [B, d] -> [A, B] squared Euclidean distances."""
    return jnp.sum(jnp.square(x1[:, None, :] - x2[None, :, :]), axis=-1)


def _units(X: jax.Array, Y: jax.Array, m: jax.Array):
    """Input offset [d] / scale [] and target mean / std [K] over the valid rows
    (padded rows of X [C, d], Y [C, K] must be finite: `_zero_padded`)."""
    n = jnp.maximum(jnp.sum(m), 1.0)
    x_offset = (m @ X) / n
    x_var = m @ jnp.square(X - x_offset) / n
    x_scale = jnp.sqrt(jnp.mean(x_var))
    y_mean = (m @ Y) / n
    y_std = jnp.sqrt(m @ jnp.square(Y - y_mean) / n)  # ddof=0, as scikit-learn's normalize_y
    # Degenerate buffers (empty, one point, all inputs or targets equal) keep unit scales.
    x_scale = jnp.where(x_scale > 0, x_scale, 1.0)
    y_std = jnp.where(y_std > 0, y_std, 1.0)
    return x_offset, x_scale, y_mean, y_std


def _zero_padded(X, Y, mask):
    """Zero the padded rows, so whatever an empty slot holds (even NaN) cannot leak."""
    return jnp.where(mask[:, None], X, 0.0), jnp.where(mask[:, None], Y, 0.0)


def _standardise(X, Y, m, units):
    x_offset, x_scale, y_mean, y_std = units
    valid = m[:, None] > 0
    x = jnp.where(valid, (X - x_offset) / x_scale, 0.0)
    ys = jnp.where(valid, (Y - y_mean) / y_std, 0.0)
    return x, ys


def _cold_start(x: jax.Array, ys: jax.Array, m: jax.Array, r2: jax.Array) -> jax.Array:
    """Data-driven log-parameters [3]: noise from nearest-neighbour differences, length
    scale the likeliest of `_LENGTH_GRID`. x [S, d], ys [S, K], m [S], r2 [S, S]."""
    pair = (m[:, None] * m[None, :] > 0) & ~jnp.eye(m.shape[0], dtype=bool)
    nearest = jnp.argmin(jnp.where(pair, r2, jnp.inf), axis=1)
    half_sq_diff = 0.5 * jnp.mean(jnp.square(ys - ys[nearest]), axis=1)  # [S]
    noise = jnp.nanmedian(jnp.where(m > 0, half_sq_diff, jnp.nan))
    noise = jnp.clip(jnp.nan_to_num(noise, nan=0.1), LOWER[2], 0.5)
    amp2 = jnp.maximum(1.0 - noise, 0.1)

    def candidate(ell):
        return jnp.log(jnp.stack([amp2, ell, noise]))

    grid = jnp.asarray(_LENGTH_GRID, dtype=x.dtype)
    # lax.map: one [S, S] factor in memory at a time.
    lml = jax.lax.map(lambda ell: _lml(_params(candidate(ell)), x, ys, m), grid)
    best = jnp.argmax(jnp.where(jnp.isfinite(lml), lml, -jnp.inf))
    return jnp.clip(candidate(grid[best]), _LOG_LO, _LOG_HI)


def _maximise(log_p0: jax.Array, data: tuple, num_steps: int, tol: float) -> jax.Array:
    """L-BFGS (optax) on -(24) per valid target, over bounded log-parameters [3]."""
    _, ys, m, _ = data
    count = jnp.maximum(jnp.sum(m), 1.0) * ys.shape[1]

    def objective(u):
        return _neg_lml(_bounded(u), data) / count

    # Armijo backtracking rather than optax's default zoom line search: on these smooth
    # 3-parameter objectives it reaches the same optimum in as many evaluations, and
    # halves the compile time of `fit`.
    linesearch = optax.scale_by_backtracking_linesearch(max_backtracking_steps=20, store_grad=True)
    opt = optax.lbfgs(linesearch=linesearch)
    value_and_grad = optax.value_and_grad_from_state(objective)

    def step(carry):
        u, state = carry
        value, grad = value_and_grad(u, state=state)
        updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=objective)
        return optax.apply_updates(u, updates), state

    def keep_going(carry):
        _, state = carry
        k = otu.tree_get(state, "count")
        grad = otu.tree_get(state, "grad")
        return (k == 0) | ((k < num_steps) & (otu.tree_norm(grad) >= tol))

    u0 = _unbounded(log_p0)
    u, _ = jax.lax.while_loop(keep_going, step, (u0, opt.init(u0)))
    # A non-finite step (e.g. an empty buffer, where (24) is flat) keeps the start.
    return jnp.where(jnp.all(jnp.isfinite(u)), _bounded(u), log_p0)


def _condition(params: GPParams, x, ys, m, profile: bool):
    """Factor k(X, X) + sigma^2 I once on all C slots -> (params, chol [C, C], alpha [C, K]).

    profile: also maximise (24) over a common factor c of (alpha^2, sigma^2) on all
    valid points, in closed form c = y^T K^{-1} y / (n K): it rescales the factor
    without a second Cholesky and recovers most of what the fit subset loses.
    """
    gp = _gp(params, x, m)
    chol = gp.solver.scale_tril
    alpha = gp.solver.solve_triangular(gp.solver.solve_triangular(ys), transpose=True)
    if not profile:
        return params, chol, alpha
    n = jnp.sum(m) * ys.shape[1]
    c = jnp.sum(ys * alpha) / jnp.maximum(n, 1.0)
    c = jnp.where((n > 0) & (c > 0), c, 1.0)
    a2, s2 = params.amplitude**2, params.noise
    lo = jnp.maximum(LOWER[0] / a2, LOWER[2] / s2)
    c = jnp.clip(c, lo, jnp.minimum(UPPER[0] / a2, UPPER[2] / s2))
    # Padded slots keep their unit diagonal: scale only the valid rows of the factor.
    row = jnp.where(m > 0, jnp.sqrt(c), 1.0)
    params = GPParams(params.amplitude * jnp.sqrt(c), params.length_scale, s2 * c)
    return params, chol * row[:, None], alpha / jnp.where(m > 0, c, 1.0)[:, None]


def subset_indices(mask: jax.Array, key: jax.Array, size: int) -> jax.Array:
    """[size] slot indices of the hyperparameter subset: valid slots first, in random order.

    The j-th valid slot (its rank among valid slots, not its slot index) draws the uniform
    ``fold_in(key, j)``, so the subset depends on the valid points and their order alone: a
    buffer with empty slots between its points picks the same points as the same data
    unpadded, at every fill. Padded slots score 2 and sort after every valid one.
    """
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    draw = jax.vmap(lambda r: jax.random.uniform(jax.random.fold_in(key, r)))(rank)
    score = jnp.where(mask, draw, 2.0)
    return jnp.argsort(score)[:size]


def _fit(X, Y, mask, key, init, num_steps: int, fit_subset: int, tol: float) -> GPModel:
    """Jitted body of `fit`: X [C, d], Y [C, K], mask [C] bool, key; init is None,
    (GPParams, None, None), or (GPParams, x_scale [], y_std [K]) of a previous model."""
    X, Y = _zero_padded(X, Y, mask)
    m = mask.astype(X.dtype)
    units = _units(X, Y, m)
    x, ys = _standardise(X, Y, m, units)

    # Hyperparameters from a random subset of valid slots; conditioning uses all of them.
    # Padded slots sort last, so a buffer with n <= fit_subset is fitted on all n points.
    xf, yf, mf = x, ys, m
    if fit_subset < X.shape[0]:
        idx = subset_indices(mask, key, fit_subset)
        xf, yf, mf = x[idx], ys[idx], m[idx]
    r2 = _sq_dist(xf, xf)

    if init is None:
        log_p = _cold_start(xf, yf, mf, r2)
    else:
        prev, prev_x_scale, prev_y_std = init
        log_p = _log_params(prev)
        if prev_x_scale is not None:
            # Warm start from a model: keep its alpha^2, l, sigma^2 in the original units.
            log_var_ratio = jnp.log(jnp.mean(jnp.square(prev_y_std / units[3])))
            log_p = log_p + jnp.stack(
                [log_var_ratio, jnp.log(prev_x_scale / units[1]), log_var_ratio]
            )
        log_p = jnp.clip(log_p, _LOG_LO, _LOG_HI)
    if num_steps > 0:
        log_p = _maximise(log_p, (xf, yf, mf, r2), num_steps, tol)
    params, chol, alpha = _condition(_params(log_p), x, ys, m, profile=num_steps > 0)
    return GPModel(
        params=params,
        x=x,
        mask=mask,
        chol=chol,
        alpha=alpha,
        x_offset=units[0],
        x_scale=units[1],
        y_mean=units[2],
        y_std=units[3],
    )


_fit_jit = jax.jit(_fit, static_argnames=("num_steps", "fit_subset", "tol"))


def fit_arrays(
    X, Y, mask, key, init=None, *, num_steps: int = 50, fit_subset: int = 512, tol: float = 1e-6
) -> GPModel:
    """`fit` for traced code: X [C, d], Y [C, K] float64, mask [C] bool, key; init None or
    (GPParams, x_scale [], y_std [K]) of a previous model. Call it inside ``jax.enable_x64``
    (under jit and vmap: DT-SLAM fits every seed's twin in one program). Always multi-output."""
    return _fit(X, Y, mask, key, init, num_steps, fit_subset, tol)


def _as_arrays(X, Y, mask):
    """Host inputs -> float64 X [N, d], Y [N, K], bool mask [N]; and whether Y was [N]."""
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    single = Y.ndim == 1
    Y = Y[:, None] if single else Y
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ValueError(f"expected X [N, d] and Y [N] or [N, K], got {X.shape} and {Y.shape}")
    mask = np.ones(X.shape[0], bool) if mask is None else np.asarray(mask, dtype=bool)
    if mask.shape != (X.shape[0],):
        raise ValueError(f"mask must be [N] = [{X.shape[0]}], got {mask.shape}")
    return jnp.asarray(X), jnp.asarray(Y), jnp.asarray(mask), single


def fit(
    X,
    Y,
    mask=None,
    *,
    num_steps: int = 50,
    init: GPParams | GPModel | None = None,
    fit_subset: int = 512,
    key: jax.Array | None = None,
    tol: float = 1e-6,
) -> GPModel:
    """Fit (24) and condition the GP on a buffer, in float64.

    X: [N, d] inputs; Y: [N] or [N, K] targets sharing X; mask: [N] bool, True for
    valid slots (None: all valid). N is the buffer capacity: any fill level reuses
    one compilation per (N, d, K, options).
    num_steps: most L-BFGS iterations (stops early once |grad| < tol); 0 keeps init.
    init: GPParams in standardised units used as given, or a previous GPModel (or its
    ``warm_start``) whose hyperparameters are carried over in original units (warm
    start); None picks them from the data.
    fit_subset: hyperparameters are fitted on at most this many random valid points
    (O(S^3) per iteration); the model is then conditioned on all valid points.
    key: PRNG key for that subset (default PRNGKey(0)).
    Returns a float64 GPModel.
    """
    with jax.enable_x64(True):
        X, Y, mask, single = _as_arrays(X, Y, mask)
        if isinstance(init, GPModel):
            init = (init.params, init.x_scale, init.y_std)
        elif isinstance(init, tuple):
            pass  # (GPParams, x_scale, y_std) of a previous model: warm_start(model), checkpointable
        elif init is not None:
            init = (init, None, None)  # standardised units of this fit: used as given
        init = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), init)
        key = jax.random.PRNGKey(0) if key is None else key
        model = _fit_jit(X, Y, mask, key, init, num_steps=num_steps, fit_subset=fit_subset, tol=tol)
    return model.replace(single_output=single)


def warm_start(model: GPModel) -> tuple:
    """What ``fit(..., init=)`` carries over from a previous model: (params, x_scale, y_std),
    float64 host arrays -- small enough to checkpoint instead of the whole model."""
    return jax.tree.map(
        lambda a: np.asarray(a, np.float64), (model.params, model.x_scale, model.y_std)
    )


def _lml_public(params, X, Y, mask, units):
    X, Y = _zero_padded(X, Y, mask)
    m = mask.astype(X.dtype)
    units = _units(X, Y, m) if units is None else units
    x, ys = _standardise(X, Y, m, units)
    return _lml(params, x, ys, m)


_lml_jit = jax.jit(_lml_public)


def log_marginal_likelihood(model_or_params: GPModel | GPParams, X, Y, mask=None) -> float:
    """Eq. (24), summed over outputs, of the valid rows of X [N, d], Y [N] or [N, K].

    Evaluated on standardised data (as scikit-learn's normalize_y=True): with a
    GPModel, in the model's input and target units; with GPParams, in units
    computed from this data exactly as `fit` does. Host-side; computed in float64.
    """
    with jax.enable_x64(True):
        X, Y, mask, _ = _as_arrays(X, Y, mask)
        if isinstance(model_or_params, GPModel):
            model = model_or_params
            params, units = model.params, (model.x_offset, model.x_scale, model.y_mean, model.y_std)
        else:
            params, units = model_or_params, None
        params, units = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), (params, units))
        return float(_lml_jit(params, X, Y, mask, units))


def _predict(model: GPModel, Xq: jax.Array):
    dtype = model.chol.dtype
    xq = (jnp.asarray(Xq, dtype) - model.x_offset) / model.x_scale
    k_qx = _kernel(model.params)(
        (xq, jnp.ones(xq.shape[0], dtype)), (model.x, model.mask.astype(dtype))
    )
    mean = k_qx @ model.alpha  # (25): k(x, X) (k(X, X) + sigma^2 I)^{-1} Y
    v = linalg.solve_triangular(model.chol, k_qx.T, lower=True)  # [C, M]
    # (26): k(x, x) - k(x, X)(k(X, X) + sigma^2 I)^{-1} k(X, x); clipped, as rounding
    # can take it a hair below zero next to the data.
    var = jnp.maximum(model.params.amplitude**2 - jnp.sum(jnp.square(v), axis=0), 0.0)
    mean = model.y_mean + mean * model.y_std
    if model.single_output:
        return mean[:, 0], var * model.y_std[0] ** 2
    return mean, var


_predict_jit = jax.jit(_predict)


def predict(model: GPModel, Xq) -> tuple[jax.Array, jax.Array]:
    """Posterior mean (25) and latent variance (26) at queries Xq [M, d].

    mean: [M] if the model was fitted on Y [N], else [M, K], in Y's units.
    var: [M]. With one output, the variance of f in Y's units squared. With K > 1,
    the variance in standardised units, common to all outputs (they share the
    factor and hyperparameters); `variance_per_output` turns it into [M, K].
    Runs in the model's dtype; called eagerly on a float64 model it enables x64.
    Jittable and vmappable over stacked models.
    """
    eager = not isinstance(model.chol, jax.core.Tracer)
    if eager and model.chol.dtype == jnp.float64:
        with jax.enable_x64(True):
            return _predict_jit(model, jnp.asarray(Xq, jnp.float64))
    return _predict_jit(model, Xq)


def variance_per_output(model: GPModel, var: jax.Array) -> jax.Array:
    """predict's var [M] -> [M, K] variance of each output's f in its own units squared."""
    common = var / model.y_std[0] ** 2 if model.single_output else var
    return common[:, None] * jnp.square(model.y_std)


def astype(model: GPModel, dtype) -> GPModel:
    """The model with its floating arrays cast to dtype (e.g. float32 for the rollouts)."""
    return jax.tree.map(
        lambda a: (
            jnp.asarray(a, dtype) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a
        ),
        model,
    )
