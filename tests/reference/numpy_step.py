"""An independent plain-NumPy (float64) oracle of one SecureUAV slot.

Written from the paper (``shared/paper/dt-slam-uav-secure.tex``, Sections III-IV, equations
(1)-(20)) and from ``docs/MODEL.md`` (interpretations [I-1] .. [I-13]) only: it never imports
``jaxdt`` and never looks at its implementation. It receives plain dicts of NumPy arrays:

  cfg:    every numeric ScenarioConfig field by name (floats), plus the ints ``num_gus``,
          ``num_uavs``, ``jam_scheme`` (0 mode_switching, 1 fixed_jamming, 2 no_jamming),
          ``fixed_jammer``, ``ea_rings``, ``ea_angles``, the bool ``ea_refine`` and the string
          ``follower`` ("static", "patrol", "follow_nearest", "best_response").
  state:  ``time`` [], ``uav_pos`` [Z, 2], ``ea_pos`` [2], ``queue`` [Q] W_q(t) (Mbit),
          ``buffer`` [Z] D_z(t) (Mbit) and the hidden world ``gu_pos`` [Q, 2],
          ``shadow_freqs`` [M, 2] (rad/m), ``shadow_coefs`` [Q, 2M] (dB), ``hotspots`` [2, H, 2].
  action: ``move`` [Z, 2], ``mode`` [Z], ``next_hop`` [Z], ``assoc`` [Q] or ``schedule`` [Z].
  exo:    ``fading_uav`` [Q, Z, 2], ``fading_ea`` [Q, 2] (standard normals of the Rician NLoS
          term), ``arrivals`` [Q] (Mbit, d_q of (12)).

Clarity beats speed: the equations are written as loops over GUs, UAVs and links, with NumPy only
for short inner sums. Units: metres, seconds, watts, Mbit and Mbit/s.
"""

from __future__ import annotations

import math

import numpy as np

SPEED_TOL = 1e-6  # [I-8]: a requested step counts as speeding above (t_f v_m)^2 (1 + 1e-6)
# [I-12] (docs/MODEL.md as of commit b44f5de): the EA-UAV predicts the G2U channels WITHOUT the
# shadowing field (earlier drafts used the true shadowing; flip this to check that reading)
EA_KNOWS_SHADOWING = False
UNSAFE_PENALTY = (
    1e9  # [I-12]: a best-response candidate within d_m of a LE-UAV loses to any safe one
)


# ----------------------------------------------------------------------------------------------
# units
# ----------------------------------------------------------------------------------------------


def dbm_to_watt(x_dbm: float) -> float:
    return 10.0 ** ((x_dbm - 30.0) / 10.0)


def db_to_linear(x_db):
    return 10.0 ** (np.asarray(x_db, dtype=np.float64) / 10.0)


def shannon_rate_mbps(sinr: float, bandwidth_hz: float) -> float:
    """The ``log(1 + SINR)`` of (4), (6), (9), (10) read as B log2(1 + SINR) in Mbit/s [I-1]."""
    return bandwidth_hz * 1e-6 * math.log2(1.0 + sinr)


# ----------------------------------------------------------------------------------------------
# channel model, paper text between (3) and (4): h = sqrt(beta) h~, beta = omega_0 d^-alpha
# ----------------------------------------------------------------------------------------------


def large_scale_gain_db(d2: float, ref_gain_db: float, alpha: float) -> float:
    """beta = omega_0 d^-alpha (3), in dB; d^2 is the squared 3-D distance, floored at 1 m^2."""
    d = math.sqrt(max(d2, 1.0))
    return ref_gain_db - alpha * 10.0 * math.log10(d)


def rician_power(n0, n1, k_db: float):
    """|h~|^2 (3): h~ = sqrt(K/(1+K)) h_LoS + sqrt(1/(1+K)) h_NLoS, h_LoS = 1, h_NLoS ~ CN(0, 1).

    (n0, n1) are the real and imaginary standard normals of h_NLoS (scalars or arrays)."""
    k = 10.0 ** (k_db / 10.0)
    los = math.sqrt(k / (1.0 + k))
    s = math.sqrt(1.0 / (2.0 * (1.0 + k)))  # per real dimension of the CN(0, 1) NLoS term
    return (los + s * np.asarray(n0, dtype=np.float64)) ** 2 + (
        s * np.asarray(n1, dtype=np.float64)
    ) ** 2


def shadowing_db(state: dict, rx: np.ndarray) -> np.ndarray:
    """S_q(l) for every GU q [I-10]: sum_m a_qm cos(w_m . l) + b_qm sin(w_m . l), coefs = [a | b].

    -> [Q] dB."""
    freqs = np.asarray(state["shadow_freqs"], dtype=np.float64)
    coefs = np.asarray(state["shadow_coefs"], dtype=np.float64)
    m = freqs.shape[0]
    phase = freqs[:, 0] * rx[0] + freqs[:, 1] * rx[1]  # w_m . l, [M]
    return coefs[:, :m] @ np.cos(phase) + coefs[:, m:] @ np.sin(phase)


