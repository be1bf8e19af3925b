"""Tests of jaxdt.twin.buffer, the fusion mechanism (21)-(22), against a plain-Python reference.

Every test shares one shape (C = 8 slots, Z = 3 reporters, payload = one id per sample)
so `insert` compiles once; single-UAV cases use report_mask. Property tests run a whole
sequence of inserts in one jitted scan and compare every step with the reference.
"""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxdt.twin import buffer as fb

C, Z, STEPS = 8, 3, 10
EXAMPLE = {"id": jnp.zeros((), jnp.float32)}


def empty():
    return fb.FusionBuffer.empty(C, EXAMPLE)


def ids(z_ids):
    return {"id": jnp.asarray(z_ids, jnp.float32)}


def put(buf, pos, time, z_ids, delta=1.0, window=100, mask=(True, True, True)):
    return fb.insert(
        buf, jnp.asarray(pos, jnp.float32), time, ids(z_ids), delta, window, jnp.asarray(mask)
    )


def only(z):
    return tuple(i == z for i in range(Z))


def stored(buf):
    """The valid samples as a sorted list of (id, time, uav, x, y)."""
    v = np.asarray(buf.valid)
    rows = zip(
        np.asarray(buf.payload["id"])[v],
        np.asarray(buf.time)[v],
        np.asarray(buf.uav)[v],
        *np.asarray(buf.pos)[v].T,
        strict=True,
    )
    return sorted((float(i), int(t), int(u), float(x), float(y)) for i, t, u, x, y in rows)


def ids_of(buf):
    return [s[0] for s in stored(buf)]


# --- the plain-Python reference: M_t as a list of dicts in insertion order ---------------


def ref_insert(store, pos, time, z_ids, delta, window, mask, capacity=C):
    store = [s for s in store if time - s["time"] < window]
    for z in range(len(pos)):
        if not mask[z]:
            continue
        p = pos[z]
        store = [
            s for s in store if (s["pos"][0] - p[0]) ** 2 + (s["pos"][1] - p[1]) ** 2 > delta**2
        ]
        if len(store) == capacity:
            # oldest: smallest time, then earliest insertion (= list position)
            del store[min(range(len(store)), key=lambda i: (store[i]["time"], i))]
        store.append({"pos": (float(p[0]), float(p[1])), "time": time, "uav": z, "id": z_ids[z]})
    return store


def ref_stored(store):
    return sorted((float(s["id"]), s["time"], s["uav"], *s["pos"]) for s in store)


# --- unit tests of the semantics ---------------------------------------------------------


def test_empty():
    buf = empty()
    assert int(fb.count(buf)) == 0
    assert int(fb.oldest(buf)) == -1 and int(fb.newest(buf)) == -1
    assert buf.capacity == C


def test_append_when_nothing_nearby():
    buf = put(empty(), [[0, 0], [5, 0], [10, 0]], 0, [1, 2, 3])
    buf = put(buf, [[0, 2], [5, 2], [10, 2]], 1, [4, 5, 6])  # 2 > delta = 1: all appended
    assert ids_of(buf) == [1, 2, 3, 4, 5, 6]
    assert int(fb.count(buf)) == 6


def test_replace_within_delta_min():
    buf = put(empty(), [[0, 0], [0.5, 3], [10, 0]], 0, [1, 2, 3])
    # UAV 0 at (0, 0.8) is within 1 of samples 1 only; UAV 2 at (0.5, 2.5) replaces 2
    buf = put(buf, [[0, 0.8], [20, 20], [0.5, 2.5]], 1, [4, 5, 6], mask=(True, False, True))
    assert ids_of(buf) == [3, 4, 6]
    # one report may replace several old samples at once
    buf = put(empty(), [[0, 0], [1, 0], [2, 0]], 0, [1, 2, 3], delta=0.5)
    buf = put(buf, [[1, 0], [0, 0], [0, 0]], 1, [4, 0, 0], delta=1.0, mask=only(0))
    assert ids_of(buf) == [4]


