"""Action distributions: equal to their distrax components, masks respected, Box squash correct."""

import distrax
import gymnax.environments.spaces as gspaces
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxdt import spaces
from jaxdt.rl.distributions import (
    MASKED_LOGIT,
    MAX_UNROLLED_CATEGORIES,
    CategoricalHead,
    DictHead,
    SmallCategorical,
    SquashedGaussianHead,
    categorical,
    make_distribution_head,
)

KEY = jax.random.PRNGKey(0)


def test_heads_are_chosen_by_duck_typing_for_both_space_families():
    assert make_distribution_head(gspaces.Discrete(3)) == CategoricalHead((3,), ())
    assert make_distribution_head(spaces.Discrete(3)) == CategoricalHead((3,), ())
    assert make_distribution_head(spaces.MultiDiscrete([2, 4])) == CategoricalHead((2, 4), (2,))
    box = make_distribution_head(gspaces.Box(-2.0, 2.0, (1,)))
    assert isinstance(box, SquashedGaussianHead) and box.low == (-2.0,) and box.param_size == 1
    hybrid = make_distribution_head(
        spaces.Dict({"move": spaces.Box(-1.0, 1.0, (3, 2)), "hop": spaces.MultiDiscrete([3] * 3)})
    )
    assert isinstance(hybrid, DictHead)
    assert hybrid.param_size == 6 + 9 and hybrid.log_std_init == (0.0,) * 6
    with pytest.raises(TypeError, match="unsupported"):
        make_distribution_head(object())


def test_discrete_matches_distrax_categorical():
    head = make_distribution_head(spaces.Discrete(4))
    logits = jax.random.normal(KEY, (5, 4))
    dist, ref = head.distribution(logits), distrax.Categorical(logits=logits)
    actions = jnp.array([0, 1, 2, 3, 1])
    np.testing.assert_allclose(dist.log_prob(actions), ref.log_prob(actions), rtol=1e-6)
    np.testing.assert_allclose(dist.entropy(), ref.entropy(), rtol=1e-6)


def test_multidiscrete_is_a_sum_of_categoricals_and_never_samples_padding():
    nvec = (2, 5, 3)
    head = make_distribution_head(spaces.MultiDiscrete(nvec))
    params = jax.random.normal(KEY, (7, head.param_size))

    @jax.jit
    def evaluate(params):
        dist = head.distribution(params)
        sample = dist.sample(seed=KEY, sample_shape=(200,))  # [200, 7, 3]
        logits = params.reshape(7, 3, 5)
        parts = [distrax.Categorical(logits=logits[:, i, :n]) for i, n in enumerate(nvec)]
        expected = sum(c.log_prob(sample[0, :, i]) for i, c in enumerate(parts))
        entropy = sum(c.entropy() for c in parts)
        return sample, dist.log_prob(sample[0]), expected, dist.entropy(), entropy

    sample, log_prob, expected_log_prob, entropy, expected_entropy = evaluate(params)
    assert sample.shape == (200, 7, 3)
    assert bool(jnp.all(sample < jnp.array(nvec)))
    np.testing.assert_allclose(log_prob, expected_log_prob, rtol=1e-5)
    np.testing.assert_allclose(entropy, expected_entropy, rtol=1e-5)


def test_masked_categorical_never_samples_masked_actions_and_renormalises():
    head = make_distribution_head(gspaces.Discrete(5))
    logits = jnp.array([2.0, 0.5, 3.0, -1.0, 0.0])
    mask = jnp.array([True, False, True, False, True])
    dist = head.distribution(logits, mask=mask)
    samples = dist.sample(seed=KEY, sample_shape=(5000,))
    assert set(np.unique(samples).tolist()) <= {0, 2, 4}
    allowed = distrax.Categorical(logits=logits[jnp.array([0, 2, 4])])
    np.testing.assert_allclose(
        dist.log_prob(jnp.array([0, 2, 4])), allowed.log_prob(jnp.arange(3)), rtol=1e-6
    )
    np.testing.assert_allclose(dist.entropy(), allowed.entropy(), rtol=1e-6)
    # Gradients through a masked log-prob stay finite (the masked logit is finite, not -inf).
    grad = jax.grad(lambda lg: head.distribution(lg, mask=mask).log_prob(2))(logits)
    assert bool(jnp.all(jnp.isfinite(grad))) and float(grad[1]) == 0.0


