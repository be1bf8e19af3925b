"""Step-by-step parity of the JAX environment with the independent NumPy oracle.

As gymnax tests its environments against gym: random scenarios, random actions and the SAME
injected random draws (``env.sample_exogenous``), stepped by ``SecureUAV.transition`` (jitted)
and by ``tests.reference.numpy_step.reference_step`` (float64), compared field by field. At the
start of every step the reference is re-synced from the JAX state, so float32 drift cannot
accumulate and every step is an independent check of one slot.

Scenarios: 5 static shape configurations (num_gus, num_uavs, follower, candidate grid, feature
counts), each compiled once; within each, 4-5 random scenarios vary every numeric field of
``EnvParams`` (powers, noise, bandwidth, exponents, K, shadowing, area, BS, speed, d_min, sub-slot
lengths, buffer cap, traffic, lam, mu's, jam_scheme, fixed_jammer, world seed, ...): EnvParams
are data, so they do not recompile.

Tolerances: rtol = 1e-4 everywhere (float32 carries ~6e-8 relative per operation; a slot chains a
few dozen, and log/exp conversions between dB and linear amplify the relative error of a gain by
ln(10)/10 per dB of magnitude), plus an absolute floor per field in its own unit:
  positions 1e-3 m (the float32 spacing at 2 km is 1.2e-4 m);
  G2U gains 1e-3 dB (a deep Rician fade, |h~|^2 ~ 1e-4, loses ~1e-3 dB to cancellation in
    float32; the rtol term adds 1e-2 dB at -100 dB);
  rates 1e-4 Mbit/s and data amounts 1e-4 Mbit (a packet is >= 0.05 Mbit here, so this is far
    below anything the model resolves, and above float32 noise of sums over <= 40 GUs);
  penalty counts and time exactly (integers);
  rewards 1e-4 (Mbit plus integer penalties).

The best response (17) [I-12] is checked without relying on the argmax, which can flip between
near-tied candidates under float32: (a) the reference's expected E at every candidate matches
``eavesdropper.expected_eavesdropping`` (called as a black box); (b) the EA position JAX chose is
one of the reference's candidates and scores within tolerance of the reference's best. The
reference then replays the slot from that candidate (the only value injected into it).

EA speeding [I-9]: both sides judge it on the requested move, so no scripted or best-response
follower ever pays the speeding term of p_e (20) (JAX used to judge it from float32 positions
and flagged steps of exactly t_f v_m; ``test_follower_step_at_exactly_vmax_is_not_speeding``
guards that regression).
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache, partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdt.config import ScenarioConfig
from jaxdt.envs import actions, eavesdropper, network
from jaxdt.envs.secure_uav import SecureUAV, bs_position
from jaxdt.envs.world import arrival_rate as jax_arrival_rate
from tests.reference import numpy_step as ref

STEPS = 100
RTOL = 1e-4
# a table: one row per line reads better than one item per line
STATE_ATOL = {
    "time": 0.0, "uav_pos": 1e-3, "ea_pos": 1e-3, "queue": 1e-4, "buffer": 1e-4,
    "g2u_db": 1e-3, "rate_gu_e": 1e-4, "rate_uu_e": 1e-4, "since_served": 0.0,
}  # fmt: skip
# a table: one row per line reads better than one item per line
EXTRA_ATOL = {
    "throughput": 1e-4, "eavesdropped": 1e-4, "secure_throughput": 1e-4, "generated": 1e-4,
    "collected": 1e-4, "delivered": 1e-4, "dropped": 1e-4, "queued": 1e-4, "buffered": 1e-4,
    "penalty_collision": 0.0, "penalty_speed": 0.0, "reward": 1e-4, "ea_reward": 1e-4,
}  # fmt: skip
# a table: one row per line reads better than one item per line
OUTCOME_ATOL = {
    "rate_gu": 1e-4, "rate_gu_e": 1e-4, "rate_uu": 1e-4, "rate_uu_e": 1e-4, "collected": 1e-4,
    "sent": 1e-4, "relayed_in": 1e-4, "leak_gu": 1e-4, "leak_uav": 1e-4, "queue": 1e-4,
    "buffer": 1e-4, "dropped": 1e-4, "throughput": 1e-4, "eavesdropped": 1e-4,
    "secure_throughput": 1e-4,
}  # fmt: skip
BR_ATOL = 1e-4  # Mbit: expected-E scores of best-response candidates
SNAP_M = 1e-2  # a JAX EA position within 1 cm of a reference candidate IS that candidate

# static shape configurations: one compile each
# a table: one row per line reads better than one item per line
GROUPS = {
    "tiny-static": dict(num_gus=1, num_uavs=1, follower="static", shadow_features=4, num_hotspots=1),
    "big-patrol": dict(num_gus=40, num_uavs=5, follower="patrol", shadow_features=16, num_hotspots=2),
    "br-refine": dict(num_gus=20, num_uavs=3, follower="best_response", ea_rings=2, ea_angles=8,
                      ea_refine=True, shadow_features=8, num_hotspots=3),
    "nearest": dict(num_gus=12, num_uavs=2, follower="follow_nearest", shadow_features=16, num_hotspots=2),
    "br-coarse": dict(num_gus=6, num_uavs=4, follower="best_response", ea_rings=1, ea_angles=5,
                      ea_refine=False, shadow_features=5, num_hotspots=1),
    "schedule": dict(num_gus=8, num_uavs=3, follower="best_response", ea_rings=1, ea_angles=5,
                     shadow_features=5, num_hotspots=1, association="schedule"),
}  # fmt: skip
SCENARIOS_PER_GROUP = {
    "tiny-static": 5,
    "big-patrol": 4,
    "br-refine": 4,
    "nearest": 4,
    "br-coarse": 4,
    "schedule": 3,
}
CASES = [(g, i) for g in GROUPS for i in range(SCENARIOS_PER_GROUP[g])]


def random_overrides(group: str, index: int) -> dict:
    """Numeric (EnvParams) overrides of one scenario, drawn reproducibly."""
    rng = np.random.default_rng([sum(map(ord, group)), index])
    z = GROUPS[group]["num_uavs"]
    area = float(rng.choice([60.0, 400.0, 2000.0]))
    o = dict(
        area_size=area,
        altitude=float(rng.uniform(40.0, 150.0)),
        bs_x=float(rng.uniform(0.0, area)),
        bs_y=float(rng.choice([0.0, rng.uniform(0.0, area)])),
        bs_height=float(rng.uniform(0.0, 40.0)),
        gu_power_dbm=float(rng.uniform(10.0, 32.0)),
        uav_power_dbm=float(rng.uniform(5.0, 30.0)),
        jamming_power_dbm=float(rng.uniform(10.0, 32.0)),
        noise_dbm=float(rng.uniform(-100.0, -80.0)),
        bandwidth_hz=float(rng.choice([2e5, 1e6, 5e6])),
        ref_gain_db=float(rng.uniform(-40.0, -30.0)),
        alpha_g2u=float(rng.uniform(2.0, 3.0)),
        alpha_u2u=float(rng.uniform(2.0, 2.5)),
        rician_k_db=float(rng.uniform(0.0, 15.0)),
        shadow_std_db=float(rng.choice([0.0, rng.uniform(2.0, 8.0)])),
        shadow_corr_m=float(rng.uniform(50.0, 500.0)),
        t_fly=float(rng.uniform(1.0, 6.0)),
        t_collect=float(rng.uniform(0.3, 2.0)),
        t_relay=float(rng.uniform(0.3, 2.0)),
        v_max=float(rng.uniform(2.0, 30.0)),
        d_min=float(rng.uniform(1.0, 15.0)),
        uav_buffer_mbit=float(rng.choice([0.5, 5.0, 40.0])),
        initial_queue_mbit=float(rng.choice([0.0, 1.0, 5.0])),
        packet_mbit=float(rng.uniform(0.05, 0.5)),
        base_rate=float(rng.choice([0.0, 0.2, rng.uniform(0.5, 3.0)])),
        hotspot_rate=float(rng.uniform(0.0, 6.0)),
        hotspot_radius_m=float(rng.uniform(50.0, 600.0)),
        hotspot_period=float(rng.uniform(10.0, 200.0)),
        lam=float(rng.uniform(0.0, 3.0)),
        mu1=float(rng.uniform(0.0, 3.0)),
        mu2=float(rng.uniform(0.0, 3.0)),
        mu_e=float(rng.uniform(0.0, 3.0)),
        jam_scheme=str(rng.choice(["mode_switching", "fixed_jamming", "no_jamming"])),
        fixed_jammer=int(rng.integers(0, z)),
        patrol_radius_m=float(rng.uniform(0.0, area / 2)),
        randomize_world=bool(rng.integers(0, 2)),
        world_seed=int(rng.integers(0, 2**31 - 1)),
    )
    if index == 0:  # the paper's defaults in every group, for a plain baseline
        o = {"jam_scheme": "mode_switching" if group != "tiny-static" else "no_jamming"}
    return o


# ----------------------------------------------------------------------------------------------
# conversions JAX -> plain dicts (the reference never imports jaxdt)
# ----------------------------------------------------------------------------------------------


def cfg_numbers(cfg: ScenarioConfig, params) -> dict:
    """Static fields from the config, numeric ones from EnvParams (the float32 values JAX uses)."""
    d = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        if isinstance(v, jax.Array | np.ndarray) and np.ndim(v) == 0:  # scalars, not the world
            d[f.name] = float(np.asarray(v, dtype=np.float64))
    d["jam_scheme"] = int(np.asarray(params.jam_scheme))
    d["fixed_jammer"] = int(np.asarray(params.fixed_jammer))
    return d


def state_dict(state) -> dict:
    d = {
        k: np.asarray(getattr(state, k), dtype=np.float64)
        for k in (
            "time",
            "uav_pos",
            "ea_pos",
            "queue",
            "buffer",
            "g2u_db",
            "rate_gu_e",
            "rate_uu_e",
            "since_served",
        )
    }
    for k in ("gu_pos", "shadow_freqs", "shadow_coefs", "hotspots"):
        d[k] = np.asarray(getattr(state.world, k), dtype=np.float64)
    return d


def exo_dict(exo) -> dict:
    return {
        k: np.asarray(getattr(exo, k), dtype=np.float64)
        for k in ("fading_uav", "fading_ea", "arrivals")
    }


# ----------------------------------------------------------------------------------------------
# compiled JAX side, once per static group
# ----------------------------------------------------------------------------------------------


def make_params(env: SecureUAV, cfg: ScenarioConfig):
    """EnvParams of a scenario that shares the env's static shape (data only: no recompile)."""
    if hasattr(env, "make_params"):
        return env.make_params(cfg)
    return SecureUAV(cfg).default_params