def test_boundary_exactly_at_delta_min():
    buf = put(empty(), [[0, 0], [10, 0], [20, 0]], 0, [1, 2, 3])
    # 3-4-5 triangle: distance exactly 5 = delta removes (<=); 5 > 4.999 keeps
    out = put(buf, [[3, 4], [0, 0], [0, 0]], 1, [4, 0, 0], delta=5.0, mask=only(0))
    assert ids_of(out) == [2, 3, 4]
    out = put(buf, [[3, 4], [0, 0], [0, 0]], 1, [4, 0, 0], delta=4.999, mask=only(0))
    assert ids_of(out) == [1, 2, 3, 4]
    # delta_min = 0 replaces only an exact revisit
    out = put(buf, [[10, 0], [20, 1e-3], [0, 0]], 1, [4, 5, 0], delta=0.0, mask=(True, True, False))
    assert ids_of(out) == [1, 3, 4, 5]


def test_window_eviction():
    buf = empty()
    for t in range(4):
        buf = put(buf, [[10.0 * t, 0], [0, 0], [0, 0]], t, [t, 0, 0], window=2, mask=only(0))
    # window = 2 keeps slots t and t-1: 3 - 1 >= 2 evicts slot 1
    assert ids_of(buf) == [2, 3]
    # eviction happens at the call's time even when nobody reports
    buf = put(buf, [[0, 0]] * 3, 4, [0, 0, 0], window=2, mask=(False,) * 3)
    assert ids_of(buf) == [3]
    buf = put(buf, [[0, 0]] * 3, 9, [0, 0, 0], window=2, mask=(False,) * 3)
    assert int(fb.count(buf)) == 0
    # window = 1: only the current slot survives
    buf = put(empty(), [[0, 0], [5, 0], [9, 0]], 0, [1, 2, 3], window=1)
    buf = put(buf, [[20, 0], [0, 0], [0, 0]], 1, [4, 0, 0], window=1, mask=only(0))
    assert ids_of(buf) == [4]


def test_full_buffer_evicts_oldest():
    buf = empty()
    # slots 0..3, two reports each at distinct places: 8 samples fill C = 8
    for t in range(4):
        buf = put(
            buf,
            [[t, 0], [t, 10], [0, 0]],
            t,
            [10 * t, 10 * t + 1, 0],
            delta=0.1,
            mask=(True, True, False),
        )
    assert int(fb.count(buf)) == C
    assert int(buf.payload["id"][fb.oldest(buf)]) == 0
    # full: the next sample evicts the oldest of slot 0, ties -> earliest inserted (UAV 0)
    buf = put(buf, [[50, 50], [0, 0], [0, 0]], 4, [40, 0, 0], delta=0.1, mask=only(0))
    assert ids_of(buf) == [1, 10, 11, 20, 21, 30, 31, 40]
    assert int(buf.payload["id"][fb.newest(buf)]) == 40
    buf = put(
        buf, [[60, 50], [70, 50], [0, 0]], 5, [50, 51, 0], delta=0.1, mask=(True, True, False)
    )
    assert ids_of(buf) == [11, 20, 21, 30, 31, 40, 50, 51]
    # a replacement frees a slot: nothing old is evicted
    buf = put(buf, [[2, 0], [0, 0], [0, 0]], 6, [60, 0, 0], delta=0.1, mask=only(0))
    assert ids_of(buf) == [11, 21, 30, 31, 40, 50, 51, 60]


def test_oldest_uses_time_not_insertion():
    # a report with an older time stamp inserted later is still the oldest
    buf = put(empty(), [[0, 0], [0, 0], [0, 0]], 5, [1, 0, 0], mask=only(0))
    buf = put(buf, [[9, 9], [0, 0], [0, 0]], 3, [2, 0, 0], mask=only(0))
    assert int(buf.payload["id"][fb.oldest(buf)]) == 2
    assert int(buf.payload["id"][fb.newest(buf)]) == 2


def test_report_mask():
    buf = put(empty(), [[0, 0], [5, 0], [10, 0]], 0, [1, 2, 3], mask=(True, False, True))
    assert ids_of(buf) == [1, 3]
    # a silent UAV removes nothing, even at a stored location
    buf = put(buf, [[0, 0], [10, 0], [20, 0]], 1, [4, 5, 6], mask=(False, False, True))
    assert ids_of(buf) == [1, 3, 6]
    assert [s[2] for s in stored(buf)] == [0, 2, 2]


