"""Scenario configuration: typed, frozen, validated; the paper's Table I defaults.

``ScenarioConfig`` is plain Python (hashable, so the environment can be a static jit argument);
``ScenarioConfig.params()`` turns its numeric fields into ``EnvParams``, a pytree of arrays that
can be vmapped to sweep a batch of scenarios in one compile. Fields that fix array shapes
(``num_gus``, ``num_uavs``, candidate-set sizes, ...) or code paths (``follower``, ``observation``)
stay static on the config. Every default's source is listed in ``docs/MODEL.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import jax.numpy as jnp
from flax import struct

from jaxdt.validation import check, check_keys, in_range, interval, is_int, is_number

JAM_SCHEMES = ("mode_switching", "fixed_jamming", "no_jamming")
FOLLOWERS = ("best_response", "static", "patrol", "follow_nearest", "learned")
OBSERVATIONS = ("partial", "ideal", "served")
ASSOCIATIONS = ("per_gu", "schedule", "max_weight")  # the association: envs.actions [I-24], [I-26]

_INF = math.inf


@dataclass(frozen=True)
class ScenarioConfig:
    """One scenario. Units: metres, seconds, dBm/dB, Mbit. ``[T1]`` = paper Table I."""

    # --- sizes (static: they fix array shapes) -----------------------------------------
    num_gus: int = 30  # Q [T1 text: 30 GUs]
    num_uavs: int = 3  # Z [T1 text: 3 LE-UAVs]
    # --- geometry ------------------------------------------------------------------------
    area_size: float = 2000.0  # square side [T1 text: 2000 m x 2000 m]
    altitude: float = 100.0  # H, all UAVs [T1]
    bs_x: float = 0.0  # BS location l_0 (a corner of the area)
    bs_y: float = 0.0
    bs_height: float = 25.0  # BS antenna mast height
    # --- radio ---------------------------------------------------------------------------
    gu_power_dbm: float = 26.0  # p_q [T1]
    uav_power_dbm: float = 20.0  # p_z, U2U/U2B forwarding power
    jamming_power_dbm: float = 24.0  # p_j, swept 18-30 dBm in the paper's Fig. 9(b)
    noise_dbm: float = -90.0  # sigma^2 [T1]
    bandwidth_hz: float = 1e6  # B, one channel per receiving node
    ref_gain_db: float = -30.0  # omega_0, channel power gain at 1 m
    alpha_g2u: float = 2.2  # G2U path-loss exponent
    alpha_u2u: float = 2.0  # U2U (and U2B) LoS exponent
    rician_k_db: float = 10.0  # K, Rician factor of G2U links
    shadow_std_db: float = 6.0  # log-normal shadowing std on G2U links
    shadow_corr_m: float = 300.0  # shadowing correlation length (Gaussian kernel)
    # --- time slot -----------------------------------------------------------------------
    t_fly: float = 5.0  # t_f (s): at v_m = 20 m/s a UAV moves <= 100 m per slot
    t_collect: float = 1.0  # t_c (s)
    t_relay: float = 1.0  # t_r (s)
    episode_length: int = 100  # T slots, then truncation
    # --- mobility ------------------------------------------------------------------------
    v_max: float = 20.0  # v_m [T1]
    d_min: float = 5.0  # d_m [T1]
    # --- buffers and traffic ---------------------------------------------------------------
    uav_buffer_mbit: float = 40.0  # D_x
    initial_queue_mbit: float = 1.0  # W_q(0)
    packet_mbit: float = 0.2  # size of one Poisson arrival
    base_rate: float = 1.0  # packets/slot at every GU
    hotspot_rate: float = 4.0  # extra packets/slot at a hotspot centre
    hotspot_radius_m: float = 350.0  # Gaussian radius of a hotspot's intensity
    hotspot_period: float = 100.0  # slots for the intensity to drift A -> B -> A
    # --- reward ----------------------------------------------------------------------------
    lam: float = 1.0  # lambda in (15)
    mu1: float = 1.0  # collision penalty weight in (18)
    mu2: float = 1.0  # speeding penalty weight in (18)
    mu_e: float = 1.0  # EA-UAV's safety-penalty weight in (19)
    # --- jamming scheme (data: a mask of the same action space) ------------------------------
    jam_scheme: str = "mode_switching"
    fixed_jammer: int = 0  # the UAV that always jams under fixed_jamming
    # --- eavesdropper (follower) -------------------------------------------------------------
    follower: str = "best_response"
    ea_rings: int = 1  # best response: polar grid of reachable points, rings x angles + stay
    ea_angles: int = 16  # 1 + 16 = 17 candidates by default, in one pass
    ea_refine: bool = False  # second, finer polar grid around the first argmax (a second pass)
    patrol_radius_m: float = 600.0
    # --- world (hidden from the agent) ---------------------------------------------------------
    randomize_world: bool = False  # True: a new world (GUs, shadowing, hotspots) per episode
    world_seed: int = 0  # the fixed world used when randomize_world is False
    shadow_features: int = 16  # random Fourier features of the shadowing field
    num_hotspots: int = 2
    # --- observation -----------------------------------------------------------------------------
    # "ideal" adds true GU queues and arrival rates (Ideal PPO); "served" adds the slots since a
    # UAV last collected from each GU, which the UAVs know (the schedule it needs) [I-25]
    observation: str = "partial"
    rate_scale: float = 20.0  # Mbit/s used to normalise rates in the observation
    # --- action space ----------------------------------------------------------------------------
    # "per_gu": one choice per GU (idle or a UAV); "schedule": one choice per UAV (idle or a GU),
    # Sigma_q x_{q,z} <= 1, the literal reading of (3) [I-24]; "max_weight": no association
    # head, the env schedules each slot by max-weight from what the UAVs know [I-26]
    association: str = "per_gu"

    def __post_init__(self):
        for f in fields(self):
            _check_field("ScenarioConfig", f.name, getattr(self, f.name))
        check(
            "ScenarioConfig",
            "fixed_jammer",
            self.fixed_jammer,
            self.fixed_jammer < self.num_uavs,
            f"in the allowed range 0 .. num_uavs-1 = {self.num_uavs - 1}",
        )
        peak = self.base_rate + self.hotspot_rate * self.num_hotspots
        if peak > MAX_PEAK_RATE:
            raise ValueError(
                f"ScenarioConfig: base_rate + hotspot_rate * num_hotspots = {peak:g} packets/slot "
                f"is out of range: allowed <= {MAX_PEAK_RATE:g} (the arrivals' sampler needs "
                "exp(-rate) to stay a normal float32; raise packet_mbit instead)"
            )
        if not 0.0 <= self.bs_x <= self.area_size or not 0.0 <= self.bs_y <= self.area_size:
            raise ValueError(
                f"ScenarioConfig: bs_x, bs_y = ({self.bs_x}, {self.bs_y}) must lie in the area "
                f"[0, area_size={self.area_size}]"
            )

    def replace(self, **overrides: Any) -> ScenarioConfig:
        """A copy with ``overrides`` (ScenarioConfig fields); an unknown field is named with the
        closest valid one, a bad value with its allowed range (``ValueError``)."""
        check_keys("ScenarioConfig", overrides, _RULES, what="scenario field")
        return dataclasses.replace(self, **overrides)

    def params(self) -> EnvParams:
        """The numeric fields as a pytree of arrays (vmappable scenario data)."""
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return EnvParams(
            **{name: f32(getattr(self, name)) for name in _PARAM_FLOATS},
            max_steps_in_episode=jnp.asarray(self.episode_length, jnp.int32),
            jam_scheme=jnp.asarray(JAM_SCHEMES.index(self.jam_scheme), jnp.int32),
            fixed_jammer=jnp.asarray(self.fixed_jammer, jnp.int32),
            randomize_world=jnp.asarray(self.randomize_world),
            world_seed=jnp.asarray(self.world_seed, jnp.uint32),
            gu_mask=jnp.ones((self.num_gus,), jnp.float32),
            uav_mask=jnp.ones((self.num_uavs,), jnp.float32),
            follower_params=None,
        )


# a table: one row per line reads better than one item per line
_PARAM_FLOATS = (
    "area_size", "altitude", "bs_x", "bs_y", "bs_height",
    "gu_power_dbm", "uav_power_dbm", "jamming_power_dbm", "noise_dbm", "bandwidth_hz",
    "ref_gain_db", "alpha_g2u", "alpha_u2u", "rician_k_db", "shadow_std_db", "shadow_corr_m",
    "t_fly", "t_collect", "t_relay", "v_max", "d_min",
    "uav_buffer_mbit", "initial_queue_mbit", "packet_mbit", "base_rate", "hotspot_rate",
    "hotspot_radius_m", "hotspot_period", "lam", "mu1", "mu2", "mu_e", "patrol_radius_m",
    "rate_scale",
)  # fmt: skip


@struct.dataclass
class EnvParams:
    """Scenario data (float32/int32 scalars; a leading batch axis sweeps scenarios)."""

    area_size: jnp.ndarray
    altitude: jnp.ndarray
    bs_x: jnp.ndarray
    bs_y: jnp.ndarray
    bs_height: jnp.ndarray
    gu_power_dbm: jnp.ndarray
    uav_power_dbm: jnp.ndarray
    jamming_power_dbm: jnp.ndarray
    noise_dbm: jnp.ndarray
    bandwidth_hz: jnp.ndarray
    ref_gain_db: jnp.ndarray
    alpha_g2u: jnp.ndarray
    alpha_u2u: jnp.ndarray
    rician_k_db: jnp.ndarray
    shadow_std_db: jnp.ndarray
    shadow_corr_m: jnp.ndarray
    t_fly: jnp.ndarray
    t_collect: jnp.ndarray
    t_relay: jnp.ndarray
    v_max: jnp.ndarray
    d_min: jnp.ndarray
    uav_buffer_mbit: jnp.ndarray
    initial_queue_mbit: jnp.ndarray
    packet_mbit: jnp.ndarray
    base_rate: jnp.ndarray
    hotspot_rate: jnp.ndarray
    hotspot_radius_m: jnp.ndarray
    hotspot_period: jnp.ndarray
    lam: jnp.ndarray
    mu1: jnp.ndarray
    mu2: jnp.ndarray
    mu_e: jnp.ndarray
    patrol_radius_m: jnp.ndarray
    rate_scale: jnp.ndarray
    max_steps_in_episode: jnp.ndarray
    jam_scheme: jnp.ndarray  # index into JAM_SCHEMES
    fixed_jammer: jnp.ndarray
    randomize_world: jnp.ndarray
    world_seed: jnp.ndarray
    # [Q] 1 = GU exists, 0 = padding: a batch of scenarios with different numbers of GUs shares
    # one shape (the largest); padded GUs generate nothing, send nothing, are observed as zeros.
    gu_mask: jnp.ndarray
    # [Z] 1 = LE-UAV exists, 0 = padding: a padded UAV never moves, collects, relays, receives
    # or jams, is nobody's next hop, is observed as zeros and counts in no penalty.
    uav_mask: jnp.ndarray
    follower_params: Any = None  # parameters of a learned follower policy
    world: Any = None  # the fixed hidden world (a jaxdt.envs.world.World), set by the env
    twin: Any = None  # the digital twin's models (jaxdt.envs.twin.TwinModel), twin env only


# --- validation rules: each raises ValueError naming the field, the value and the range ------


MAX_PEAK_RATE = 80.0  # packets/slot at a GU: exp(-80) = 1.8e-35 is still a normal float32


# A rule is (predicate, what is allowed); one table serves ScenarioConfig and the CLI's checks.
Rule = tuple[Callable[[Any], bool], str]


def _range(
    lo: float, hi: float, lo_open: bool = False, hi_open: bool = False, integer: bool = False
) -> Rule:
    kind = "an integer" if integer else "a number"
    if math.isinf(lo) and math.isinf(hi):
        return is_number, "a finite number"

    def ok(value: Any) -> bool:
        return (is_int(value) or not integer) and in_range(value, lo, hi, lo_open, hi_open)

    return ok, f"{kind} in the allowed range {interval(lo, hi, lo_open, hi_open)}"


def _choice(options: tuple[str, ...]) -> Rule:
    return (lambda value: isinstance(value, str) and value in options), f"one of {list(options)}"


_boolean: Rule = (lambda value: isinstance(value, bool)), "a bool (true or false)"


def _check_field(owner: str, name: str, value: Any) -> None:
    ok, expected = _RULES[name]
    check(owner, name, value, ok(value), expected)


def validate_overrides(overrides: dict, owner: str = "scenario") -> None:
    """Check a dict of ScenarioConfig overrides (as ``--set scenario.KEY=VALUE`` gives them)
    without building anything: unknown keys (with the closest valid one), types and ranges, then
    the cross-field rules. Messages start with ``owner.<field>`` (``scenario.num_gus=0 must
    be ...``); raises ``ValueError``."""
    if not isinstance(overrides, dict):
        raise ValueError(f"{owner}={overrides!r} must be a dict of ScenarioConfig fields")
    check_keys(owner, overrides, _RULES)
    for name, value in overrides.items():
        _check_field(owner, name, value)
    ScenarioConfig().replace(**overrides)


_RULES = {
    "num_gus": _range(1, 1024, integer=True),
    "num_uavs": _range(1, 32, integer=True),
    "area_size": _range(10.0, 1e5),
    "altitude": _range(1.0, 5000.0),
    "bs_x": _range(-_INF, _INF, True, True),
    "bs_y": _range(-_INF, _INF, True, True),
    "bs_height": _range(0.0, 1000.0),
    "gu_power_dbm": _range(-30.0, 60.0),
    "uav_power_dbm": _range(-30.0, 60.0),
    "jamming_power_dbm": _range(-30.0, 60.0),
    "noise_dbm": _range(-200.0, 0.0),
    "bandwidth_hz": _range(1e3, 1e10),
    "ref_gain_db": _range(-100.0, 0.0),
    "alpha_g2u": _range(1.5, 6.0),
    "alpha_u2u": _range(1.5, 6.0),
    "rician_k_db": _range(-30.0, 40.0),
    "shadow_std_db": _range(0.0, 20.0),
    "shadow_corr_m": _range(1.0, 1e5),
    "t_fly": _range(0.0, 3600.0, lo_open=True),
    "t_collect": _range(0.0, 3600.0, lo_open=True),
    "t_relay": _range(0.0, 3600.0, lo_open=True),
    "episode_length": _range(1, 100_000, integer=True),
    "v_max": _range(0.0, 500.0, lo_open=True),
    "d_min": _range(0.0, 1000.0),
    "uav_buffer_mbit": _range(0.0, 1e6, lo_open=True),
    "initial_queue_mbit": _range(0.0, 1e6),
    "packet_mbit": _range(0.0, 1e4, lo_open=True),
    "base_rate": _range(0.0, 1e3),
    "hotspot_rate": _range(0.0, 1e3),
    "hotspot_radius_m": _range(1.0, 1e5),
    "hotspot_period": _range(1.0, 1e6),
    "lam": _range(0.0, 100.0),
    "mu1": _range(0.0, 1e6),
    "mu2": _range(0.0, 1e6),
    "mu_e": _range(0.0, 1e6),
    "jam_scheme": _choice(JAM_SCHEMES),
    "fixed_jammer": _range(0, 31, integer=True),
    "follower": _choice(FOLLOWERS),
    "ea_rings": _range(1, 16, integer=True),
    "ea_angles": _range(3, 64, integer=True),
    "ea_refine": _boolean,
    "patrol_radius_m": _range(0.0, 1e5),
    "randomize_world": _boolean,
    "world_seed": _range(0, 2**31 - 1, integer=True),
    "shadow_features": _range(1, 256, integer=True),
    "num_hotspots": _range(1, 16, integer=True),
    "observation": _choice(OBSERVATIONS),
    "rate_scale": _range(0.0, 1e6, lo_open=True),
    "association": _choice(ASSOCIATIONS),
}

assert set(_RULES) == {f.name for f in fields(ScenarioConfig)}, "every field needs a rule"