def jnp_candidates(ea_pos, params, offsets, rings: int, angles: int):
    """All candidates JAX may score, built in jnp from the reference's definition [I-12]:
    the coarse grid [C, 2], then for each coarse candidate its fine ring [A, 2] -> [C + C*A, 2]."""
    max_step = params.v_max * params.t_fly
    coarse = jnp.clip(ea_pos + max_step * offsets, 0.0, params.area_size)
    ang = 2.0 * jnp.pi * jnp.arange(angles) / angles
    ring = jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)
    p = coarse[:, None, :] + (0.5 * max_step / rings) * ring[None, :, :]
    off = p - ea_pos
    norm = jnp.sqrt(jnp.sum(off * off, axis=-1, keepdims=True))
    p = jnp.where(norm > max_step, ea_pos + off * (max_step / jnp.maximum(norm, 1e-9)), p)
    fine = jnp.clip(p, 0.0, params.area_size).reshape(-1, 2)
    return jnp.concatenate([coarse, fine], axis=0)


@cache
def compiled(group: str):
    """One jitted rollout per static group: reset, then STEPS slots of random actions, recording
    (state, action, exo, new state, SlotOutcome, extras) and, for the best response, JAX's
    expected E at every candidate (via eavesdropper.expected_eavesdropping, as a black box)."""
    env = SecureUAV(ScenarioConfig(**GROUPS[group]))
    space = env.action_space(env.default_params)
    cfg = env.cfg
    best_response = cfg.follower == "best_response"
    offsets = jnp.asarray(ref.polar_offsets(cfg.ea_rings, cfg.ea_angles), jnp.float32)

    def expected_e(state, uav_pos, action, params):
        dec = actions.decode(action, params)
        bs = bs_position(params)
        ch = eavesdropper.mean_channels(state.world, uav_pos, state.ea_pos, params, bs)
        plan = network.leader_side(state.queue, state.buffer, dec, ch.g2u, ch.u2f, params)
        cands = jnp_candidates(state.ea_pos, params, offsets, cfg.ea_rings, cfg.ea_angles)
        return eavesdropper.expected_eavesdropping(cands, state.world, uav_pos, plan, dec, params)

    # JAX's expected E per recorded slot, vmapped over the slots (cheaper to compile than inside
    # the scan)
    expected_all = jax.jit(jax.vmap(expected_e, in_axes=(0, 0, 0, None)))

    @partial(jax.jit, static_argnums=2)
    def scan_slots(key, params, steps):
        key, k_reset = jax.random.split(key)
        _, state0 = env.reset_env(k_reset, params)

        def body(state, k):
            k_a, k_e = jax.random.split(k)
            action = space.sample(k_a)
            exo = env.sample_exogenous(k_e, state, params)
            new_state, outcome, extras = env.transition(state, action, exo, params)
            rec = {
                "state": state,
                "action": action,
                "exo": exo,
                "new_state": new_state,
                "outcome": outcome,
                "extras": extras,
            }
            return new_state, rec

        _, recs = jax.lax.scan(body, state0, jax.random.split(key, steps))
        return recs

    def rollout(key, params, steps):
        recs = scan_slots(key, params, steps)
        if best_response:
            recs["expected"] = expected_all(
                recs["state"], recs["new_state"].uav_pos, recs["action"], params
            )
        return recs

    return env, rollout