def test_two_uavs_within_delta_min_in_the_same_slot():
    # UAV 1 (later in z order) replaces UAV 0's report of the same slot: same observations
    buf = put(empty(), [[0, 0], [0.5, 0], [5, 0]], 0, [1, 2, 3])
    assert ids_of(buf) == [2, 3]
    # a chain 0 ~ 1 ~ 2 (0 and 2 are 1.8 apart): applied in z order, 1 replaces 0, then 2
    # replaces 1, so only the last report survives
    buf = put(empty(), [[0, 0], [0.9, 0], [1.8, 0]], 0, [1, 2, 3])
    assert ids_of(buf) == [3]
    # the same chain in another order keeps both ends
    buf = put(empty(), [[0.9, 0], [0, 0], [1.8, 0]], 0, [1, 2, 3])
    assert ids_of(buf) == [2, 3]


def test_recompilation_guard_over_fill_levels():
    fn = jax.jit(chex.assert_max_traces(fb._insert, n=1))
    rng = np.random.default_rng(0)
    buf = empty()
    counts = set()
    for t in range(30):
        pos = jnp.asarray(rng.integers(0, 5, (Z, 2)), jnp.float32)
        buf = fn(
            buf,
            pos,
            t,
            ids(rng.random(Z)),
            rng.choice([0.0, 1.0, 2.0]),
            int(rng.integers(1, 6)),
            jnp.asarray(rng.random(Z) < 0.7),
        )
        counts.add(int(fb.count(buf)))
    assert len(counts) > 3  # it did run through several fill levels


def test_channel_sample_payload():
    q = 4
    cap = 16
    buf = fb.FusionBuffer.empty(cap, fb.ChannelSample.example(q, Z))
    rng = np.random.default_rng(1)
    uav = jnp.asarray([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])
    for t in range(3):
        gains = jnp.asarray(rng.normal(-80, 5, (q, Z)), jnp.float32)
        sample = fb.ChannelSample.from_slot(
            gains, jnp.ones((q, Z)) * t, jnp.array([t, 0.0]), uav + t, jnp.array([t + 1.0, 0.0])
        )
        chex.assert_shape([sample.gains_db, sample.collected], (Z, q))
        chex.assert_shape(sample.uav_positions, (Z, Z, 2))
        buf = fb.insert(buf, uav + 30 * t, t, sample, 10.0, 10)
    x, y, mask = fb.as_arrays(buf, lambda p: p.gains_db)
    chex.assert_shape(x, (cap, 2))
    chex.assert_shape(y, (cap, q))
    assert int(mask.sum()) == 3 * Z
    np.testing.assert_allclose(y[(buf.time == 2) & (buf.uav == 1)][0], gains[:, 1])
    xe, ye, me = fb.ea_arrays(buf)
    chex.assert_shape(xe, (cap, 2 + 2 * Z))
    assert int(me.sum()) == 3  # one EA transition per slot
    np.testing.assert_array_equal(np.sort(np.asarray(ye[me][:, 0])), [1, 2, 3])
    np.testing.assert_array_equal(np.asarray(buf.uav)[np.asarray(me)], 0)


def test_vmap_over_a_batch_of_buffers():
    batch = 4
    bufs = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), empty())
    rng = np.random.default_rng(2)
    pos = jnp.asarray(rng.integers(0, 4, (6, batch, Z, 2)), jnp.float32)
    delta = jnp.asarray([0.0, 1.0, 1.5, 3.0])  # per-buffer radius: params as data
    single = [empty() for _ in range(batch)]
    vinsert = jax.vmap(fb.insert, in_axes=(0, 0, None, 0, 0, None, None))
    for t in range(6):
        z_ids = jnp.asarray(100 * t + 10 * np.arange(batch)[:, None] + np.arange(Z), jnp.float32)
        bufs = vinsert(bufs, pos[t], t, ids(z_ids), delta, 4, None)
        single = [
            fb.insert(b, pos[t, i], t, ids(z_ids[i]), delta[i], 4) for i, b in enumerate(single)
        ]
    np.testing.assert_array_equal(fb.count(bufs), [int(fb.count(b)) for b in single])
    for i, b in enumerate(single):
        assert stored(jax.tree.map(lambda x, i=i: x[i], bufs)) == stored(b)


