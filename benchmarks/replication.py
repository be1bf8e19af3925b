"""Does a rerun reproduce a committed result file? Number by number, seed by seed, claim by claim.

    python benchmarks/replication.py docs/results/convergence.json \\
        --rerun 528ab04-zen5=benchmarks/results/replication/convergence-medium-528ab04-zen5.json \\
        --name convergence-medium

For each rerun (``LABEL=PATH``, a result JSON of the same experiment, size and seeds): how many of
the committed file's numbers it equals to the last digit (provenance and wall times left out),
the keys only one file has, the largest per-seed difference of each method's held-out
evaluation, and each claim's difference, p-value and verdict in both files; for a file that
states no claims (the Stackelberg runs), each paired gain and whether its 95% CI excludes zero
(up, down or undecided) in both. A rerun at the same
commit that differs is a rerun on another kind of machine (docs/RESULTS.md, "Reproducibility
across machines"); what a reader can take from it is whether the verdicts stand.

Writes ``benchmarks/results/replication_<name>.json`` and ``.png`` (a row per rerun: per-seed
held-out values, committed against rerun, a panel per action mode; each claim's difference ± CI
in both files). The reruns' JSON belong under
``benchmarks/results/replication/`` so that the comparison can be run again from the repo.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import matplotlib.figure

from jaxdt import provenance

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
# what says where or how fast a file was made, not what it found; the config is compared apart
PROVENANCE = {"commit", "dirty", "versions", "python", "jaxdt", "machine", "config"}
MODES = ("greedy", "sampled")


def flat(tree, path: str = "", skip=lambda key: False) -> dict:
    """{path: leaf} of a JSON tree, leaving out the subtrees under keys for which ``skip``."""
    if isinstance(tree, dict):
        return {
            k: v
            for key, x in tree.items()
            if not skip(key)
            for k, v in flat(x, f"{path}/{key}", skip).items()
        }
    if isinstance(tree, list):
        return {k: v for i, x in enumerate(tree) for k, v in flat(x, f"{path}[{i}]", skip).items()}
    return {path: tree}


def numbers(tree) -> dict[str, float]:
    """{path: number} of every number in a result file but its config, provenance and wall
    times."""
    leaves = flat(tree, skip=lambda key: key in PROVENANCE or key.startswith("wall"))
    return {
        k: float(v)
        for k, v in leaves.items()
        if isinstance(v, int | float) and not isinstance(v, bool)
    }


def per_seed_gap(a: dict, b: dict) -> dict:
    """{method: {mode: largest |a - b| over seeds of the held-out evaluation}}."""
    out = {}
    for method, entry in a.get("methods", {}).items():
        other = b.get("methods", {}).get(method, {})
        seeds_a, seeds_b = entry.get("per_seed", {}), other.get("per_seed", {})
        out[method] = {
            mode: max(abs(x - y) for x, y in zip(seeds_a[mode], seeds_b[mode], strict=True))
            for mode in MODES
            if mode in seeds_a and mode in seeds_b
        }
    return out


def _claim(c: dict) -> dict:
    return {k: c[k] for k in ("diff_mean", "diff_ci95", "p_value", "verdict")}


def gains(result: dict) -> dict[str, dict]:
    """{path: {mean, ci95, sign}} of every paired gain (a ``gain`` key holding a mean and a 95%
    CI half-width): the Stackelberg files decide nothing as claims, only phase by phase whether
    a side gained. sign: +1 or -1 where the CI excludes zero, 0 where it is undecided."""
    leaves = flat(result)
    out = {}
    for key, mean in leaves.items():
        path = key.removesuffix("/gain/mean")
        if path != key and f"{path}/gain/ci95" in leaves:
            ci = leaves[f"{path}/gain/ci95"]
            sign = 1 if mean - ci > 0 else -1 if mean + ci < 0 else 0
            out[path] = {"mean": mean, "ci95": ci, "sign": sign}
    return out


def paired_gains(committed: dict, rerun: dict) -> list[dict]:
    """[{gain: path, committed: ..., rerun: ...}] of the gains both files hold."""
    ga, gb = gains(committed), gains(rerun)
    return [{"gain": k, "committed": ga[k], "rerun": gb[k]} for k in ga if k in gb]


def compare(committed: dict, rerun: dict) -> dict:
    """The comparison of one rerun with the committed file (see the module docstring)."""
    a, b = numbers(committed), numbers(rerun)
    shared = sorted(set(a) & set(b))
    equal = sum(a[k] == b[k] for k in shared)
    claims = [
        {"claim": ca["claim"], "committed": _claim(ca), "rerun": _claim(cb)}
        for ca, cb in zip(committed.get("claims", []), rerun.get("claims", []), strict=True)
    ]
    phase_gains = paired_gains(committed, rerun)
    ca, cb = flat(committed.get("config", {})), flat(rerun.get("config", {}))
    return {
        "commit": rerun.get("commit"),
        # a key added with its default (a later commit's new setting) is not another run
        "config_differences": sorted(k for k in set(ca) | set(cb) if ca.get(k) != cb.get(k)),
        "machine": rerun.get("machine"),
        "numbers": len(shared),
        "equal": equal,
        "only_committed": sorted(set(a) - set(b)),
        "only_rerun": sorted(set(b) - set(a)),
        "per_seed_max_abs_diff": per_seed_gap(committed, rerun),
        "claims": claims,
        "same_verdicts": sum(c["committed"]["verdict"] == c["rerun"]["verdict"] for c in claims),
        "gains": phase_gains,
        "same_gain_signs": sum(g["committed"]["sign"] == g["rerun"]["sign"] for g in phase_gains),
    }


def _modes(result: dict) -> list[str]:
    """The action modes with per-seed held-out values in ``result`` (none in, e.g., the twin's)."""
    seeds = [m.get("per_seed", {}) for m in result.get("methods", {}).values()]
    return [mode for mode in MODES if any(mode in p for p in seeds)]


def _scatter(ax, committed: dict, rerun: dict, mode: str, label: str, name: str) -> None:
    lo, hi = float("inf"), float("-inf")
    for method, entry in committed.get("methods", {}).items():
        x = entry.get("per_seed", {}).get(mode)
        y = rerun.get("methods", {}).get(method, {}).get("per_seed", {}).get(mode)
        if x and y:
            ax.scatter(x, y, s=14, label=method)
            lo, hi = min(lo, *x, *y), max(hi, *x, *y)
    ax.plot([lo, hi], [lo, hi], color="0.6", lw=0.8, ls="--", label="equal")
    metric = committed.get("eval_metric", "value")
    ax.set_xlabel(f"committed: {metric} ({mode})")
    ax.set_ylabel(f"{label}: {metric} ({mode})")
    ax.set_title(f"{name}: {label}, per seed, {mode}", fontsize=9)
    ax.legend(fontsize=7)


def _short(claim: str, width: int = 46) -> str:
    """A claim's name cut to ``width`` characters, keeping its end (the mode in parentheses)."""
    return claim if len(claim) <= width else claim[: width - 15] + "…" + claim[-14:]


def _rows(committed: dict, rerun: dict) -> list[tuple[str, tuple, tuple]]:
    """What the last panel shows: each claim's paired difference, or, for a file without claims
    (the Stackelberg runs), each paired gain; as (name, (mean, ci95) committed, ... rerun)."""
    if committed.get("claims"):
        pairs = zip(committed["claims"], rerun.get("claims", []), strict=True)
        return [
            (ca["claim"], (ca["diff_mean"], ca["diff_ci95"]), (cb["diff_mean"], cb["diff_ci95"]))
            for ca, cb in pairs
        ]
    return [
        (g["gain"].strip("/"), (g["committed"]["mean"], g["committed"]["ci95"]),
         (g["rerun"]["mean"], g["rerun"]["ci95"]))
        for g in paired_gains(committed, rerun)
    ]  # fmt: skip


def _claims(ax, rows: list[tuple[str, tuple, tuple]], kind: str, label: str, name: str) -> None:
    """Each claim's paired difference (or each gain) ± 95% CI in both files, in units of the
    committed CI's half-width (claims differ in units: Mbit/slot, reward, interactions, dB), so
    that zero is no effect and ±1 the committed CI's reach."""
    for i, (_, ca, cb) in enumerate(rows):
        unit = ca[1] or 1.0
        for (mean, ci), dy, color, who in (
            (ca, 0.15, "tab:blue", "committed"),
            (cb, -0.15, "tab:orange", label),
        ):
            ax.errorbar(
                mean / unit, -i + dy, xerr=ci / unit, fmt="o", ms=4, capsize=2, color=color,
                label=who if i == 0 else None,
            )  # fmt: skip
    ax.axvline(0.0, color="0.6", lw=0.8, ls="--")
    ax.set_yticks([-i for i in range(len(rows))], [_short(n) for n, *_ in rows], fontsize=6)
    ax.set_xlabel("paired difference ± 95% CI / the committed CI half-width")
    ax.set_title(f"{name}: {label}, {kind}", fontsize=9)
    ax.legend(fontsize=7)


def plot(committed: dict, reruns: dict[str, dict], name: str) -> matplotlib.figure.Figure:
    """A row per rerun: per-seed held-out values, committed (x) against the rerun (y), a panel
    per action mode (on the diagonal is equal), and every claim's difference in both files."""
    modes = _modes(committed)
    rows = {label: _rows(committed, rerun) for label, rerun in reruns.items()}
    kind = "claims" if committed.get("claims") else "gains"
    # a row of the last panel needs about a sixth of an inch to keep its label legible
    height = max(3.8, 0.17 * max(len(r) for r in rows.values()))
    fig = matplotlib.figure.Figure(
        figsize=(4.2 * len(modes) + 6.5, height * len(reruns)), layout="constrained"
    )
    ratios = [1.0] * len(modes) + [1.5]
    axes = fig.subplots(len(reruns), len(modes) + 1, squeeze=False, width_ratios=ratios)
    for row, (label, rerun) in enumerate(reruns.items()):
        for col, mode in enumerate(modes):
            _scatter(axes[row][col], committed, rerun, mode, label, name)
        _claims(axes[row][-1], rows[label], kind, label, name)
    return fig


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "committed", help="the committed result JSON (e.g. docs/results/convergence.json)"
    )
    p.add_argument("--rerun", action="append", required=True, metavar="LABEL=PATH")
    p.add_argument("--name", required=True, help="names the output files")
    args = p.parse_args(argv)
    committed = json.loads(pathlib.Path(args.committed).read_text())
    reruns = {}
    for spec in args.rerun:
        label, sep, path = spec.partition("=")
        if not sep or not label or not path:
            p.error(f"--rerun {spec!r}: give LABEL=PATH")
        reruns[label] = json.loads(pathlib.Path(path).read_text())
    result = {
        "command": "python benchmarks/replication.py " + " ".join(argv or sys.argv[1:]),
        "committed": {"path": args.committed, "commit": committed.get("commit")},
        "machine_of_this_comparison": provenance.machine(),
        "reruns": {label: compare(committed, rerun) for label, rerun in reruns.items()},
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"replication_{args.name}.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(committed, reruns, args.name).savefig(OUT / f"replication_{args.name}.png", dpi=110)
    for label, r in result["reruns"].items():
        print(
            f"{label}: {r['equal']} of {r['numbers']} numbers equal; verdicts "
            f"{r['same_verdicts']} of {len(r['claims'])} the same; config differences: "
            f"{r['config_differences']}; keys only in the rerun: {r['only_rerun']}"
            + (
                f"; gains decided alike {r['same_gain_signs']} of {len(r['gains'])}"
                if r["gains"]
                else ""
            )
        )
        for c in r["claims"]:
            a, b = c["committed"], c["rerun"]
            print(
                f"  {c['claim']}: {a['diff_mean']:+.3f} ± {a['diff_ci95']:.3f} "
                f"(p {a['p_value']:.3g}, {a['verdict']}) -> {b['diff_mean']:+.3f} ± "
                f"{b['diff_ci95']:.3f} (p {b['p_value']:.3g}, {b['verdict']})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