def _close(a, b, atol) -> bool:
    return bool(
        np.allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=RTOL, atol=atol)
    )


def _diff(name, step, r, j) -> str:
    r, j = np.asarray(r, np.float64), np.asarray(j, np.float64)
    err = np.max(np.abs(r - j)) if r.size else 0.0
    return f"step {step}: {name} max|ref-jax|={err:.3g}\n  ref={np.round(r, 6).tolist()}\n  jax={np.round(j, 6).tolist()}"


def check_best_response(cfg: dict, s: dict, a: dict, uav_pos, jax_ea, jax_expected, step):
    """(a) the reference's expected-E scores of the candidates match JAX's; (b) JAX's choice is
    a candidate whose reference score is within tolerance of the reference's best.
    -> (problems, the reference candidate JAX chose, or JAX's position if none)."""
    problems = []
    br = ref.reference_best_response_scores(cfg, s, a, uav_pos)
    c_count, angles = br["coarse"].shape[0], int(cfg["ea_angles"])
    b = br["best_coarse"]
    jax_fine = jax_expected[c_count + b * angles : c_count + (b + 1) * angles]
    ref_expected = np.concatenate([br["coarse_expected"], br["fine_expected"]])
    jax_mine = np.concatenate([jax_expected[:c_count], jax_fine])
    if not _close(ref_expected, jax_mine, BR_ATOL):
        problems.append(
            _diff("best-response expected E at the candidates", step, ref_expected, jax_mine)
        )
    tol = BR_ATOL + RTOL * abs(br["choice_score"])
    # the candidates JAX may legitimately have chosen: coarse, and (refine) the fine ring around
    # the best coarse one or around any coarse one tied with it within tolerance (float32 argmax)
    rings = [br["coarse"]]
    if cfg["ea_refine"]:
        rings.append(br["fine"])
        best = br["coarse_scores"].max()
        for i, (c, sc) in enumerate(zip(br["coarse"], br["coarse_scores"])):
            if i != b and sc >= best - tol:
                rings.append(ref.fine_candidates(cfg, s["ea_pos"], c))
    members = np.concatenate(rings)
    dist = np.sqrt(np.sum((members - jax_ea[None, :]) ** 2, axis=1))
    k = int(np.argmin(dist))
    if dist[k] > SNAP_M:
        problems.append(
            f"step {step}: JAX's EA position {jax_ea.tolist()} is no best-response candidate "
            f"(nearest {members[k].tolist()} at {dist[k]:.3g} m)"
        )
        return problems, jax_ea
    score = ref.candidate_score(cfg, s, uav_pos, br["dec"], br["plan"], members[k])
    if score < br["choice_score"] - tol:
        problems.append(
            f"step {step}: JAX's EA choice {jax_ea.tolist()} scores {score:.6g} < "
            f"the reference best {br['choice_score']:.6g} at {br['choice'].tolist()}"
        )
    return problems, members[k]