# --- property tests against the reference ------------------------------------------------


@jax.jit
def run_sequence(pos, times, z_ids, masks, delta, window):
    """STEPS inserts from empty in one scan. -> every step's buffer, leaves [STEPS, ...]."""

    def step(buf, xs):
        p, t, i, m = xs
        buf = fb._insert(buf, p, t, ids(i), delta, window, m)
        return buf, buf

    _, history = jax.lax.scan(step, empty(), (pos, times, z_ids, masks))
    return history


coords = st.integers(0, 4)  # a small integer grid: many collisions, exact distances
steps = st.lists(
    st.tuples(
        st.lists(st.tuples(coords, coords), min_size=Z, max_size=Z),
        st.integers(0, 2),  # time gap (0: another call in the same slot)
        st.lists(st.booleans(), min_size=Z, max_size=Z),
    ),
    min_size=STEPS,
    max_size=STEPS,
)


@settings(max_examples=100, deadline=None)
@given(steps, st.sampled_from([0.0, 1.0, 1.5, 2.0, 3.0]), st.integers(1, 5))
def test_matches_reference_and_invariants(seq, delta, window):
    pos = np.array([s[0] for s in seq], np.float32)  # [STEPS, Z, 2]
    times = np.cumsum([s[1] for s in seq]).astype(np.int32)
    masks = np.array([s[2] for s in seq])
    z_ids = np.arange(STEPS * Z, dtype=np.float32).reshape(STEPS, Z)
    history = run_sequence(pos, times, z_ids, masks, delta, window)

    store = []
    for k in range(STEPS):
        t = int(times[k])
        store = ref_insert(store, pos[k].tolist(), t, z_ids[k].tolist(), delta, window, masks[k])
        buf = jax.tree.map(lambda x, k=k: x[k], history)
        got = stored(buf)
        assert got == ref_stored(store)
        assert len(got) <= C
        arr = np.array([g[1:] for g in got]).reshape(-1, 4)  # (time, uav, x, y)
        # nothing older than the window
        assert np.all(t - arr[:, 0] < window)
        # fusion: no two stored samples within delta_min of each other
        d2 = ((arr[:, None, 2:] - arr[None, :, 2:]) ** 2).sum(-1)
        assert np.all(d2[~np.eye(len(arr), dtype=bool)] > delta**2)
        # after reporting at p, no sample of an earlier slot lies within delta_min of p
        for z in np.flatnonzero(masks[k]):
            near = ((arr[:, 2:] - pos[k, z]) ** 2).sum(-1) <= delta**2
            assert np.all(arr[near, 0] == t)
        # the report of UAV z survives unless a later reporter of the slot was within delta_min
        # (C >= Z, so capacity never evicts a report of the current call)
        for z in np.flatnonzero(masks[k]):
            later = [w for w in np.flatnonzero(masks[k]) if w > z]
            shadowed = any(((pos[k, w] - pos[k, z]) ** 2).sum() <= delta**2 for w in later)
            assert (float(z_ids[k, z]) in [g[0] for g in got]) == (not shadowed)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(coords, coords), min_size=STEPS * Z, max_size=STEPS * Z))
def test_count_is_monotone_without_window_or_fusion(points):
    """delta_min < grid spacing, distinct points, no window: a plain FIFO of capacity C."""
    pts = sorted(set(points))
    pos = np.zeros((STEPS, Z, 2), np.float32)
    flat = pos.reshape(-1, 2)
    flat[: len(pts)] = pts
    masks = (np.arange(STEPS * Z) < len(pts)).reshape(STEPS, Z)
    z_ids = np.arange(STEPS * Z, dtype=np.float32).reshape(STEPS, Z)
    history = run_sequence(pos, np.arange(STEPS, dtype=np.int32), z_ids, masks, 0.5, 1000)
    counts = np.asarray(fb.count(history))
    expect = np.minimum(np.cumsum(masks.sum(1)), C)
    np.testing.assert_array_equal(counts, expect)
    # the survivors are the last C points inserted
    last = jax.tree.map(lambda x: x[-1], history)
    assert ids_of(last) == list(np.arange(len(pts), dtype=float)[-C:])
