"""Building the twin's channel map: jaxdt's GPR against scikit-learn (the paper's Fig. dt3).

For each buffer size |M| the script records, per method, the time to build the model
(fit the hyperparameters by (24), then condition), the paper's relative error on
uniformly sampled test points, the log marginal likelihood (24) on the standardised
data, and the query throughput of 4096 parallel rollouts querying once each.

    .venv/bin/python benchmarks/twin_fit.py           # |M| in 100 .. 3000 (sklearn dominates)
    .venv/bin/python benchmarks/twin_fit.py --quick   # small sizes, a smoke run

Writes benchmarks/results/twin_fit.json and benchmarks/results/twin_fit.png.
The "dnn" entry of METHODS and of the JSON is the slot for the DNN baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from jaxdt.twin import gpr

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# A synthetic channel map: log channel gain (dB) of one ground user seen from a UAV.
AREA_M = 2000.0  # side of the square service area
ALTITUDE_M = 100.0  # UAV height above the ground user
PATH_LOSS_EXPONENT = 2.2
SHADOWING_STD_DB = 6.0
SHADOWING_CORRELATION_M = 300.0
NOISE_STD_DB = 1.0
FOURIER_FEATURES = 1000  # random features of the shadowing field's SE covariance

SIZES = (100, 300, 1000, 1500, 3000)
QUICK_SIZES = (100, 300, 600)
TARGET_SIZE = 1500  # the target: >= 5x faster than sklearn, LML within 1%
TARGET_SPEEDUP = 5.0
TARGET_LML_TOL = 0.01
TEST_POINTS = 2000
QUERIES = 4096  # parallel rollouts, one query each
EXACT_UP_TO = 1500  # "gpr_full" (hyperparameters from all points) runs up to this size
RESULTS = Path(__file__).parent / "results"


def channel_map(seed: int):
    """A random channel map: gain_db(P [N, 2] metres) -> [N] dB, noiseless."""
    rng = np.random.default_rng(seed)
    user = rng.uniform(0.2 * AREA_M, 0.8 * AREA_M, 2)
    # Random Fourier features: w ~ N(0, I / l^2) gives covariance std^2 exp(-r^2 / (2 l^2)).
    w = rng.normal(size=(FOURIER_FEATURES, 2)) / SHADOWING_CORRELATION_M
    b = rng.uniform(0, 2 * np.pi, FOURIER_FEATURES)

    def gain_db(P):
        distance = np.sqrt(np.sum((P - user) ** 2, axis=1) + ALTITUDE_M**2)
        shadowing = np.sqrt(2 / FOURIER_FEATURES) * np.cos(P @ w.T + b).sum(axis=1)
        return -10 * PATH_LOSS_EXPONENT * np.log10(distance) + SHADOWING_STD_DB * shadowing

    return gain_db


def relative_error(truth, predicted):
    """The paper's metric: mean over test points of |s_n - o_n| / |s_n|."""
    return float(np.mean(np.abs(truth - predicted) / np.abs(truth)))