def _at(tree, t: int):
    return jax.tree.map(lambda x: x[t], tree)


@cache
def records(group: str, index: int) -> tuple[dict, dict]:
    """(cfg numbers, the JAX rollout's records as NumPy) of one scenario, STEPS slots."""
    env, rollout = compiled(group)
    cfg = env.cfg.replace(**random_overrides(group, index))
    params = make_params(env, cfg)
    key = jax.random.PRNGKey(1000 * sum(map(ord, group)) + index)
    return cfg_numbers(env.cfg, params), jax.device_get(rollout(key, params, STEPS))


@cache
def run_scenario(group: str, index: int) -> tuple[list[str], dict]:
    """Step the reference through the recorded JAX slots. -> (mismatch reports, branch counts)."""
    numbers, recs = records(group, index)
    steps = STEPS
    problems: list[str] = []
    stats = dict.fromkeys(("collisions", "speeding", "dropped", "delivered", "eavesdropped"), 0.0)
    for t in range(steps):
        rec = _at(recs, t)
        # re-sync: the reference starts every slot from the JAX state
        s, a, e = state_dict(rec["state"]), rec["action"], exo_dict(rec["exo"])
        js, outcome, extras = state_dict(rec["new_state"]), rec["outcome"], rec["extras"]
        override = None
        if numbers["follower"] == "best_response":
            step = ref.decode_action(numbers, a)["step"]
            uav_pos, _ = ref.fly_le_uavs(numbers, s["uav_pos"], step)
            p, override = check_best_response(
                numbers, s, a, uav_pos, js["ea_pos"], rec["expected"], t
            )
            problems += p
        rs, rx, det = ref.reference_step(numbers, s, a, e, ea_pos_override=override)
        for k, atol in STATE_ATOL.items():
            if not _close(rs[k], js[k], atol):
                problems.append(_diff(f"state.{k}", t, rs[k], js[k]))
        for k, atol in EXTRA_ATOL.items():
            if k not in extras:
                problems.append(f"step {t}: extras[{k!r}] is missing")
            elif not _close(rx[k], extras[k], atol):
                problems.append(_diff(f"extras[{k!r}]", t, rx[k], extras[k]))
        for k, atol in OUTCOME_ATOL.items():
            if not _close(det["outcome"][k], getattr(outcome, k), atol):
                problems.append(
                    _diff(f"SlotOutcome.{k}", t, det["outcome"][k], getattr(outcome, k))
                )
        stats["collisions"] += rx["penalty_collision"]
        stats["speeding"] += rx["penalty_speed"]
        for k in ("dropped", "delivered", "eavesdropped"):
            stats[k] += rx[k]
    return problems, stats