@settings(max_examples=25, deadline=None)
@given(
    logits=st.lists(st.floats(-5, 5), min_size=6, max_size=6),
    mask=st.lists(st.booleans(), min_size=6, max_size=6).filter(any),
)
def test_masked_probabilities_are_the_renormalised_allowed_softmax(logits, mask):
    logits, mask = np.asarray(logits, np.float32), np.asarray(mask)
    dist = make_distribution_head(spaces.Discrete(6)).distribution(jnp.asarray(logits), mask=mask)
    expected = np.where(mask, np.exp(logits - logits.max()), 0.0)
    np.testing.assert_allclose(dist.probs, expected / expected.sum(), atol=1e-6)


def test_multidiscrete_mask_per_entry():
    head = make_distribution_head(spaces.MultiDiscrete([3, 3]))
    mask = jnp.array([[False, True, False], [True, True, False]])  # entry 0 forced to 1
    dist = head.distribution(jnp.zeros(head.param_size), mask=mask)
    samples = dist.sample(seed=KEY, sample_shape=(500,))
    assert bool(jnp.all(samples[:, 0] == 1)) and bool(jnp.all(samples[:, 1] < 2))
    np.testing.assert_allclose(dist.entropy(), np.log(2.0), rtol=1e-6)


def test_box_actions_stay_inside_bounds_even_when_saturated():
    head = make_distribution_head(spaces.Box(np.array([-2.0, 0.0]), np.array([1.0, 5.0]), (2,)))
    for mean in (0.0, 30.0, -30.0):
        dist = head.distribution(jnp.full((1000, 2), mean), jnp.array([1.0, 1.0]))
        action = head.to_action(dist.sample(seed=KEY))
        assert bool(jnp.all(action >= jnp.array([-2.0, 0.0])))
        assert bool(jnp.all(action <= jnp.array([1.0, 5.0])))
    # The centre of the raw Gaussian maps to the centre of the box.
    np.testing.assert_allclose(head.to_action(jnp.zeros(2)), [-0.5, 2.5], atol=1e-6)


def test_box_learner_distribution_is_the_raw_gaussian():
    head = make_distribution_head(spaces.Box(-1.0, 1.0, (3, 2)))
    mean, log_std = jax.random.normal(KEY, (4, 6)), jnp.linspace(-1.0, 0.5, 6)
    dist = head.distribution(mean, log_std)
    ref = distrax.MultivariateNormalDiag(mean, jnp.exp(log_std) * jnp.ones((4, 6)))
    u = dist.sample(seed=KEY)
    np.testing.assert_allclose(dist.log_prob(u), ref.log_prob(u), rtol=1e-5)
    np.testing.assert_allclose(dist.entropy(), ref.entropy(), rtol=1e-5)
    assert head.to_action(u).shape == (4, 3, 2)


def test_squashed_log_prob_is_the_change_of_variables_and_integrates_to_one():
    low, high = -2.0, 3.0
    head = make_distribution_head(gspaces.Box(low, high, (1,)))
    mean, log_std = jnp.array([0.7]), jnp.array([-0.3])
    squashed = head.squashed_distribution(mean, log_std)
    # Manual change of variables: a = mid + half * tanh(u), |da/du| = half * (1 - tanh(u)^2).
    u = jnp.linspace(-3.0, 3.0, 13)[:, None]
    a = head.to_action(u)
    gauss = jax.scipy.stats.norm.logpdf(u[:, 0], mean[0], jnp.exp(log_std[0]))
    manual = gauss - jnp.log((high - low) / 2.0 * (1.0 - jnp.tanh(u[:, 0]) ** 2))
    np.testing.assert_allclose(squashed.log_prob(a), manual, rtol=1e-4, atol=1e-4)
    # The density over [low, high] integrates to ~1 (midpoint rule on a fine grid).
    edges = np.linspace(low, high, 200_001)
    mids = jnp.asarray((edges[:-1] + edges[1:]) / 2.0)[:, None]
    total = float(jnp.sum(jnp.exp(squashed.log_prob(mids))) * (edges[1] - edges[0]))
    assert abs(total - 1.0) < 2e-3


