"""A fast NumPy SecureUAV-v0, stepped one environment at a time (the Gymnasium way).

The fair baseline of ``benchmarks/env_throughput.py``: the same slot as ``jaxdt`` and as the loop
oracle ``tests/reference/numpy_step.py`` (docs/MODEL.md Sec. 1, equations (1)-(20), [I-1]..[I-13]),
written as a competent NumPy port would be: float64 arrays vectorised over GUs, UAVs and links
(no Python loop over any of them), constants and index tables precomputed once, the two LE-side
plans of a slot (the EA-UAV's prediction and the real one) evaluated stacked, and the best
response (17) [I-12] scoring all candidates of a stage with one matrix product (a loop over its
two stages only, coarse then fine). ``tests/test_numpy_fast.py`` checks the slot against the loop
oracle.

    env = NumpyEnv(cfg, seed=0)        # cfg: a jaxdt.config.ScenarioConfig
    obs = env.reset()                  # float32 [obs_size], the layout of SecureUAV.get_obs
    obs, reward, terminated, truncated, info = env.step(env.sample_action(rng))

Random draws come from ``numpy.random.Generator`` (Rician NLoS normals, Poisson arrivals): the
same distributions as the JAX env, not the same bits. Episodes auto-reset after
``cfg.episode_length`` slots (``truncated`` True, the last observation in
``info['final_observation']``), as the JAX env's ``step`` does.

``transition(state, action, exo)`` is the deterministic slot with the oracle's dict conventions
(see numpy_step's docstring) -> (new_state, extras, details), details = {"outcome": the
SlotOutcome fields, "follower": the best-response candidates and scores, "p_e": (20)}.

Eavesdropping trick: a receiver e hears N = Q + Z transmitters (GUs, then UAVs) with received
powers P [N, C] at C candidate positions. Interference plus jamming at e on transmitter n's channel
is (M P)[n], with M [N, N] = [same UAV channel, n' != n] (GU block: x x^T - diag; UAV block:
phi phi^T - diag) plus the jammers' p_j / p_z in the UAV columns ((7): jamming hits every
channel [I-2]). Then R_e = B log2(1 + P / (sigma^2 + M P)) for every transmitter at once.
"""

from __future__ import annotations

import math

import numpy as np

JAM_SCHEMES = ("mode_switching", "fixed_jamming", "no_jamming")
FOLLOWERS = ("best_response", "static", "patrol", "follow_nearest")
# a table: one row per line reads better than one item per line
INFO_KEYS = (
    "throughput", "eavesdropped", "secure_throughput", "generated", "collected", "delivered",
    "dropped", "queued", "buffered", "penalty_collision", "penalty_speed",
)  # fmt: skip
WORLD_KEYS = ("gu_pos", "shadow_freqs", "shadow_coefs", "hotspots")
SPEED_TOL = 1e-6  # [I-8]
UNSAFE_PENALTY = 1e9  # [I-12]
LN10_10 = math.log(10.0) / 10.0  # dB -> natural log of the linear power
DB_PER_LN = 10.0 / math.log(10.0)  # natural log of a power -> dB
TINY = 1e-300

# ufuncs called directly: the ndarray methods (.sum, .any) add a Python wrapper per call
_max, _min, _exp, _log, _log1p = np.maximum, np.minimum, np.exp, np.log, np.log1p
_sum = np.add.reduce


def _dbm_to_watt(x: float) -> float:
    return 10.0 ** ((x - 30.0) / 10.0)


def polar_offsets(rings: int, angles: int) -> np.ndarray:
    """Stay, then rings i = 1..R x angles j: radius i/R, angle 2 pi (j + 0.5 ((i-1) mod 2)) / A."""
    i = np.repeat(np.arange(1, rings + 1), angles)
    j = np.tile(np.arange(angles), rings)
    ang = 2.0 * np.pi * (j + 0.5 * ((i - 1) % 2)) / angles
    ring = np.stack([i / rings * np.cos(ang), i / rings * np.sin(ang)], axis=-1)
    return np.concatenate([np.zeros((1, 2)), ring])