@pytest.mark.parametrize("group,index", CASES, ids=[f"{g}-{i}" for g, i in CASES])
def test_step_parity(group, index):
    problems, stats = run_scenario(group, index)
    assert not problems, f"{len(problems)} mismatches in {group}-{index} ({stats}):\n" + "\n".join(
        problems[:8]
    )


def test_scenarios_exercise_the_model():
    """The random scenarios reach the interesting branches (not only idle slots)."""
    totals = dict.fromkeys(("collisions", "speeding", "dropped", "delivered", "eavesdropped"), 0.0)
    for group, index in [("br-coarse", 2), ("big-patrol", 0), ("nearest", 2)]:
        _, stats = run_scenario(group, index)
        for k in totals:
            totals[k] += stats[k]
    assert all(v > 0 for v in totals.values()), totals


# ----------------------------------------------------------------------------------------------
# the documented EA speed rule, in isolation
# ----------------------------------------------------------------------------------------------


def test_follower_step_at_exactly_vmax_is_not_speeding():
    """[I-8]/[I-9]: a move of exactly t_f v_m is allowed by (2b), so a patrolling EA-UAV (which
    moves by limit_step, never more than t_f v_m) must never pay the speeding term of p_e (20).

    Default scenario (2 km area, t_f v_m = 100 m). A regression test: judged from float32
    positions, at ~1 km coordinates their rounding (~6e-5 m) made a 100 m step measure up to
    ~100.00007 m, beyond the 1e-6 relative tolerance of [I-8].
    """
    numbers, recs = records("big-patrol", 0)
    assert numbers["mu1"] == numbers["mu2"] == numbers["mu_e"] == 1.0
    penalised = []
    for t in range(STEPS):
        new_state = _at(recs["new_state"], t)
        old = np.asarray(_at(recs["state"], t).ea_pos, np.float64)
        new = np.asarray(new_state.ea_pos, np.float64)
        uav = np.asarray(new_state.uav_pos, np.float64)
        close = float(np.sum(np.sum((uav - new) ** 2, axis=-1) < numbers["d_min"] ** 2))
        extras = _at(recs["extras"], t)
        penalty = float(extras["eavesdropped"] - extras["ea_reward"])  # mu_e p_e
        if abs(penalty - close) > 1e-4:  # p_e = mu_1 #close + mu_2 I(speeding), all mu = 1
            penalised.append((t, round(float(np.linalg.norm(new - old)), 6), penalty - close))
    assert not penalised, (
        f"EA patrol steps (slot, length m, speeding penalty) of at most t_f v_m = 100 m: {penalised}"
    )