def test_unbounded_box_dimensions_pass_through():
    head = make_distribution_head(
        spaces.Box(np.array([-1.0, -np.inf]), np.array([1.0, np.inf]), (2,))
    )
    np.testing.assert_allclose(head.to_action(jnp.array([50.0, 50.0])), [1.0, 50.0])
    with pytest.raises(ValueError, match="finite"):
        head.squashed_distribution(jnp.zeros(2), jnp.zeros(2))


def test_dict_joint_sums_components_and_routes_masks():
    space = spaces.Dict(
        {
            "mode": spaces.MultiDiscrete([2, 2]),
            "move": spaces.Box(-1.0, 1.0, (2,)),
            "hop": spaces.Discrete(3),
        }
    )
    head = make_distribution_head(space, init_log_std=-0.5)
    params = jax.random.normal(KEY, (8, head.param_size))
    masks = {"hop": jnp.array([True, False, True])}

    @jax.jit  # one compile instead of dozens of eager op dispatches
    def evaluate(params, masks):
        dist = head.distribution(params, jnp.asarray(head.log_std_init), masks)
        raw, log_prob = dist.sample_and_log_prob(seed=KEY)
        parts = {
            "mode": distrax.Independent(
                distrax.Categorical(logits=params[:, :4].reshape(8, 2, 2)), 1
            ),
            "move": distrax.MultivariateNormalDiag(
                params[:, 4:6], jnp.exp(-0.5) * jnp.ones((8, 2))
            ),
            "hop": distrax.Categorical(logits=jnp.where(masks["hop"], params[:, 6:9], -1e9)),
        }
        expected_log_prob = sum(parts[k].log_prob(raw[k]) for k in parts)
        expected_entropy = sum(parts[k].entropy() for k in parts)
        return raw, log_prob, dist.entropy(), expected_log_prob, expected_entropy

    raw, log_prob, entropy, expected_log_prob, expected_entropy = evaluate(params, masks)
    assert set(raw) == {"mode", "move", "hop"} and raw["move"].shape == (8, 2)
    assert not bool(jnp.any(raw["hop"] == 1))
    np.testing.assert_allclose(log_prob, expected_log_prob, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(entropy, expected_entropy, rtol=1e-5, atol=1e-5)
    action = jax.tree.map(lambda x: x[0], head.to_action(raw))
    assert bool(space.contains(action))


@pytest.mark.parametrize("n", [2, 4, 8])
def test_small_categorical_equals_distrax_categorical_in_every_method(n):
    """The unrolled normalisation (SmallCategorical) against distrax's own, masks included."""
    logits = 3.0 * jax.random.normal(KEY, (64, n))
    mask = jax.random.bernoulli(jax.random.PRNGKey(1), 0.7, (64, n)).at[:, 0].set(True)
    dist = categorical(logits, mask)
    assert isinstance(dist, SmallCategorical)
    ref = distrax.Categorical(logits=jnp.where(mask, logits, MASKED_LOGIT))
    values = jax.random.randint(jax.random.PRNGKey(2), (64,), 0, n)
    np.testing.assert_allclose(dist.logits, ref.logits, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(dist.probs, ref.probs, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(dist.log_prob(values), ref.log_prob(values), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(dist.entropy(), ref.entropy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(dist.mode(), ref.mode())
    np.testing.assert_array_equal(
        dist.sample(seed=KEY, sample_shape=3), ref.sample(seed=KEY, sample_shape=3)
    )
    np.testing.assert_allclose(dist.kl_divergence(ref), 0.0, atol=1e-5)

    def objective(make, lg):
        d = make(jnp.where(mask, lg, MASKED_LOGIT))
        return jnp.sum(d.log_prob(values)) + jnp.sum(d.entropy())

    grad = jax.grad(objective, argnums=1)(SmallCategorical, logits)
    expected = jax.grad(objective, argnums=1)(lambda lg: distrax.Categorical(logits=lg), logits)
    assert bool(jnp.all(jnp.isfinite(grad)))
    np.testing.assert_allclose(grad, expected, rtol=1e-5, atol=1e-5)
    assert type(categorical(jnp.zeros((3, MAX_UNROLLED_CATEGORIES + 1)))) is distrax.Categorical