class NumpyEnv:
    """SecureUAV-v0 in float64 NumPy, one environment. Followers: best_response (default),
    static, patrol, follow_nearest (a learned follower needs a policy: not supported here)."""

    def __init__(self, cfg, seed: int = 0, world: dict | None = None):
        if cfg.follower not in FOLLOWERS:
            raise ValueError(
                f"NumpyEnv has no follower {cfg.follower!r}; choose one of {FOLLOWERS}"
            )
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        q, z = cfg.num_gus, cfg.num_uavs
        self.Q, self.Z, self.F, self.N = q, z, z + 1, q + z
        self.follower = cfg.follower
        self.ideal = cfg.observation == "ideal"
        self.served = cfg.observation == "served"
        self.episode_length = int(cfg.episode_length)
        # geometry, radio, time: Python floats
        self.area = float(cfg.area_size)
        self.h2 = float(cfg.altitude) ** 2
        self.bs = np.array([cfg.bs_x, cfg.bs_y], dtype=np.float64)
        self.dz_bs2 = float(cfg.altitude - cfg.bs_height) ** 2
        self.p_gu = _dbm_to_watt(cfg.gu_power_dbm)
        self.p_uav = _dbm_to_watt(cfg.uav_power_dbm)
        self.p_jam = _dbm_to_watt(cfg.jamming_power_dbm)
        self.noise = _dbm_to_watt(cfg.noise_dbm)
        self.bwl = float(cfg.bandwidth_hz) * 1e-6 / math.log(2.0)  # B log2(1+x) = bwl ln(1+x) [I-1]
        self.ref_db = float(cfg.ref_gain_db)
        ln_ref = self.ref_db * LN10_10
        self.g2u_slope_db = 0.5 * float(cfg.alpha_g2u) * DB_PER_LN  # dB per ln(d^2)
        self.half_a_u2u = 0.5 * float(cfg.alpha_u2u)
        self.ln_pref_uav = math.log(self.p_uav) + ln_ref  # ln(p_z omega_0)
        k = 10.0 ** (cfg.rician_k_db / 10.0)
        self.ric_los, self.ric_s = math.sqrt(k / (1.0 + k)), math.sqrt(0.5 / (1.0 + k))
        self.t_c, self.t_r = float(cfg.t_collect), float(cfg.t_relay)
        self.max_step = float(cfg.v_max * cfg.t_fly)
        self.speed_lim2 = self.max_step**2 * (1.0 + SPEED_TOL)
        self.d_min = float(cfg.d_min)
        self.dmin2 = self.d_min**2
        self.d_buf = float(cfg.uav_buffer_mbit)
        self.lam, self.mu1, self.mu2, self.mu_e = map(float, (cfg.lam, cfg.mu1, cfg.mu2, cfg.mu_e))
        self.packet = float(cfg.packet_mbit)
        self.base_rate, self.hot_rate = float(cfg.base_rate), float(cfg.hotspot_rate)
        self.inv_2r2 = 1.0 / (2.0 * float(cfg.hotspot_radius_m) ** 2)
        self.hot_omega = 2.0 * math.pi / float(cfg.hotspot_period)
        self.patrol_r = float(cfg.patrol_radius_m)
        self.rate_scale = float(cfg.rate_scale)
        # decoding tables (1)-(3), [I-11]
        self.jam_scheme = JAM_SCHEMES.index(cfg.jam_scheme)
        self._fixed_psi = (np.arange(z) == cfg.fixed_jammer).astype(np.float64)
        self._no_psi = np.zeros(z)
        self._uav_ids = np.arange(1, z + 1)
        self._node_ids = np.arange(z + 1)
        self._rows = np.arange(z)
        kk = np.arange(z)[None, :]
        self._hop_table = np.where(kk == 0, 0, np.where(kk - 1 < self._rows[:, None], kk, kk + 1))
        self._pairs = np.triu_indices(z, 1)
        self._self_link = (self._rows, self._rows + 1)  # u2f[z, z + 1]: no self-links
        self._diag = np.arange(self.N)
        # candidate geometry for the EA-UAV's links: rows = the GUs, then the LE-UAVs
        n = self.N
        self._hcol = np.concatenate([np.full(q, self.h2), np.zeros(z)])[:, None]  # [N, 1]
        self._slope = np.concatenate(
            [np.full(q, 0.5 * cfg.alpha_g2u), np.full(z, self.half_a_u2u)]
        )[:, None]
        self._lnc = np.concatenate(
            [np.full(q, math.log(self.p_gu) + ln_ref), np.full(z, self.ln_pref_uav)]
        )[:, None]
        self._pts = np.zeros((n, 2))  # [N, 2]: GU positions, then this slot's LE-UAV positions
        # best-response candidate offsets [I-12]
        self.rings, self.angles = int(cfg.ea_rings), int(cfg.ea_angles)
        self.refine = bool(cfg.ea_refine)
        self._coarse_off = self.max_step * polar_offsets(self.rings, self.angles)
        ang = 2.0 * np.pi * np.arange(self.angles) / self.angles
        self._fine_off = (0.5 * self.max_step / self.rings) * np.stack(
            [np.cos(ang), np.sin(ang)], -1
        )
        # observation layout of SecureUAV.get_obs
        extra = 2 * q if self.ideal else (q if self.served else 0)
        self.obs_size = 2 * z + 2 + z + q * z + z * (z + 1) + 1 + extra
        self._cuts = [int(c) for c in np.cumsum([0, 2 * z, 2, z, q * z, z * (z + 1), 1, q, q])]
        self._world_given = world
        self.set_world(world if world is not None else self._default_world())
        self.state: dict | None = None

    # --- the hidden world [I-10] ------------------------------------------------------------
    def _default_world(self) -> dict:
        if self.cfg.randomize_world:
            return self.sample_world()
        # the same fixed world as the JAX env (drawn once from cfg.world_seed)
        from jaxdt.envs.world import fixed_world

        w = fixed_world(self.cfg, self.cfg.params())
        return {k: np.asarray(getattr(w, k), np.float64) for k in WORLD_KEYS}

    def sample_world(self) -> dict:
        """A world drawn with numpy, from the same distributions as jaxdt.envs.world.sample_world."""
        c, r = self.cfg, self.rng
        m = c.shadow_features
        return {
            "gu_pos": r.uniform(size=(self.Q, 2)) * self.area,
            "shadow_freqs": r.standard_normal((m, 2)) / c.shadow_corr_m,
            "shadow_coefs": r.standard_normal((self.Q, 2 * m)) * (c.shadow_std_db / math.sqrt(m)),
            "hotspots": r.uniform(size=(2, c.num_hotspots, 2)) * self.area,
        }

    def set_world(self, world: dict) -> None:
        self.world = {k: np.array(world[k], np.float64) for k in WORLD_KEYS}
        w = self.world
        self._gx = np.ascontiguousarray(w["gu_pos"][:, 0:1])  # [Q, 1]
        self._gy = np.ascontiguousarray(w["gu_pos"][:, 1:2])
        self._freqs_t = np.ascontiguousarray(w["shadow_freqs"].T)  # [2, M]
        self._coefs = w["shadow_coefs"]  # [Q, 2M]
        self._hot_a, self._hot_d = w["hotspots"][0], w["hotspots"][1] - w["hotspots"][0]
        self._pts[: self.Q] = w["gu_pos"]

    # --- spaces -----------------------------------------------------------------------------
    def sample_action(self, rng: np.random.Generator) -> dict:
        z = self.Z
        return {
            "move": rng.uniform(-1.0, 1.0, (z, 2)),
            "mode": rng.integers(0, 2, z),
            "next_hop": rng.integers(0, z, z),
            "assoc": rng.integers(0, z + 1, self.Q),
        }

    # --- physics helpers (vectorised) -----------------------------------------------------------
    def _path_loss_db(self, rx: np.ndarray) -> np.ndarray:
        """omega_0 d^-alpha (3) in dB of every GU to receivers rx [R, 2] at altitude H. -> [Q, R]."""
        dx = self._gx - rx[:, 0]
        dy = self._gy - rx[:, 1]
        d2 = dx * dx
        d2 += dy * dy
        d2 += self.h2
        _max(d2, 1.0, out=d2)
        return self.ref_db - self.g2u_slope_db * _log(d2)

    def _shadow_db(self, rx: np.ndarray) -> np.ndarray:
        """S_q(l) [I-10] at receivers rx [R, 2]. -> [Q, R]."""
        phase = rx @ self._freqs_t  # [R, M]
        return self._coefs @ np.concatenate([np.cos(phase), np.sin(phase)], axis=1).T

    def _u2f(self, uav: np.ndarray) -> np.ndarray:
        """p_z |h_{z,f}|^2 [Z, F], UAV z -> node f (0 = BS, f >= 1 UAV f-1), LoS; self-links 0."""
        d2 = np.empty((self.Z, self.F))
        b = uav - self.bs
        d2[:, 0] = _sum(b * b, 1) + self.dz_bs2
        dx = uav[:, 0:1] - uav[:, 0]
        dy = uav[:, 1:2] - uav[:, 1]
        d2[:, 1:] = dx * dx + dy * dy
        _max(d2, 1.0, out=d2)
        d2[self._self_link] = np.inf  # gain exactly 0
        return _exp(self.ln_pref_uav - self.half_a_u2u * _log(d2))

    def _arrival_rate(self, time: float) -> np.ndarray:
        """lambda_q(t) [I-10], packets per slot. -> [Q]."""
        w = 0.5 * (1.0 - math.cos(self.hot_omega * time))
        c = self._hot_a + w * self._hot_d  # [H, 2]
        dx = self._gx - c[:, 0]
        dy = self._gy - c[:, 1]
        return self.base_rate + self.hot_rate * _sum(_exp(-(dx * dx + dy * dy) * self.inv_2r2), 1)

    # --- decoding (1)-(3) ------------------------------------------------------------------------
    def _decode(self, action: dict):
        z = self.Z
        step = _min(_max(np.asarray(action["move"], np.float64), -1.0), 1.0) * self.max_step
        if self.jam_scheme == 0:
            psi = (np.asarray(action["mode"]) > 0).astype(np.float64)
        elif self.jam_scheme == 1:
            psi = self._fixed_psi
        else:
            psi = self._no_psi
        serving = psi == 0.0
        x = (_min(_max(action["assoc"], 0), z)[:, None] == self._uav_ids) & serving  # (1), (3)
        target = self._hop_table[self._rows, _min(_max(action["next_hop"], 0), z - 1)]
        target[(target > 0) & (psi[target - 1] > 0)] = 0  # [I-11] (target - 1 = -1 is masked)
        phi = (target[:, None] == self._node_ids) & serving[:, None]  # [Z, F]
        return step, psi, x, phi

    # --- the LE side of a slot, P plans stacked: (4), (5), (9), [I-3], [I-4] ---------------------
    def _plans(self, queue, buffer, xa, phi, pg, pu2f):
        """pg [P, Q, Z] p_q |h_{q,z}|^2 of each plan; xa [Q, Z] associations of GUs with data
        (floats); phi [Z, F] bool; pu2f [Z, F] p_z |h_{z,f}|^2 (the same in every plan)."""
        rx = pg * xa
        rate_gu = self.bwl * _log1p(
            pg / (self.noise + (_sum(rx, 1, keepdims=True) - rx))
        )  # (4)-(5)
        rate_gu *= xa
        collected = _min(queue[:, None], self.t_c * rate_gu)
        collected *= xa
        available = buffer + _sum(collected, 1)  # [P, Z]
        pa = phi * (available > 0.0)[:, :, None]  # [P, Z, F]: silent UAVs stay silent [I-4]
        rx = pu2f * pa
        rate_uu = self.bwl * _log1p(pu2f / (self.noise + (_sum(rx, 1, keepdims=True) - rx)))  # (9)
        rate_uu *= pa
        rate_z = _sum(rate_uu, 2)
        sent = _min(available, self.t_r * rate_z)
        return rate_gu, collected, available, pa, rate_uu, rate_z, sent

    def _eve_setup(self, xxt, act_gu, pa, psi, rate_gu, collected, rate_z, sent):
        """Per plan: M [P, N, N] (see the module docstring), the transmitters' link rates in
        nats (link / bwl) [P, N] and tau bwl [P, N] (tau = bits / link rate [I-5])."""
        p, q, n = pa.shape[0], self.Q, self.N
        m = np.zeros((p, n, n))
        m[:, :q, :q] = xxt
        m[:, q:, q:] = pa @ pa.transpose(0, 2, 1)
        act = np.empty((p, n))  # 0/1: the transmitter sends this slot
        act[:, :q] = act_gu
        act[:, q:] = _sum(pa, 2)
        m[:, self._diag, self._diag] -= act
        m[:, :, q:] += (self.p_jam / self.p_uav) * psi  # G_{., e} (7) [I-2]
        link = np.concatenate([_sum(rate_gu, 2), rate_z], axis=1)  # [P, N] Mbit/s
        bits = np.concatenate([_sum(collected, 2), sent], axis=1)
        tau = bits / _max(link, TINY)
        return m, link * (1.0 / self.bwl), tau * self.bwl, act

    def _eve_rates(self, m, pw):
        """ln(1 + SINR) at the EA-UAV of every transmitter [N, C]; pw [N, C] received powers."""
        return _log1p(pw / (self.noise + m @ pw))

    def _powers_at(self, cands):
        """Received powers at EA positions cands [C, 2] from the GUs (path loss only, E|h~|^2 = 1,
        no shadowing: the EA-UAV's prediction [I-12]) and the LE-UAVs (LoS). -> ([N, C], unsafe [C])."""
        pts = self._pts
        dx = pts[:, 0:1] - cands[:, 0]
        dy = pts[:, 1:2] - cands[:, 1]
        d2 = dx * dx
        d2 += dy * dy
        d2 += self._hcol
        unsafe = _sum(d2[self.Q :] < self.dmin2, 0)  # (2a)
        _max(d2, 1.0, out=d2)
        lg = _log(d2)
        lg *= self._slope
        return _exp(self._lnc - lg), unsafe

    # --- the follower (17) [I-12] ------------------------------------------------------------------
    def _limit_step(self, ea, target):
        off = target - ea
        norm = math.sqrt(off[0] * off[0] + off[1] * off[1])
        if norm > self.max_step:
            off = off * (self.max_step / norm)
        return _min(_max(ea + off, 0.0), self.area)

    def _best_response(self, ea, m, link_n, tau_n, record):
        def score(cands):  # [C, 2] -> (expected E [C], score [C])
            pw, unsafe = self._powers_at(cands)
            e = tau_n @ _min(self._eve_rates(m, pw), link_n[:, None])
            return e, e - UNSAFE_PENALTY * unsafe

        coarse = _min(_max(ea + self._coarse_off, 0.0), self.area)
        ce, cs = score(coarse)
        b = int(cs.argmax())
        choice, best = coarse[b], cs[b]
        details = {}
        if self.refine or record:
            fine = coarse[b] + self._fine_off
            off = fine - ea
            norm = np.sqrt(_sum(off * off, 1))
            far = norm > self.max_step  # stay reachable (2b)
            if _sum(far):
                fine[far] = ea + off[far] * (self.max_step / norm[far])[:, None]
            _min(_max(fine, 0.0, out=fine), self.area, out=fine)
            fe, fs = score(fine)
            f = int(fs.argmax())
            if self.refine and fs[f] > best:
                choice, best = fine[f], fs[f]
            if record:
                details = {
                    "coarse": coarse,
                    "coarse_expected": ce,
                    "coarse_scores": cs,
                    "best_coarse": b,
                    "fine": fine,
                    "fine_expected": fe,
                    "fine_scores": fs,
                    "choice": choice.copy(),
                    "choice_score": float(best),
                }
        return choice.copy(), details

    # --- one slot --------------------------------------------------------------------------------
    def _slot(
        self,
        time,
        uav_pos,
        ea_pos,
        queue,
        buffer,
        since_served,
        action,
        fading,
        arrivals,
        record=False,
    ):
        """fading [Q, Z+1, 2]: the Rician NLoS normals, UAV columns then the EA-UAV."""
        q, z = self.Q, self.Z
        step, psi, x, phi = self._decode(action)  # 1.
        # 2. the LE-UAVs fly (2b): r_v on the requested step [I-8]
        norm2 = _sum(step * step, 1)
        r_v = float(_sum(norm2 > self.speed_lim2))
        long = norm2 > self.max_step**2
        if _sum(long):
            step[long] *= (self.max_step / np.sqrt(norm2[long]))[:, None]
        uav = _min(_max(uav_pos + step, 0.0), self.area)
        self._pts[q:] = uav
        d = uav[self._pairs[0]] - uav[self._pairs[1]]
        r_f = float(_sum(_sum(d * d, 1) < self.dmin2))  # (2a)
        # 4. (part) G2U channels to the LE-UAVs (3): path loss [+ shadowing + Rician fading]
        re = self.ric_los + self.ric_s * fading[..., 0]
        im = self.ric_s * fading[..., 1]
        re *= re
        im *= im
        fad_db = DB_PER_LN * _log(re + im)  # [Q, Z+1]
        pl_db = self._path_loss_db(uav)  # [Q, Z]
        g2u_db = pl_db + self._shadow_db(uav) + fad_db[:, :z]
        pg = np.empty((2, q, z))  # plan 0: the EA-UAV's prediction [I-12]; plan 1: the real one
        _exp(pl_db * LN10_10, out=pg[0])
        _exp(g2u_db * LN10_10, out=pg[1])
        pg *= self.p_gu
        pu2f = self._u2f(uav)
        # 5.-6. collection and forwarding, both plans at once
        xa = (x & (queue > 0.0)[:, None]).astype(np.float64)  # silent GUs [I-4]
        act_gu = _sum(xa, 1)
        rate_gu, collected, available, pa, rate_uu, rate_z, sent = self._plans(
            queue, buffer, xa, phi, pg, pu2f
        )
        m, link_n, tau_n, act = self._eve_setup(
            xa @ xa.T, act_gu, pa, psi, rate_gu, collected, rate_z, sent
        )
        # 3. the follower, after the leaders committed
        follower = {}
        kind = self.follower
        if kind == "best_response":
            ea, follower = self._best_response(ea_pos, m[0], link_n[0], tau_n[0], record)
        elif kind == "static":
            ea = ea_pos.copy()
        elif kind == "patrol":
            th = self.max_step / max(self.patrol_r, 1.0) * (time + 1.0)
            c = 0.5 * self.area
            ea = self._limit_step(
                ea_pos,
                np.array([c + self.patrol_r * math.cos(th), c + self.patrol_r * math.sin(th)]),
            )
        else:  # follow_nearest: 2 d_m short of the nearest LE-UAV
            dd = uav - ea_pos
            dist = np.sqrt(_sum(dd * dd, 1))
            i = int(dist.argmin())
            ea = self._limit_step(ea_pos, uav[i] - dd[i] * 2.0 * self.d_min / max(dist[i], 1e-9))
        # 4. (rest) the EA-UAV's channels: G2U with shadowing and fading, LoS from the LE-UAVs
        ea_col = ea[None, :]
        g2e_db = self._path_loss_db(ea_col) + self._shadow_db(ea_col)  # [Q, 1]
        g2e_db[:, 0] += fad_db[:, z]
        de = uav - ea
        d2e = _sum(de * de, 1)
        pw = np.empty((self.N, 1))
        _exp(g2e_db * LN10_10 + math.log(self.p_gu), out=pw[:q])
        _exp(self.ln_pref_uav - self.half_a_u2u * _log(_max(d2e, 1.0)), out=pw[q:, 0])
        # (6), (7), (10), (11) for the real plan
        eve = self._eve_rates(m[1], pw)[:, 0]
        big_e = float(tau_n[1] @ _min(eve, link_n[1]))
        eve *= self.bwl
        eve *= act[1]
        rate_gu_e, rate_uu_e = eve[:q], eve[q:]
        rate_gu, collected, available = rate_gu[1], collected[1], available[1]
        pa, rate_uu, rate_z, sent = pa[1], rate_uu[1], rate_z[1], sent[1]
        collected_q = _sum(collected, 1)
        # 7. queues (12) and buffers (13)
        new_queue = _max(queue - collected_q, 0.0) + arrivals
        relayed_in = sent @ pa[:, 1:]
        total = available - sent + relayed_in
        new_buffer = _min(total, self.d_buf)
        dropped = total - new_buffer
        # 8. u (14), U (15), rewards (18)-(20)
        u = float(sent @ pa[:, 0])
        big_u = u - self.lam * big_e
        reward = big_u - self.mu1 * r_f - self.mu2 * r_v
        close = float(_sum(d2e < self.dmin2))  # LE-UAVs within d_m (20)
        ea_reward = big_e - self.mu_e * self.mu1 * close  # scripted/BR followers never speed [I-9]
        new_state = {
            "time": time + 1.0,
            "uav_pos": uav,
            "ea_pos": ea,
            "queue": new_queue,
            "buffer": new_buffer,
            "g2u_db": g2u_db,
            "rate_gu_e": rate_gu_e,
            "rate_uu_e": rate_uu_e,
            "since_served": np.where(collected_q > 0.0, 0.0, since_served + 1.0),
        }
        extras = {
            "throughput": u,
            "eavesdropped": big_e,
            "secure_throughput": big_u,
            "generated": float(_sum(arrivals)),
            "collected": float(_sum(collected_q)),
            "delivered": u,
            "dropped": float(_sum(dropped)),
            "queued": float(_sum(new_queue)),
            "buffered": float(_sum(new_buffer)),
            "penalty_collision": r_f,
            "penalty_speed": r_v,
            "reward": reward,
            "ea_reward": ea_reward,
        }
        details = None
        if record:
            tau = tau_n[1] / self.bwl
            outcome = {
                "rate_gu": rate_gu,
                "rate_gu_e": rate_gu_e,
                "rate_uu": rate_uu,
                "rate_uu_e": rate_uu_e,
                "collected": collected,
                "sent": sent,
                "relayed_in": relayed_in,
                "leak_gu": tau[:q] * _min(rate_gu_e, _sum(rate_gu, 1)),
                "leak_uav": tau[q:] * _min(rate_uu_e, rate_z),
                "queue": new_queue,
                "buffer": new_buffer,
                "dropped": dropped,
                "throughput": u,
                "eavesdropped": big_e,
                "secure_throughput": big_u,
            }
            details = {"outcome": outcome, "follower": follower, "p_e": self.mu1 * close}
        return new_state, extras, pu2f, pg[1], details

    # --- observation s^l(t) (Sec. IV-B), the layout of SecureUAV.get_obs --------------------------
    def _obs(self, s: dict, pu2f, pg) -> np.ndarray:
        """pu2f: p_z |h_{z,f}|^2 at the state's positions; pg: p_q |h_{q,z}|^2 from its g2u_db."""
        o, c = np.empty(self.obs_size, np.float32), self._cuts
        inv_area, k = 1.0 / self.area, self.bwl / self.rate_scale
        o[c[0] : c[1]] = s["uav_pos"].ravel() * inv_area
        o[c[1] : c[2]] = s["ea_pos"] * inv_area
        o[c[2] : c[3]] = s["buffer"] * (1.0 / self.d_buf)
        o[c[3] : c[4]] = _log1p(pg * (1.0 / self.noise)).ravel() * k  # R: achievable G2U rates
        o[c[4] : c[5]] = _log1p(pu2f * (1.0 / self.noise)).ravel() * k  # S (self-links 0)
        o[c[5]] = s["time"] / self.episode_length
        if self.ideal:
            o[c[6] : c[7]] = s["queue"] * (1.0 / self.d_buf)
            o[c[7] : c[8]] = self._arrival_rate(s["time"]) * (self.packet / self.rate_scale)
        elif self.served:
            o[c[6] : c[7]] = s["since_served"] * (1.0 / self.episode_length)
        return o

    def observe(self, state: dict) -> np.ndarray:
        """The observation of any state dict (oracle conventions, with ``g2u_db``)."""
        pu2f = self._u2f(np.asarray(state["uav_pos"], np.float64))
        pg = self.p_gu * _exp(np.asarray(state["g2u_db"], np.float64) * LN10_10)
        return self._obs(state, pu2f, pg)

    # --- Gymnasium-style API ------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if self.cfg.randomize_world and self._world_given is None:
            self.set_world(self.sample_world())
        z, r = self.Z, self.rng
        uav = _min(_max(self.bs + r.uniform(size=(z, 2)) * (0.1 * self.area), 0.0), self.area)
        ea = (0.25 + 0.5 * r.uniform(size=2)) * self.area
        # the take-off measurement of the G2U gains: fading-free
        g2u_db = self._path_loss_db(uav) + self._shadow_db(uav)
        self.state = {
            "time": 0.0,
            "uav_pos": uav,
            "ea_pos": ea,
            "queue": np.full(self.Q, float(self.cfg.initial_queue_mbit)),
            "buffer": np.zeros(z),
            "g2u_db": g2u_db,
            "rate_gu_e": np.zeros(self.Q),
            "rate_uu_e": np.zeros(z),
            "since_served": np.zeros(self.Q),
        }
        return self.observe(self.state)

    def step(self, action: dict):
        """-> (obs, reward, terminated, truncated, info); auto-resets after episode_length slots."""
        s = self.state
        fading = self.rng.standard_normal((self.Q, self.F, 2))
        arrivals = self.rng.poisson(self._arrival_rate(s["time"])) * self.packet
        new, extras, pu2f, pg, _ = self._slot(
            s["time"],
            s["uav_pos"],
            s["ea_pos"],
            s["queue"],
            s["buffer"],
            s["since_served"],
            action,
            fading,
            arrivals,
        )
        self.state = new
        obs = self._obs(new, pu2f, pg)
        info = {k: extras[k] for k in INFO_KEYS}
        info["ea_reward"] = extras["ea_reward"]
        info["mismatch"] = 0.0
        truncated = new["time"] >= self.episode_length
        if truncated:
            info["final_observation"] = obs
            obs = self.reset()
        return obs, extras["reward"], False, truncated, info

    # --- the deterministic slot, oracle conventions (for tests) ---------------------------------
    def transition(self, state: dict, action: dict, exo: dict):
        """One slot from ``state`` (oracle dict conventions; its world keys, if any, replace the
        env's world) with the injected draws ``exo``. -> (new_state, extras, details)."""
        if "gu_pos" in state:
            self.set_world(state)
        f = np.asarray
        fading = np.concatenate(
            [f(exo["fading_uav"], np.float64), f(exo["fading_ea"], np.float64)[:, None, :]], axis=1
        )
        new, extras, _, _, details = self._slot(
            float(state["time"]),
            f(state["uav_pos"], np.float64),
            f(state["ea_pos"], np.float64),
            f(state["queue"], np.float64),
            f(state["buffer"], np.float64),
            f(state["since_served"], np.float64),
            action,
            fading,
            f(exo["arrivals"], np.float64),
            record=True,
        )
        return new, extras, details