# ----------------------------------------------------------------------------------------------
# the reference itself, against hand computations
# ----------------------------------------------------------------------------------------------


def _hand_cfg(**over) -> dict:
    cfg = {f.name: getattr(ScenarioConfig(), f.name) for f in dataclasses.fields(ScenarioConfig)}
    cfg.update(num_gus=1, num_uavs=1, jam_scheme=2, follower="static", shadow_std_db=0.0)
    cfg.update(over)
    return cfg


def _hand_state(q: int, z: int, **over) -> dict:
    s = {
        "time": 0.0,
        "uav_pos": np.zeros((z, 2)),
        "ea_pos": np.array([2000.0, 2000.0]),
        "queue": np.zeros(q),
        "buffer": np.zeros(z),
        "since_served": np.full(q, 3.0),
        "gu_pos": np.zeros((q, 2)),
        "shadow_freqs": np.ones((1, 2)),
        "shadow_coefs": np.zeros((q, 2)),
        "hotspots": np.zeros((2, 1, 2)),
    }
    s.update(over)
    return s


def _still(q: int, z: int, **over) -> dict:
    a = {
        "move": np.zeros((z, 2)),
        "mode": np.zeros(z, int),
        "next_hop": np.zeros(z, int),
        "assoc": np.zeros(q, int),
    }
    a.update(over)
    return a


def test_reference_one_gu_one_uav_by_hand():
    # GU right under the UAV (d = H = 100 m), BS at the origin on a 25 m mast, EA far away.
    cfg = _hand_cfg()
    s = _hand_state(
        1,
        1,
        uav_pos=np.array([[100.0, 100.0]]),
        gu_pos=np.array([[100.0, 100.0]]),
        queue=np.array([5.0]),
    )
    exo = {
        "fading_uav": np.zeros((1, 1, 2)),
        "fading_ea": np.zeros((1, 2)),
        "arrivals": np.array([0.4]),
    }
    new, extras, det = ref.reference_step(cfg, s, _still(1, 1, assoc=np.array([1])), exo)
    k = 10.0  # K = 10 dB; zero normals: |h~|^2 = K / (1 + K)
    p_gu, p_uav, noise = 10 ** (-0.4), 10 ** (-1.0), 1e-12  # 26 dBm, 20 dBm, -90 dBm in W
    g_gu = 10 ** (-3.0) * 100.0 ** (-2.2) * k / (1 + k)  # omega_0 d^-alpha |h~|^2
    r_gu = math.log2(1 + p_gu * g_gu / noise)  # B = 1 MHz -> Mbit/s
    assert det["outcome"]["rate_gu"][0, 0] == pytest.approx(r_gu, rel=1e-12)
    assert new["g2u_db"][0, 0] == pytest.approx(10 * math.log10(g_gu), rel=1e-12)
    collected = min(5.0, 1.0 * r_gu)  # t_c = 1 s
    d2_bs = 100.0**2 + 100.0**2 + 75.0**2
    s_bs = math.log2(1 + p_uav * 10 ** (-3.0) / d2_bs / noise)  # alpha_u2u = 2
    sent = min(collected, 1.0 * s_bs)
    assert extras["collected"] == pytest.approx(collected, rel=1e-12)
    assert extras["throughput"] == pytest.approx(sent, rel=1e-12)
    assert new["buffer"][0] == pytest.approx(collected - sent, abs=1e-12)
    assert new["queue"][0] == pytest.approx(5.0 - collected + 0.4, rel=1e-12)
    assert new["since_served"][0] == 0.0  # served this slot [I-25]
    # the EA-UAV at (2000, 2000): G2U with the same law; U2U with the UAV at the same height
    d2_e = 1900.0**2 * 2 + 100.0**2
    r_e = math.log2(1 + p_gu * 10 ** (-3.0) * d2_e ** (-1.1) * k / (1 + k) / noise)
    s_e = math.log2(1 + p_uav * 10 ** (-3.0) / (1900.0**2 * 2) / noise)
    leak = collected / r_gu * min(r_e, r_gu) + sent / s_bs * min(s_e, s_bs)  # [I-5]
    assert new["rate_gu_e"][0] == pytest.approx(r_e, rel=1e-12)
    assert new["rate_uu_e"][0] == pytest.approx(s_e, rel=1e-12)
    assert extras["eavesdropped"] == pytest.approx(leak, rel=1e-12)
    assert extras["reward"] == pytest.approx(sent - leak, rel=1e-12)  # lam = 1, no penalties