def g2u_gains_db(
    cfg: dict, state: dict, rx: np.ndarray, fading, shadowing: bool = True
) -> np.ndarray:
    """|h_{q,i}|^2 in dB (3) of every GU q to a receiver at rx (altitude H): path loss at the 3-D
    distance + shadowing + Rician fading. -> [Q].

    ``fading`` [Q, 2] the injected normals, or None for the expected channel E|h~|^2 = 1 [I-12];
    ``shadowing`` False leaves S_q out (the EA-UAV's prediction, [I-12]).
    """
    gu = np.asarray(state["gu_pos"], dtype=np.float64)
    shadow = shadowing_db(state, rx) if shadowing else np.zeros(gu.shape[0])
    gain = np.zeros(gu.shape[0])
    for q in range(gu.shape[0]):
        d2 = (gu[q, 0] - rx[0]) ** 2 + (gu[q, 1] - rx[1]) ** 2 + cfg["altitude"] ** 2
        gain[q] = large_scale_gain_db(d2, cfg["ref_gain_db"], cfg["alpha_g2u"]) + shadow[q]
        if fading is not None:
            gain[q] += 10.0 * math.log10(
                rician_power(fading[q, 0], fading[q, 1], cfg["rician_k_db"])
            )
    return gain


def los_gain_db(cfg: dict, a: np.ndarray, b: np.ndarray, height_diff: float) -> float:
    """U2U / U2B / jammer->EA LoS gain (paper: "U2U dominated by LoS"), 3-D distance."""
    d2 = (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + height_diff**2
    return large_scale_gain_db(d2, cfg["ref_gain_db"], cfg["alpha_u2u"])


def bs_position(cfg: dict) -> np.ndarray:
    return np.array([cfg["bs_x"], cfg["bs_y"]], dtype=np.float64)


def slot_channels(cfg: dict, state: dict, uav_pos: np.ndarray, ea_pos: np.ndarray, exo) -> dict:
    """Linear power gains of the slot at the new positions.

    g2u [Q, Z] GU q -> LE-UAV z; g2e [Q] GU q -> EA-UAV; u2f [Z, F] UAV z -> node f (f = 0 the BS,
    f >= 1 UAV f-1; the diagonal z -> z is unused, left 0); u2e [Z] UAV z -> EA-UAV (also the
    jamming link of (7)). ``exo`` None gives the EA-UAV's predicted channels [I-12]: expected
    fading |h~|^2 = 1 and (unless EA_KNOWS_SHADOWING) no shadowing.
    Also g2u_db [Q, Z], the same G2U gains in dB.
    """
    q_count, z_count = cfg["num_gus"], cfg["num_uavs"]
    bs = bs_position(cfg)
    shadow = exo is not None or EA_KNOWS_SHADOWING
    g2u_db = np.zeros((q_count, z_count))
    for z in range(z_count):
        fad = None if exo is None else np.asarray(exo["fading_uav"], dtype=np.float64)[:, z]
        g2u_db[:, z] = g2u_gains_db(cfg, state, uav_pos[z], fad, shadow)
    fad = None if exo is None else np.asarray(exo["fading_ea"], dtype=np.float64)
    g2e_db = g2u_gains_db(cfg, state, ea_pos, fad, shadow)
    u2f_db = np.full((z_count, z_count + 1), -np.inf)
    u2e_db = np.zeros(z_count)
    for z in range(z_count):
        u2f_db[z, 0] = los_gain_db(cfg, uav_pos[z], bs, cfg["altitude"] - cfg["bs_height"])
        for other in range(z_count):
            if other != z:
                u2f_db[z, other + 1] = los_gain_db(cfg, uav_pos[z], uav_pos[other], 0.0)
        u2e_db[z] = los_gain_db(cfg, uav_pos[z], ea_pos, 0.0)
    return {
        "g2u_db": g2u_db,
        "g2u": db_to_linear(g2u_db),
        "g2e": db_to_linear(g2e_db),
        "u2f": db_to_linear(u2f_db),
        "u2e": db_to_linear(u2e_db),
    }


def eavesdropper_links(
    cfg: dict, state: dict, uav_pos: np.ndarray, ea_pos: np.ndarray, exo
) -> dict:
    """Only the EA-UAV's links (g2e [Q], u2e [Z]) at ``ea_pos``; ``exo`` None = its prediction."""
    z_count = cfg["num_uavs"]
    fad = None if exo is None else np.asarray(exo["fading_ea"], dtype=np.float64)
    g2e_db = g2u_gains_db(cfg, state, ea_pos, fad, exo is not None or EA_KNOWS_SHADOWING)
    u2e_db = np.array([los_gain_db(cfg, uav_pos[z], ea_pos, 0.0) for z in range(z_count)])
    return {"g2e": db_to_linear(g2e_db), "u2e": db_to_linear(u2e_db)}


# ----------------------------------------------------------------------------------------------
# the action: constraints (1)-(3), [I-3], [I-11]
# ----------------------------------------------------------------------------------------------


def jamming_modes(cfg: dict, mode: np.ndarray) -> np.ndarray:
    """Psi(t) = {psi_z} under the jamming scheme (Sec. III-B). -> [Z] 0/1."""
    z_count = cfg["num_uavs"]
    scheme = int(cfg["jam_scheme"])
    psi = np.zeros(z_count)
    for z in range(z_count):
        if scheme == 0:  # mode switching: the agent chooses
            psi[z] = 1.0 if int(mode[z]) > 0 else 0.0
        elif scheme == 1:  # one fixed jammer
            psi[z] = 1.0 if z == int(cfg["fixed_jammer"]) else 0.0
        else:  # no jamming
            psi[z] = 0.0
    return psi


def decode_action(cfg: dict, action: dict) -> dict:
    """Requested steps, psi [Z], X = x [Q, Z] and Phi = phi [Z, F] satisfying (1)-(3).

    (1): the categorical encodings give each GU <= 1 UAV and each UAV <= 1 next hop.
    (3) read as [I-3]: a jamming UAV serves no GU, forwards nothing and receives no relayed data;
    a next hop that jams this slot is replaced by the BS [I-11].
    """
    q_count, z_count = cfg["num_gus"], cfg["num_uavs"]
    move = np.clip(np.asarray(action["move"], dtype=np.float64), -1.0, 1.0)
    step = move * cfg["v_max"] * cfg["t_fly"]
    psi = jamming_modes(cfg, np.asarray(action["mode"]))
    x = np.zeros((q_count, z_count))
    if "schedule" in action:  # [I-24]: UAV z serves GU k-1; a GU picked twice: the first UAV
        for z in range(z_count):
            k = int(np.clip(int(action["schedule"][z]), 0, q_count))
            if k >= 1 and psi[z] == 0.0 and x[k - 1].sum() == 0.0:
                x[k - 1, z] = 1.0
    else:
        for q in range(q_count):
            k = int(np.clip(int(action["assoc"][q]), 0, z_count))
            if k >= 1 and psi[k - 1] == 0.0:
                x[q, k - 1] = 1.0
    phi = np.zeros((z_count, z_count + 1))
    for z in range(z_count):
        if psi[z] == 1.0:
            continue  # a jammer does nothing else (3)
        k = int(np.clip(int(action["next_hop"][z]), 0, z_count - 1))
        if k == 0:
            f = 0  # the BS
        else:
            others = [u for u in range(z_count) if u != z]
            f = others[k - 1] + 1  # the k-th other UAV, as a node of F
        if f >= 1 and psi[f - 1] == 1.0:
            f = 0  # [I-11]
        phi[z, f] = 1.0
    return {"step": step, "psi": psi, "x": x, "phi": phi}


# ----------------------------------------------------------------------------------------------
# flying sub-slot: (2a), (2b), penalties r_f, r_v of (18)
# ----------------------------------------------------------------------------------------------


def clip_to_area(cfg: dict, pos: np.ndarray) -> np.ndarray:
    return np.clip(pos, 0.0, cfg["area_size"])


def fly_le_uavs(cfg: dict, uav_pos: np.ndarray, step: np.ndarray) -> tuple[np.ndarray, float]:
    """(2b): fly the requested step, shortened to t_f v_m; stay in the area. r_v of (18) [I-8]."""
    max_step = cfg["v_max"] * cfg["t_fly"]
    new = np.zeros_like(uav_pos)
    r_v = 0.0
    for z in range(uav_pos.shape[0]):
        s = step[z].copy()
        norm2 = s[0] ** 2 + s[1] ** 2
        if norm2 > max_step**2 * (1.0 + SPEED_TOL):
            r_v += 1.0  # the REQUESTED step speeds
        norm = math.sqrt(norm2)
        if norm > max_step:
            s = s * (max_step / norm)
        new[z] = clip_to_area(cfg, uav_pos[z] + s)
    return new, r_v


def collision_penalty(cfg: dict, uav_pos: np.ndarray) -> float:
    """r_f of (18): unordered LE pairs closer than d_m (2a) [I-7]."""
    r_f = 0.0
    z_count = uav_pos.shape[0]
    for a in range(z_count):
        for b in range(a + 1, z_count):
            d2 = np.sum((uav_pos[a] - uav_pos[b]) ** 2)
            if d2 < cfg["d_min"] ** 2:
                r_f += 1.0
    return r_f


# ----------------------------------------------------------------------------------------------
# the slot's transmissions: (4)-(15)
# ----------------------------------------------------------------------------------------------


def serving_uav(x: np.ndarray, q: int) -> int:
    """The UAV z with x_{q,z} = 1, or -1 (idle GU)."""
    for z in range(x.shape[1]):
        if x[q, z] > 0:
            return z
    return -1


def next_hop_node(phi: np.ndarray, z: int) -> int:
    """The node f with phi_{z,f} = 1, or -1 (a jammer)."""
    for f in range(phi.shape[1]):
        if phi[z, f] > 0:
            return f
    return -1


def gu_uav_rates(cfg: dict, x: np.ndarray, active_gu: np.ndarray, g2u: np.ndarray) -> np.ndarray:
    """R_{q,z} (4) with the co-channel interference I_{q,z} (5). -> [Q, Z] Mbit/s.

    Silent GUs (empty queue) neither transmit nor interfere [I-4]; their rate is 0.
    """
    q_count, z_count = g2u.shape
    p_q = dbm_to_watt(cfg["gu_power_dbm"])
    noise = dbm_to_watt(cfg["noise_dbm"])
    rate = np.zeros((q_count, z_count))
    for q in range(q_count):
        for z in range(z_count):
            if x[q, z] == 0.0 or not active_gu[q]:
                continue
            co_channel = (x[:, z] > 0) & active_gu  # the GUs p scheduled to the same UAV z
            co_channel[q] = False  # p != q
            interference = p_q * float(np.sum(g2u[co_channel, z]))  # I_{q,z} (5)
            rate[q, z] = shannon_rate_mbps(
                p_q * g2u[q, z] / (noise + interference), cfg["bandwidth_hz"]
            )
    return rate


def jamming_interference(cfg: dict, psi: np.ndarray, u2e: np.ndarray, z: int) -> float:
    """G_{q,e} (7) / G_{z,e} (10): jammers j != z hit the EA-UAV on every channel [I-2]."""
    p_j = dbm_to_watt(cfg["jamming_power_dbm"])
    return sum(psi[j] * p_j * u2e[j] for j in range(psi.shape[0]) if j != z)


def eavesdropper_gu_rates(cfg, x, active_gu, psi, g2e, u2e) -> np.ndarray:
    """R_{q,e} (6): the EA-UAV on the channel of q's UAV z: I_{q,e} over the GUs sharing z [I-2],
    plus the jamming G_{q,e} (7). -> [Q] Mbit/s (0 for idle or silent GUs)."""
    q_count = x.shape[0]
    p_q = dbm_to_watt(cfg["gu_power_dbm"])
    noise = dbm_to_watt(cfg["noise_dbm"])
    rate = np.zeros(q_count)
    for q in range(q_count):
        z = serving_uav(x, q)
        if z < 0 or not active_gu[q]:
            continue
        co_channel = (x[:, z] > 0) & active_gu  # the GUs sharing q's UAV z [I-2]
        co_channel[q] = False
        interference = p_q * float(np.sum(g2e[co_channel]))  # I_{q,e}
        jam = jamming_interference(cfg, psi, u2e, z)
        rate[q] = shannon_rate_mbps(
            p_q * g2e[q] / (noise + interference + jam), cfg["bandwidth_hz"]
        )
    return rate


def u2u_rates(cfg: dict, phi: np.ndarray, active_uav: np.ndarray, u2f: np.ndarray) -> np.ndarray:
    """S_{z,f} (9) with I_{z,f} over the UAVs sending to the same receiver f. -> [Z, F] Mbit/s."""
    z_count, f_count = phi.shape
    p_z = dbm_to_watt(cfg["uav_power_dbm"])
    noise = dbm_to_watt(cfg["noise_dbm"])
    rate = np.zeros((z_count, f_count))
    for z in range(z_count):
        for f in range(f_count):
            if phi[z, f] == 0.0 or not active_uav[z]:
                continue
            interference = 0.0
            for other in range(z_count):
                if other != z and phi[other, f] > 0 and active_uav[other]:
                    interference += p_z * u2f[other, f]
            rate[z, f] = shannon_rate_mbps(
                p_z * u2f[z, f] / (noise + interference), cfg["bandwidth_hz"]
            )
    return rate


def eavesdropper_u2u_rates(cfg, phi, active_uav, psi, u2e) -> np.ndarray:
    """S_{z,e} (10): I_{z,e} over the UAVs sharing z's next hop [I-2], G_{z,e} as (7). -> [Z]."""
    z_count = phi.shape[0]
    p_z = dbm_to_watt(cfg["uav_power_dbm"])
    noise = dbm_to_watt(cfg["noise_dbm"])
    rate = np.zeros(z_count)
    for z in range(z_count):
        f = next_hop_node(phi, z)
        if f < 0 or not active_uav[z]:
            continue
        interference = 0.0
        for other in range(z_count):
            if other != z and phi[other, f] > 0 and active_uav[other]:
                interference += p_z * u2e[other]
        jam = jamming_interference(cfg, psi, u2e, z)
        rate[z] = shannon_rate_mbps(
            p_z * u2e[z] / (noise + interference + jam), cfg["bandwidth_hz"]
        )
    return rate


def leaked(sent: float, rate: float, rate_e: float) -> float:
    """Bits intercepted of a transmission [I-5]: tau min(R_e, R), tau = sent / R."""
    if sent <= 0.0 or rate <= 0.0:
        return 0.0
    return (sent / rate) * min(rate_e, rate)


def leader_side(cfg: dict, queue, buffer, dec: dict, g2u: np.ndarray, u2f: np.ndarray) -> dict:
    """What the LE side does in t_c and t_r; it does not depend on where the EA-UAV is [I-12].

    collection (4)-(5), [I-4]: GU q sends min(W_q, t_c R_{q,z});
    forwarding (9), [I-3], [I-4]: UAV z sends min(D_z + collected_z, t_r S_{z,f}); data relayed
    in during t_r is forwarded from the next slot on.
    """
    x, phi = dec["x"], dec["phi"]
    q_count, z_count = x.shape
    queue = np.asarray(queue, dtype=np.float64)
    buffer = np.asarray(buffer, dtype=np.float64)
    active_gu = np.array([queue[q] > 0 and serving_uav(x, q) >= 0 for q in range(q_count)])
    rate_gu = gu_uav_rates(cfg, x, active_gu, g2u)
    collected = np.zeros((q_count, z_count))
    for q in range(q_count):
        z = serving_uav(x, q)
        if z >= 0 and active_gu[q]:
            collected[q, z] = min(queue[q], cfg["t_collect"] * rate_gu[q, z])
    available = buffer + collected.sum(axis=0)
    active_uav = np.array([available[z] > 0 and next_hop_node(phi, z) >= 0 for z in range(z_count)])
    rate_uu = u2u_rates(cfg, phi, active_uav, u2f)
    sent = np.zeros(z_count)
    for z in range(z_count):
        f = next_hop_node(phi, z)
        if f >= 0 and active_uav[z]:
            sent[z] = min(available[z], cfg["t_relay"] * rate_uu[z, f])
    relayed_in = np.zeros(z_count)
    for z in range(z_count):
        for other in range(z_count):
            if other != z and phi[other, z + 1] > 0:
                relayed_in[z] += sent[other]
    return {
        "active_gu": active_gu,
        "active_uav": active_uav,
        "rate_gu": rate_gu,
        "collected": collected,
        "available": available,
        "rate_uu": rate_uu,
        "sent": sent,
        "relayed_in": relayed_in,
    }


def eavesdropper_side(cfg: dict, plan: dict, dec: dict, g2e: np.ndarray, u2e: np.ndarray) -> dict:
    """R_{q,e} (6)-(7), S_{z,e} (10), the leaked bits [I-5] and E(t) (11) with t_r for the U2U
    term [I-6], given the LE side's ``plan``."""
    x, phi, psi = dec["x"], dec["phi"], dec["psi"]
    q_count, z_count = x.shape
    rate_gu_e = eavesdropper_gu_rates(cfg, x, plan["active_gu"], psi, g2e, u2e)
    rate_uu_e = eavesdropper_u2u_rates(cfg, phi, plan["active_uav"], psi, u2e)
    leak_gu = np.zeros(q_count)
    for q in range(q_count):
        z = serving_uav(x, q)
        if z >= 0:
            leak_gu[q] = leaked(plan["collected"][q, z], plan["rate_gu"][q, z], rate_gu_e[q])
    leak_uav = np.zeros(z_count)
    for z in range(z_count):
        f = next_hop_node(phi, z)
        if f >= 0:
            leak_uav[z] = leaked(plan["sent"][z], plan["rate_uu"][z, f], rate_uu_e[z])
    eavesdropped = float(leak_gu.sum() + leak_uav.sum())  # E(t) (11)
    return {
        "rate_gu_e": rate_gu_e,
        "rate_uu_e": rate_uu_e,
        "leak_gu": leak_gu,
        "leak_uav": leak_uav,
        "eavesdropped": eavesdropped,
    }


def gu_queue_update(queue, collected: np.ndarray, arrivals) -> np.ndarray:
    """W_q(t+1) = [W_q(t) - sum_z t_c R_{q,z}]^+ + d_q (12), with the bits actually sent [I-4]."""
    queue = np.asarray(queue, dtype=np.float64)
    arrivals = np.asarray(arrivals, dtype=np.float64)
    return np.array(
        [max(queue[q] - collected[q].sum(), 0.0) + arrivals[q] for q in range(queue.shape[0])]
    )


def served_age(since_served, collected: np.ndarray) -> np.ndarray:
    """Slots since each GU was last served [I-25]: 0 where any UAV collected from it this slot."""
    since = np.asarray(since_served, dtype=np.float64)
    return np.array(
        [0.0 if collected[q].sum() > 0 else since[q] + 1.0 for q in range(since.shape[0])]
    )


def uav_buffer_update(cfg: dict, plan: dict) -> tuple[np.ndarray, np.ndarray]:
    """D_z(t+1) (13) with the outflow over F \\ {z} (BS included) [I-3], capped at D_x. -> (D, dropped)."""
    z_count = plan["sent"].shape[0]
    buffer = np.zeros(z_count)
    dropped = np.zeros(z_count)
    for z in range(z_count):
        total = plan["available"][z] - plan["sent"][z] + plan["relayed_in"][z]
        buffer[z] = min(total, cfg["uav_buffer_mbit"])
        dropped[z] = max(total - cfg["uav_buffer_mbit"], 0.0)
    return buffer, dropped


def bs_throughput(plan: dict, phi: np.ndarray) -> float:
    """u(t) = sum_z t_r S_{z,0} (14), the bits actually delivered to the BS [I-4]."""
    return float(sum(plan["sent"][z] for z in range(phi.shape[0]) if phi[z, 0] > 0))


def secure_throughput(cfg: dict, u: float, eavesdropped: float) -> float:
    """U(t) = u(t) - lambda E(t) (15)."""
    return u - cfg["lam"] * eavesdropped


def leader_reward(cfg: dict, secure: float, r_f: float, r_v: float) -> float:
    """r_c = U - mu_1 r_f - mu_2 r_v (18)."""
    return secure - cfg["mu1"] * r_f - cfg["mu2"] * r_v


def follower_penalty(cfg: dict, ea_new, uav_pos, speeding: float = 0.0) -> float:
    """The EA-UAV's safety term p_e of (20) [I-9]: mu_1 #(LE-UAVs within d_m) + mu_2 I(speeding).

    [I-9]: speeding is judged on the REQUESTED move, as r_v [I-8]. Every follower of this
    reference (static, patrol, follow_nearest, best_response) moves at most t_f v_m by
    construction, so ``speeding`` is 0 for them; only a learned follower could request more.
    """
    close = sum(
        1.0
        for z in range(uav_pos.shape[0])
        if np.sum((uav_pos[z] - ea_new) ** 2) < cfg["d_min"] ** 2
    )
    return cfg["mu1"] * close + cfg["mu2"] * float(speeding)


def follower_reward(cfg: dict, eavesdropped: float, p_e: float) -> float:
    """r_e = E - mu_e p_e (19) [I-9]."""
    return eavesdropped - cfg["mu_e"] * p_e


# ----------------------------------------------------------------------------------------------
# traffic [I-10]
# ----------------------------------------------------------------------------------------------


def arrival_rate(cfg: dict, state: dict, time: float) -> np.ndarray:
    """lambda_q(t) = base + peak sum_h exp(-|k_q - c_h(t)|^2 / 2r^2), packets per slot. -> [Q]."""
    hot = np.asarray(state["hotspots"], dtype=np.float64)
    gu = np.asarray(state["gu_pos"], dtype=np.float64)
    w = 0.5 * (1.0 - math.cos(2.0 * math.pi * time / cfg["hotspot_period"]))
    centres = (1.0 - w) * hot[0] + w * hot[1]
    rate = np.zeros(gu.shape[0])
    for q in range(gu.shape[0]):
        bump = sum(
            math.exp(-np.sum((gu[q] - c) ** 2) / (2.0 * cfg["hotspot_radius_m"] ** 2))
            for c in centres
        )
        rate[q] = cfg["base_rate"] + cfg["hotspot_rate"] * bump
    return rate


# ----------------------------------------------------------------------------------------------
# the EA-UAV: followers, best response (17) [I-12]
# ----------------------------------------------------------------------------------------------


def limit_step(cfg: dict, ea_pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Move towards ``target`` by at most t_f v_m (2b), then clip to the area."""
    max_step = cfg["v_max"] * cfg["t_fly"]
    step = target - ea_pos
    norm = math.sqrt(step[0] ** 2 + step[1] ** 2)
    if norm > max_step:
        step = step * (max_step / norm)
    return clip_to_area(cfg, ea_pos + step)


def patrol_target(cfg: dict, time: float) -> np.ndarray:
    centre = 0.5 * cfg["area_size"] * np.ones(2)
    omega = cfg["v_max"] * cfg["t_fly"] / max(cfg["patrol_radius_m"], 1.0)
    th = omega * (time + 1.0)
    return centre + cfg["patrol_radius_m"] * np.array([math.cos(th), math.sin(th)])


def follow_nearest_target(cfg: dict, ea_pos: np.ndarray, uav_pos: np.ndarray) -> np.ndarray:
    """2 d_m short of the nearest LE-UAV (after the LE move), on the line from the EA-UAV."""
    d = [math.sqrt(np.sum((uav_pos[z] - ea_pos) ** 2)) for z in range(uav_pos.shape[0])]
    i = int(np.argmin(d))
    diff = uav_pos[i] - ea_pos
    return uav_pos[i] - diff * 2.0 * cfg["d_min"] / max(d[i], 1e-9)


def polar_offsets(rings: int, angles: int) -> np.ndarray:
    """Stay, then rings i = 1..R x angles j: radius i/R, angle 2 pi (j + 0.5 ((i-1) mod 2)) / A."""
    pts = [(0.0, 0.0)]
    for i in range(1, rings + 1):
        for j in range(angles):
            ang = 2.0 * math.pi * (j + 0.5 * ((i - 1) % 2)) / angles
            pts.append((i / rings * math.cos(ang), i / rings * math.sin(ang)))
    return np.array(pts)


def coarse_candidates(cfg: dict, ea_pos: np.ndarray) -> np.ndarray:
    max_step = cfg["v_max"] * cfg["t_fly"]
    offs = polar_offsets(int(cfg["ea_rings"]), int(cfg["ea_angles"]))
    return np.array([clip_to_area(cfg, ea_pos + max_step * o) for o in offs])


def fine_candidates(cfg: dict, ea_pos: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A ring of radius t_f v_m / (2R) around ``centre``, projected onto the reachable disk."""
    max_step = cfg["v_max"] * cfg["t_fly"]
    rings, angles = int(cfg["ea_rings"]), int(cfg["ea_angles"])
    out = []
    for j in range(angles):
        ang = 2.0 * math.pi * j / angles
        p = centre + (0.5 * max_step / rings) * np.array([math.cos(ang), math.sin(ang)])
        off = p - ea_pos
        norm = math.sqrt(off[0] ** 2 + off[1] ** 2)
        if norm > max_step:
            p = ea_pos + off * (max_step / norm)
        out.append(clip_to_area(cfg, p))
    return np.array(out)


def expected_plan(cfg: dict, state: dict, uav_pos: np.ndarray, dec: dict) -> dict:
    """The LE side of the slot as the EA-UAV predicts it [I-12]: path loss from the known
    positions, E|h~|^2 = 1, no shadowing (the hidden world is hidden from it too)."""
    ch = slot_channels(cfg, state, uav_pos, uav_pos[0] * 0.0, None)
    return leader_side(cfg, state["queue"], state["buffer"], dec, ch["g2u"], ch["u2f"])


def expected_eavesdropping(cfg, state, uav_pos, dec, plan, candidate) -> float:
    """E[E(t)] (17) at one candidate EA position: only the EA-UAV's links change [I-12]."""
    links = eavesdropper_links(cfg, state, uav_pos, np.asarray(candidate, dtype=np.float64), None)
    return eavesdropper_side(cfg, plan, dec, links["g2e"], links["u2e"])["eavesdropped"]


def unsafe_count(cfg: dict, uav_pos: np.ndarray, candidate: np.ndarray) -> int:
    """LE-UAVs closer than d_m to ``candidate`` (2a)."""
    return sum(
        1
        for z in range(uav_pos.shape[0])
        if np.sum((uav_pos[z] - candidate) ** 2) < cfg["d_min"] ** 2
    )


def candidate_score(cfg, state, uav_pos, dec, plan, candidate) -> float:
    """Expected E minus 1e9 per LE-UAV within d_m (2a) [I-12]."""
    candidate = np.asarray(candidate, dtype=np.float64)
    expected = expected_eavesdropping(cfg, state, uav_pos, dec, plan, candidate)
    return expected - UNSAFE_PENALTY * unsafe_count(cfg, uav_pos, candidate)


def reference_best_response_scores(
    cfg: dict, state: dict, action: dict, uav_pos: np.ndarray
) -> dict:
    """The best response (17) of the EA-UAV at ``state['ea_pos']`` to the LE-UAVs at their NEW
    positions ``uav_pos`` with the decoded ``action``, with every candidate and score [I-12].

    -> {coarse [C, 2], coarse_expected [C], coarse_scores [C], best_coarse, fine [A, 2],
        fine_expected [A], fine_scores [A], choice [2], choice_score, plan, dec}
    """
    cfg = dict(cfg)
    dec = decode_action(cfg, action)
    ea_pos = np.asarray(state["ea_pos"], dtype=np.float64)
    uav_pos = np.asarray(uav_pos, dtype=np.float64)
    plan = expected_plan(cfg, state, uav_pos, dec)
    coarse = coarse_candidates(cfg, ea_pos)
    coarse_expected = np.array(
        [expected_eavesdropping(cfg, state, uav_pos, dec, plan, c) for c in coarse]
    )
    coarse_scores = coarse_expected - UNSAFE_PENALTY * np.array(
        [unsafe_count(cfg, uav_pos, c) for c in coarse]
    )
    best = int(np.argmax(coarse_scores))
    choice, choice_score = coarse[best], coarse_scores[best]
    fine = fine_candidates(cfg, ea_pos, coarse[best])
    fine_expected = np.array(
        [expected_eavesdropping(cfg, state, uav_pos, dec, plan, c) for c in fine]
    )
    fine_scores = fine_expected - UNSAFE_PENALTY * np.array(
        [unsafe_count(cfg, uav_pos, c) for c in fine]
    )
    if bool(cfg["ea_refine"]) and fine_scores.max() > choice_score:
        choice, choice_score = fine[int(np.argmax(fine_scores))], fine_scores.max()
    return {
        "coarse": coarse,
        "coarse_expected": coarse_expected,
        "coarse_scores": coarse_scores,
        "best_coarse": best,
        "fine": fine,
        "fine_expected": fine_expected,
        "fine_scores": fine_scores,
        "choice": choice,
        "choice_score": float(choice_score),
        "plan": plan,
        "dec": dec,
    }


def move_eavesdropper(cfg: dict, state: dict, action: dict, uav_pos: np.ndarray):
    """The follower's move after the LE-UAVs committed (Stackelberg order). -> (ea_pos', details)."""
    ea_pos = np.asarray(state["ea_pos"], dtype=np.float64)
    kind = cfg["follower"]
    if kind == "static":
        return ea_pos.copy(), {}
    if kind == "patrol":
        return limit_step(cfg, ea_pos, patrol_target(cfg, float(state["time"]))), {}
    if kind == "follow_nearest":
        return limit_step(cfg, ea_pos, follow_nearest_target(cfg, ea_pos, uav_pos)), {}
    if kind == "best_response":
        br = reference_best_response_scores(cfg, state, action, uav_pos)
        return br["choice"].copy(), br
    raise ValueError(f"the reference has no follower {kind!r}")


# ----------------------------------------------------------------------------------------------
# one slot
# ----------------------------------------------------------------------------------------------


def reference_step(cfg_numbers: dict, state: dict, action: dict, exo: dict, ea_pos_override=None):
    """One slot t -> t+1, in the order of docs/MODEL.md Sec. 1. -> (new_state, extras, details).

    ``ea_pos_override``: the EA-UAV's new position to use instead of the follower's (the parity
    test passes the JAX best response here, whose argmax may flip between near-tied candidates).
    """
    cfg = dict(cfg_numbers)
    dec = decode_action(cfg, action)  # 1. (1)-(3)
    uav_pos, r_v = fly_le_uavs(
        cfg, np.asarray(state["uav_pos"], dtype=np.float64), dec["step"]
    )  # 2. (2b)
    r_f = collision_penalty(cfg, uav_pos)  # (2a)
    if ea_pos_override is None:  # 3. the follower
        ea_pos, follower_details = move_eavesdropper(cfg, state, action, uav_pos)
    else:
        ea_pos, follower_details = np.asarray(ea_pos_override, dtype=np.float64), {}
    ch = slot_channels(cfg, state, uav_pos, ea_pos, exo)  # 4. (3)
    plan = leader_side(cfg, state["queue"], state["buffer"], dec, ch["g2u"], ch["u2f"])  # 5.-6.
    eve = eavesdropper_side(cfg, plan, dec, ch["g2e"], ch["u2e"])
    queue = gu_queue_update(state["queue"], plan["collected"], exo["arrivals"])  # 7. (12)
    buffer, dropped = uav_buffer_update(cfg, plan)  # (13)
    u = bs_throughput(plan, dec["phi"])  # 8. (14)
    big_e = eve["eavesdropped"]  # (11)
    big_u = secure_throughput(cfg, u, big_e)  # (15)
    reward = leader_reward(cfg, big_u, r_f, r_v)  # (18)
    p_e = follower_penalty(cfg, ea_pos, uav_pos, speeding=0.0)  # (20), [I-9]
    ea_reward = follower_reward(cfg, big_e, p_e)  # (19)
    new_state = {
        "time": float(state["time"]) + 1.0,
        "uav_pos": uav_pos,
        "ea_pos": ea_pos,
        "queue": queue,
        "buffer": buffer,
        "g2u_db": ch["g2u_db"],
        "rate_gu_e": eve["rate_gu_e"],
        "rate_uu_e": eve["rate_uu_e"],
        "since_served": served_age(state["since_served"], plan["collected"]),
    }
    extras = {
        "throughput": u,
        "eavesdropped": big_e,
        "secure_throughput": big_u,
        "generated": float(np.sum(np.asarray(exo["arrivals"], dtype=np.float64))),
        "collected": float(plan["collected"].sum()),
        "delivered": u,
        "dropped": float(dropped.sum()),
        "queued": float(queue.sum()),
        "buffered": float(buffer.sum()),
        "penalty_collision": r_f,
        "penalty_speed": r_v,
        "reward": reward,
        "ea_reward": ea_reward,
    }
    outcome = {  # the SlotOutcome fields
        "rate_gu": plan["rate_gu"],
        "rate_gu_e": eve["rate_gu_e"],
        "rate_uu": plan["rate_uu"],
        "rate_uu_e": eve["rate_uu_e"],
        "collected": plan["collected"],
        "sent": plan["sent"],
        "relayed_in": plan["relayed_in"],
        "leak_gu": eve["leak_gu"],
        "leak_uav": eve["leak_uav"],
        "queue": queue,
        "buffer": buffer,
        "dropped": dropped,
        "throughput": u,
        "eavesdropped": big_e,
        "secure_throughput": big_u,
    }
    details = {
        "decoded": dec,
        "channels": ch,
        "plan": plan,
        "outcome": outcome,
        "p_e": p_e,
        "follower": follower_details,
    }
    return new_state, extras, details