def timed(fn, repeats: int):
    """(result of the last call, [seconds per call])."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return out, times


def bench_gpr(P, y, P_test, truth, repeats, fit_subset=512):
    """jaxdt.twin.gpr: subset fit (default) or, with fit_subset=None, all points."""
    subset = P.shape[0] if fit_subset is None else fit_subset
    keys = iter(jax.random.split(jax.random.PRNGKey(0), repeats + 1))

    def build():
        return gpr.fit(P, y, fit_subset=subset, key=next(keys))

    _, first = timed(build, 1)  # includes the one compilation for this capacity
    model, warm = timed(build, repeats)
    mean, _ = gpr.predict(model, P_test)
    Q = np.random.default_rng(1).uniform(0, AREA_M, (QUERIES, 2))
    _, q64 = timed(lambda: gpr.predict(model, Q), repeats + 1)
    model32 = gpr.astype(model, jnp.float32)
    Q32 = jnp.asarray(Q, jnp.float32)
    _, q32 = timed(lambda: gpr.predict(model32, Q32), repeats + 1)
    p, x_scale, y_std = jax.tree.map(np.asarray, (model.params, model.x_scale, model.y_std))
    return {
        "fit_options": {"fit_subset": subset},
        "build_s": float(np.median(warm)),
        "build_s_min": float(np.min(warm)),
        "build_s_all": warm,
        "build_first_call_s": first[0],
        "rel_error": relative_error(truth, np.asarray(mean)),
        "lml": gpr.log_marginal_likelihood(model, P, y),
        "hyperparameters": {
            "amplitude_db": float(p.amplitude * y_std[0]),
            "length_scale_m": float(p.length_scale * x_scale),
            "noise_std_db": float(np.sqrt(p.noise) * y_std[0]),
        },
        "query_per_s_float64": QUERIES / float(np.median(q64[1:])),
        "query_per_s_float32": QUERIES / float(np.median(q32[1:])),
    }


def bench_sklearn(P, y, P_test, truth, repeats, raw_inputs=False):
    """scikit-learn: ConstantKernel * RBF + WhiteKernel, normalize_y, one optimiser start.

    Inputs are scaled as jaxdt scales them (offset, one isotropic scale) unless
    raw_inputs; both reach the same optimum here, sklearn faster on scaled inputs.
    """
    offset, scale = P.mean(axis=0), float(np.sqrt(np.mean(P.var(axis=0))))
    prep = (lambda A: A) if raw_inputs else (lambda A: (A - offset) / scale)

    def build():
        kernel = ConstantKernel() * RBF() + WhiteKernel()
        model = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=0)
        return model.fit(prep(P), y)

    m = P.shape[0]
    model, times = timed(build, repeats if m <= 300 else 2 if m <= TARGET_SIZE else 1)  # slow
    Q = np.random.default_rng(1).uniform(0, AREA_M, (QUERIES, 2))
    _, q = timed(lambda: model.predict(prep(Q), return_std=True), 2)
    k = model.kernel_
    amp2, ell, noise = k.k1.k1.constant_value, k.k1.k2.length_scale, k.k2.noise_level
    ell_scaled = ell / scale if raw_inputs else ell
    # (24) at sklearn's hyperparameters, evaluated by jaxdt on the same standardised data.
    params = gpr.GPParams(amplitude=np.sqrt(amp2), length_scale=ell_scaled, noise=noise)
    return {
        "build_s": float(np.median(times)),
        "build_s_min": float(np.min(times)),
        "build_s_all": times,
        "rel_error": relative_error(truth, model.predict(prep(P_test))),
        "lml": gpr.log_marginal_likelihood(params, P, y),
        "lml_sklearn_own": float(model.log_marginal_likelihood_value_),
        "hyperparameters": {
            "amplitude_db": float(np.sqrt(amp2) * y.std()),
            "length_scale_m": float(ell_scaled * scale),
            "noise_std_db": float(np.sqrt(noise) * y.std()),
        },
        "query_per_s_float64": QUERIES / float(np.median(q)),
    }


def bench_gpr_full(P, y, P_test, truth, repeats):
    """jaxdt.twin.gpr with hyperparameters fitted on all points, at sizes where that
    differs from "gpr" (above its 512-point subset) up to EXACT_UP_TO."""
    if not 512 < P.shape[0] <= EXACT_UP_TO:
        return None
    return bench_gpr(P, y, P_test, truth, 1, fit_subset=None)


def bench_dnn(P, y, P_test, truth, repeats):
    """jaxdt.twin.dnn: a 4-member flax-MLP ensemble (64, 64), 2000 full-batch Adam steps."""
    from jaxdt.twin import dnn

    model, times = timed(lambda: jax.block_until_ready(dnn.fit(P, y, num_steps=2000)), repeats + 1)
    mean, _ = dnn.predict(model, P_test)
    return {
        "build_s": float(np.median(times[1:])),
        "build_s_min": float(np.min(times[1:])),
        "build_s_all": times[1:],
        "build_first_call_s": times[0],
        "rel_error": relative_error(truth, np.asarray(mean)),
    }


# name -> (label, bench(P, y, P_test, truth, repeats) -> record or None to skip a size).
# "dnn" is the hook for the DNN baseline of Fig. dt3: give it a bench function whose
# record has at least build_s and rel_error (lml, query_per_s_* where they apply) and
# it is run, written to the JSON under methods.dnn and plotted.
METHODS = {
    "gpr": ("GPR (jaxdt; hyperparameters on 512 points)", bench_gpr),
    "gpr_full": ("GPR (jaxdt; hyperparameters on all points)", bench_gpr_full),
    "sklearn": ("GPR (scikit-learn)", bench_sklearn),
    "dnn": ("DNN (jaxdt; flax MLP ensemble)", bench_dnn),
}


def run(methods, sizes, repeats, seed):
    gain_db = channel_map(seed)
    rng = np.random.default_rng(seed + 1)
    P_test = rng.uniform(0, AREA_M, (TEST_POINTS, 2))
    truth = gain_db(P_test)
    out = {
        name: {"label": label, "implemented": bench is not None, "results": []}
        for name, (label, bench) in methods.items()
    }
    for m in sizes:
        P = rng.uniform(0, AREA_M, (m, 2))
        y = gain_db(P) + NOISE_STD_DB * rng.normal(size=m)
        for name, (_, bench) in methods.items():
            load = os.getloadavg()[0]
            record = None if bench is None else bench(P, y, P_test, truth, repeats)
            if record is None:
                continue
            out[name]["results"].append({"m": m, "load_avg_1min_before": load, **record})
            print(
                f"|M|={m:5d} {name:9s} build {record['build_s']:8.3f} s  "
                f"rel.err {100 * record['rel_error']:.3f} %  LML {record.get('lml', np.nan):9.2f}",
                flush=True,
            )
    return out


def summary(methods):
    """Speed ratio and LML gap of gpr against sklearn at every size, and the target."""
    sk = {r["m"]: r for r in methods["sklearn"]["results"]}
    rows = []
    for r in methods["gpr"]["results"]:
        s = sk.get(r["m"])
        if s is None:
            continue
        rows.append(
            {
                "m": r["m"],
                "speedup": s["build_s"] / r["build_s"],
                "speedup_best_of_each": s["build_s_min"] / r["build_s_min"],
                "speedup_first_call": s["build_s"] / r["build_first_call_s"],
                "lml_gpr": r["lml"],
                "lml_sklearn": s["lml"],
                "lml_rel_gap": (r["lml"] - s["lml"]) / abs(s["lml"]),
            }
        )
    target = next((row for row in rows if row["m"] == TARGET_SIZE), None)
    if target is not None:
        target = {
            **target,
            "required_speedup": TARGET_SPEEDUP,
            "lml_tolerance": TARGET_LML_TOL,
            "met": target["speedup"] >= TARGET_SPEEDUP and target["lml_rel_gap"] >= -TARGET_LML_TOL,
        }
    return rows, target


def plot(methods, path):
    fig, (ax_t, ax_e) = plt.subplots(1, 2, figsize=(10, 4))
    styles = iter(["o-", "s--", "^-.", "D:"] * 2)  # the GPR errors coincide: keep them visible
    for name, method in methods.items():
        res = method["results"]
        if not res:
            continue
        m = [r["m"] for r in res]
        style = next(styles)
        (line,) = ax_t.plot(m, [r["build_s"] for r in res], style, label=method["label"])
        if "build_s_all" in res[0]:  # the spread of repeats: the machine is shared
            lo = [min(r["build_s_all"]) for r in res]
            hi = [max(r["build_s_all"]) for r in res]
            ax_t.fill_between(m, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)
        if "build_first_call_s" in res[0]:
            first = [r["build_first_call_s"] for r in res]
            ax_t.plot(
                m, first, "x:", color=line.get_color(), label=f"{name}: first call (compiles)"
            )
        ax_e.plot(m, [100 * r["rel_error"] for r in res], style, label=method["label"])
    ax_t.set(xscale="log", yscale="log", xlabel="|M| (samples)", ylabel="build time (s), median")
    ax_t.set_title("(a) time to build the channel model")
    ax_e.set(xscale="log", xlabel="|M| (samples)", ylabel="relative error (%)")
    ax_e.set_title("(b) modelling error")
    for ax in (ax_t, ax_e):
        ax.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7)
    ax_e.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"sizes {QUICK_SIZES}")
    parser.add_argument("--sizes", type=int, nargs="+", help=f"default {SIZES}")
    parser.add_argument("--repeats", type=int, default=5, help="timed warm builds per size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sklearn-raw-inputs", action="store_true", help="sklearn on metres")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)

    methods = dict(METHODS)
    if args.sklearn_raw_inputs:
        methods["sklearn"] = (
            "GPR (scikit-learn, raw inputs)",
            partial(bench_sklearn, raw_inputs=True),
        )
    methods = run(methods, sizes, args.repeats, args.seed)
    methods["sklearn"]["inputs"] = "raw metres" if args.sklearn_raw_inputs else "scaled as jaxdt"
    rows, target = summary(methods)
    out = {
        "benchmark": "twin_fit",
        "command": "benchmarks/twin_fit.py " + " ".join(sys.argv[1:]),
        "data": {
            "area_m": AREA_M,
            "altitude_m": ALTITUDE_M,
            "path_loss_exponent": PATH_LOSS_EXPONENT,
            "shadowing_std_db": SHADOWING_STD_DB,
            "shadowing_correlation_m": SHADOWING_CORRELATION_M,
            "noise_std_db": NOISE_STD_DB,
            "test_points": TEST_POINTS,
            "queries": QUERIES,
            "seed": args.seed,
        },
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "jax": jax.__version__,
            "sklearn": sklearn.__version__,
            "note": "shared machine: see load_avg_1min_before in each record",
        },
        "methods": methods,
        "gpr_vs_sklearn": rows,
        "target": target,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "twin_fit.json").write_text(json.dumps(out, indent=2))
    plot(methods, args.out / "twin_fit.png")
    for row in rows:
        print(
            f"|M|={row['m']:5d} speedup {row['speedup']:6.1f}x "
            f"(first call {row['speedup_first_call']:5.1f}x)  LML gap {100 * row['lml_rel_gap']:+.3f} %"
        )
    if target is not None:
        print(f"target at |M|={TARGET_SIZE} met: {target['met']}")


if __name__ == "__main__":
    main()