def test_reference_interference_and_jamming_by_hand():
    # two GUs share UAV 0; UAV 1 jams (mode switching); both GUs 200 m away horizontally.
    cfg = _hand_cfg(num_gus=2, num_uavs=2, jam_scheme=0, rician_k_db=40.0)
    s = _hand_state(
        2,
        2,
        uav_pos=np.array([[500.0, 500.0], [900.0, 500.0]]),
        gu_pos=np.array([[700.0, 500.0], [500.0, 700.0]]),
        queue=np.array([1.0, 1.0]),
        ea_pos=np.array([500.0, 900.0]),
    )
    exo = {
        "fading_uav": np.zeros((2, 2, 2)),
        "fading_ea": np.zeros((2, 2)),
        "arrivals": np.zeros(2),
    }
    a = _still(2, 2, mode=np.array([0, 1]), assoc=np.array([1, 1]), next_hop=np.array([1, 0]))
    new, extras, det = ref.reference_step(cfg, s, a, exo)
    dec = det["decoded"]
    assert dec["psi"].tolist() == [0.0, 1.0]
    assert dec["phi"].tolist() == [
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
    ]  # next hop UAV 1 jams -> BS [I-11]
    k = 1e4
    los = k / (1 + k)
    p_gu, p_j, noise = 10 ** (-0.4), 10 ** (-0.6), 1e-12
    g = 10 ** (-3.0) * (200.0**2 + 100.0**2) ** (-1.1) * los  # both GUs at the same distance
    r = math.log2(1 + p_gu * g / (noise + p_gu * g))  # (4)-(5): each interferes with the other
    assert det["outcome"]["rate_gu"][:, 0] == pytest.approx([r, r], rel=1e-12)
    g_e0 = 10 ** (-3.0) * (200.0**2 + 400.0**2 + 100.0**2) ** (-1.1) * los  # GU 0 -> EA
    g_e1 = 10 ** (-3.0) * (200.0**2 + 100.0**2) ** (-1.1) * los  # GU 1 -> EA
    jam = p_j * 10 ** (-3.0) / (400.0**2 + 400.0**2)  # (7): UAV 1 -> EA, LoS
    r_e0 = math.log2(1 + p_gu * g_e0 / (noise + p_gu * g_e1 + jam))
    assert new["rate_gu_e"][0] == pytest.approx(r_e0, rel=1e-12)
    assert new["rate_uu_e"][1] == 0.0 and det["outcome"]["sent"][1] == 0.0  # the jammer is silent


def test_reference_buffer_cap_penalties_and_decoding_by_hand():
    cfg = _hand_cfg(num_gus=1, num_uavs=3, uav_buffer_mbit=2.0, d_min=5.0)
    # UAVs 0 and 1 end up 3 m apart (one collision pair); UAV 2 requests (1, 1) x 100 m (speeding)
    s = _hand_state(
        1,
        3,
        uav_pos=np.array([[1000.0, 1000.0], [1003.0, 1000.0], [10.0, 10.0]]),
        buffer=np.array([3.0, 0.0, 0.0]),
    )
    exo = {
        "fading_uav": np.zeros((1, 3, 2)),
        "fading_ea": np.zeros((1, 2)),
        "arrivals": np.zeros(1),
    }
    a = _still(
        1, 3, move=np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]), next_hop=np.array([1, 2, 1])
    )
    new, extras, det = ref.reference_step(cfg, s, a, exo)
    assert extras["penalty_collision"] == 1.0 and extras["penalty_speed"] == 1.0
    assert new["uav_pos"][2] == pytest.approx(
        np.array([10.0, 10.0]) + 100.0 / math.sqrt(2.0), rel=1e-12
    )
    # next hops: UAV 0, k=1 -> UAV 1 (node 2); UAV 1, k=2 -> UAV 2 (node 3); UAV 2, k=1 -> UAV 0
    assert det["decoded"]["phi"].tolist() == [[0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 0, 0]]
    # a 3 m U2U link carries far more than 3 Mbit in t_r = 1 s: UAV 0 empties its buffer into
    # UAV 1, which stores it for the next slot (silent now) up to D_x = 2 and drops the rest
    assert det["outcome"]["sent"].tolist() == [3.0, 0.0, 0.0]
    assert det["outcome"]["relayed_in"].tolist() == [0.0, 3.0, 0.0]
    assert new["buffer"].tolist() == [0.0, 2.0, 0.0]
    assert extras["dropped"] == 1.0 and extras["throughput"] == 0.0
    assert extras["ea_reward"] == pytest.approx(extras["eavesdropped"])  # EA far away: p_e = 0
    # the EA-UAV 4 m from UAV 0 and exactly d_m = 5 m from UAV 1: one LE-UAV within d_m (20)
    s["ea_pos"] = np.array([1000.0, 1004.0])
    new, extras, det = ref.reference_step(cfg, s, a, exo)
    assert det["p_e"] == 1.0
    assert extras["ea_reward"] == pytest.approx(extras["eavesdropped"] - 1.0)
    assert extras["reward"] == pytest.approx(extras["secure_throughput"] - 1.0 - 1.0)


def test_reference_decoding_matches_the_documented_table():
    # next_hop k: 0 = BS; k >= 1 = the k-th other UAV in index order (actions.py docstring)
    z = 4
    cfg = _hand_cfg(num_gus=1, num_uavs=z, jam_scheme=2)
    table = np.asarray(actions.other_uav_table(z))
    for u in range(z):
        for k in range(z):
            dec = ref.decode_action(cfg, _still(1, z, next_hop=np.full(z, k)))
            assert int(np.argmax(dec["phi"][u])) == table[u, k]
    # fixed jamming ignores the mode; a jammer serves nobody
    cfg = _hand_cfg(num_gus=3, num_uavs=3, jam_scheme=1, fixed_jammer=2)
    dec = ref.decode_action(cfg, _still(3, 3, mode=np.array([1, 1, 0]), assoc=np.array([3, 1, 0])))
    assert dec["psi"].tolist() == [0.0, 0.0, 1.0]
    assert dec["x"].tolist() == [[0, 0, 0], [1, 0, 0], [0, 0, 0]]


def test_reference_polar_grid_and_arrival_rate_match_jax():
    np.testing.assert_allclose(
        ref.polar_offsets(3, 6), np.asarray(eavesdropper.polar_offsets(3, 6)), atol=1e-6
    )
    numbers, recs = records("br-refine", 1)  # a scenario with 3 hotspots
    state = _at(recs["state"], 0)
    env, _ = compiled("br-refine")
    params = make_params(env, env.cfg.replace(**random_overrides("br-refine", 1)))
    for t in (0.0, 17.0, 50.0):
        expect = ref.arrival_rate(numbers, state_dict(state), t)
        got = np.asarray(jax_arrival_rate(state.world, jnp.float32(t), params))
        np.testing.assert_allclose(expect, got, rtol=1e-5, atol=1e-5)
