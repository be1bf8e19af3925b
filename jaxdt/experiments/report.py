"""``jaxdt report``: the results tables of README.md and docs/RESULTS.md, written from JSON.

Numbers are never copied by hand: each experiment's summary JSON under ``docs/results/`` is the
single source, ``write`` renders the tables into the documents between the markers

    <!-- results:begin -->
    ...
    <!-- results:end -->

and ``check`` re-renders them and lists every place a committed document disagrees with its JSON
(a test runs it, so an edited number or a stale table fails CI).

A result file (``provenance.stamp`` adds the first keys)::

    {"commit": sha, "dirty": bool, "versions": {...}, "seeds": n, "wall_s": s,
     "experiment": name (optional; default the file's stem),
     "eval_metric": "secure_throughput" (optional: what the methods' eval numbers measure),
     "decimals": 3 (optional: digits of every number of this file),
     "methods": {name: {"eval": {"greedy": {"mean", "ci95"}, "sampled": {...}, "gap": {...}?}}},
     "budgets": {multiple: {"methods": {...}, ...}} (optional: a methods table per budget),
     "claims": [stats.paired(...) dicts, each optionally with "paper": the paper's value as text
                and "decimals"]}

Formatting is fixed (decimals, sign, p-values to 3 decimals or "< 0.001") so a render is a
function of the JSON alone and ``check`` can compare text.
"""

from __future__ import annotations

import difflib
import json
import math
import pathlib
from collections.abc import Iterable

ROOT = pathlib.Path(__file__).resolve().parents[2]
RESULTS_DIR = ROOT / "docs" / "results"
README = ROOT / "README.md"
RESULTS_MD = ROOT / "docs" / "RESULTS.md"
BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"
DECIMALS = 3
# studies beyond the paper's own setting (why a claim came out as it did; RPPO under another
# bonus scale and EA model; which head a policy's sampling noise carries): their claims go to
# docs/RESULTS.md only, so the README's verdict table keeps the paper's claims as they stand
DIAGNOSTICS = ("schemes-budget", "kappa", "heads", "association", "entropy", "max-weight")


def is_study(name: str, data: dict) -> bool:
    """A run beyond the paper's own setting: a diagnostic experiment, or a run of a paper figure
    under another association than the paper's per-GU head (``jaxdt reproduce --association``)."""
    config = data.get("config")
    association = config.get("association", "per_gu") if isinstance(config, dict) else "per_gu"
    return str(data.get("experiment", name)).startswith(DIAGNOSTICS) or association != "per_gu"


# heads: the metrics with a table by action mode
MODE_METRICS = {
    "reward": "reward per slot",
    "secure_throughput": "secure throughput (Mbit/slot)",
    "queued": "data queued at the GUs (Mbit, mean over slots)",
    "dropped": "data dropped at full GU queues (Mbit/slot)",
}
METRIC_NAMES = {
    "secure_throughput": "secure throughput (Mbit/slot)",
    "throughput": "throughput (Mbit/slot)",
    "eavesdropped": "eavesdropped (Mbit/slot)",
    "reward": "reward per slot",
}


# --- loading ------------------------------------------------------------------------------------
def load(results_dir: str | pathlib.Path = RESULTS_DIR) -> list[tuple[str, dict]]:
    """``[(experiment name, result dict)]`` of ``results_dir/*.json``, sorted by file name."""
    out = []
    for path in sorted(pathlib.Path(results_dir).glob("*.json")):
        data = json.loads(path.read_text())
        out.append((str(data.get("experiment", path.stem)), data))
    return out


# --- formatting ---------------------------------------------------------------------------------
def _missing(x) -> bool:
    return x is None or (isinstance(x, float) and not math.isfinite(x))


def num(x, decimals: int = DECIMALS, sign: bool = False) -> str:
    """A number with fixed decimals (``+`` for positives if ``sign``); "n/a" for None/nan."""
    if _missing(x):
        return "n/a"
    return f"{float(x):+.{decimals}f}" if sign else f"{float(x):.{decimals}f}"


def p_value(p) -> str:
    if _missing(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def cell(text) -> str:
    """Table-safe text: one line, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def short_commit(data: dict) -> str:
    commit = str(data.get("commit") or "unknown")
    short = commit[:7] if commit != "unknown" else commit
    return f"{short}-dirty" if data.get("dirty") else short


def mean_pm(entry: dict | None, decimals: int) -> str:
    if not entry:
        return "n/a"
    return f"{num(entry.get('mean'), decimals)} ± {num(entry.get('ci95'), decimals)}"


def diff_cell(claim: dict, decimals: int) -> str:
    """``a − b ± half-width (p = ...)``, the paired difference of a claim."""
    d, h = claim.get("diff_mean"), claim.get("diff_ci95")
    return f"{num(d, decimals, sign=True)} ± {num(h, decimals)} (p {_p_phrase(claim)})"


def _p_phrase(claim: dict) -> str:
    p = p_value(claim.get("p_value"))
    return p if p.startswith("<") else f"= {p}"


def verdict_cell(claim: dict, decimals: int) -> str:
    verdict = str(claim.get("verdict", "undecided"))
    if verdict == "undecided" and not _missing(claim.get("min_detectable_effect")):
        return f"undecided (detectable: ≥ {num(claim['min_detectable_effect'], decimals)})"
    return verdict


def _decimals(data: dict, claim: dict | None = None) -> int:
    if claim is not None and "decimals" in claim:
        return int(claim["decimals"])
    return int(data.get("decimals", DECIMALS))


def _table(header: Iterable[str], rows: Iterable[Iterable[str]]) -> list[str]:
    header = list(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return lines


# --- rendering ----------------------------------------------------------------------------------
MODE_SUFFIXES = (" (greedy)", " (sampled)")  # a claim decided under each action mode


def _by_claim(claims: list[dict]) -> list[tuple[str, list[tuple[str | None, dict]]]]:
    """Claims grouped by their text less the action mode, in first-appearance order:
    -> [(text, [(mode or None, claim)])]."""
    groups: dict[str, list] = {}
    for c in claims:
        text, mode = str(c.get("claim", "")), None
        for suffix in MODE_SUFFIXES:
            if text.endswith(suffix):
                text, mode = text[: -len(suffix)], suffix.strip(" ()")
        groups.setdefault(text, []).append((mode, c))
    return list(groups.items())


def render_commits(results: list[tuple[str, dict]]) -> str:
    """One line: which commit each result file came from, the commit of most files first (a
    reproduction from one commit reads "all N result files from commit `X`")."""
    by: dict[str, list[str]] = {}
    for name, data in results:
        by.setdefault(short_commit(data), []).append(name)
    if len(by) == 1:
        ((commit, names),) = by.items()
        return f"All {len(names)} result files from commit `{commit}`."
    parts = [
        f"`{c}` ({', '.join(names)})"
        for c, names in sorted(by.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    ]
    return f"{len(results)} result files from {len(by)} commits: " + "; ".join(parts) + "."


def render_readme(results: list[tuple[str, dict]]) -> str:
    """The README table: one row per claim of every result file, in file then claim order, its
    greedy and sampled decisions side by side in one row (the same a, b and paper statement);
    the first column names the run (experiment, preset and size), since two runs of one
    experiment (say, the default and the paper's learning settings) make the same claims."""
    rows = []
    for name, data in results:
        if is_study(name, data):
            continue
        for text, group in _by_claim(data.get("claims", [])):
            first = group[0][1]
            prefix = lambda mode: f"{mode}: " if mode else ""  # noqa: E731
            diffs = "; ".join(prefix(mode) + diff_cell(c, _decimals(data, c)) for mode, c in group)
            verdicts = "; ".join(
                prefix(mode) + verdict_cell(c, _decimals(data, c)) for mode, c in group
            )
            rows.append(
                [
                    name,
                    text,
                    first.get("paper", ""),
                    f"{first.get('a', '')} − {first.get('b', '')}: {diffs}",
                    "/".join(dict.fromkeys(str(c.get("n", "")) for _, c in group)),
                    verdicts,
                    f"`{short_commit(data)}`",
                ]
            )
    header = ["run", "claim", "paper", "ours: paired difference ± 95% CI", "n", "verdict", "commit"]
    return "\n".join([render_commits(results), "", *_table(header, rows)])


def render_experiment(name: str, data: dict) -> str:
    """docs/RESULTS.md's section of one experiment: provenance, the methods' held-out
    evaluation (greedy, sampled, gap) and every claim in full."""
    d = _decimals(data)
    seeds = data.get("seeds")
    seeds = len(seeds) if isinstance(seeds, list) else seeds
    wall = data.get("wall_s")
    wall = "n/a" if _missing(wall) else f"{float(wall) / 60.0:.1f} min"
    lines = [
        f"### {name}",
        "",
        f"Commit `{short_commit(data)}`, {seeds} seeds, wall time {wall}.",
    ]
    metric = str(data.get("eval_metric", "secure_throughput"))
    lines += _methods_lines(data.get("methods", {}), METRIC_NAMES.get(metric, metric), d)
    for budget, entry in data.get("budgets", {}).items():  # schemes-budget: a table per budget
        steps = entry.get("twin_timesteps_per_round")
        what = f"{METRIC_NAMES.get(metric, metric)} at {budget}x the twin budget"
        what += f" ({steps} steps per round)"
        lines += _methods_lines(entry.get("methods", {}), what, d)
    lines += _game_lines(data, d)
    lines += _modes_lines(data, d)
    claims = data.get("claims", [])
    if claims:
        lines += ["", "Claims (paired over seeds):", ""]
        rows = []
        for c in claims:
            dc = _decimals(data, c)
            rows.append(
                [
                    c.get("claim", ""),
                    c.get("paper", ""),
                    c.get("a", ""),
                    c.get("b", ""),
                    c.get("metric", ""),
                    num(c.get("diff_mean"), dc, sign=True),
                    num(c.get("diff_ci95"), dc),
                    p_value(c.get("p_value")),
                    str(c.get("n", "")),
                    str(c.get("verdict", "")),
                    num(c.get("min_detectable_effect"), dc),
                ]
            )
        header = [
            "claim",
            "paper",
            "a",
            "b",
            "metric",
            "a − b",
            "95% CI ±",
            "p",
            "n",
            "verdict",
            "min. detectable effect",
        ]
        lines += _table(header, rows)
    return "\n".join(lines)


def _methods_lines(methods: dict, what: str, d: int) -> list[str]:
    """The held-out evaluation of ``methods`` ({name: {"eval": ...}}): greedy, sampled, gap."""
    if not methods:
        return []
    rows = []
    for method, entry in methods.items():
        ev = entry.get("eval", {})
        rows.append(
            [
                method,
                mean_pm(ev.get("greedy"), d),
                mean_pm(ev.get("sampled"), d),
                mean_pm(ev.get("gap"), d),
            ]
        )
    head = ["", f"Held-out evaluation, {what}, mean ± 95% CI:", ""]
    return head + _table(["method", "greedy", "sampled", "greedy − sampled"], rows)


def _modes_lines(data: dict, d: int) -> list[str]:
    """heads: a table per metric of ``MODE_METRICS``, one row per action mode (``"modes"``), one
    column per method, from ``methods[m]["per_mode"][mode][metric]`` ({"mean", "ci95"})."""
    modes, methods = data.get("modes"), data.get("methods", {})
    if not modes:
        return []
    lines: list[str] = []
    for metric in MODE_METRICS:
        rows = [
            [mode]
            + [
                mean_pm(methods[m].get("per_mode", {}).get(mode, {}).get(metric), d)
                for m in methods
            ]
            for mode in modes
        ]
        what = MODE_METRICS[metric]
        lines += ["", f"Held-out {what} by action mode, mean ± 95% CI:", ""]
        lines += _table(["action mode", *methods], rows)
    return lines


def _game_lines(data: dict, d: int) -> list[str]:
    """The Stackelberg game's tables (``schemes.<scheme>.phase_gains`` and ``.equilibrium``):
    every best-response phase's gain, and what one more phase of each side would gain."""
    schemes = data.get("schemes", {})
    if not schemes:
        return []

    def pm(x):
        return f"{num(x['mean'], d, sign=True)} ± {num(x['ci95'], d)}"

    def pct(x):
        return f"{100 * x['mean']:+.1f}% ± {100 * x['ci95']:.1f}%"

    lines = ["", "Gain of each best-response phase (its side's reward, paired over seeds):", ""]
    rows = []
    for scheme, r in schemes.items():
        for g in r["phase_gains"]:
            rows.append(
                [
                    scheme,
                    str(1 + g["index"] // 2),
                    g["side"],
                    num(g["before"], d),
                    num(g["after"], d),
                    pm(g["gain"]),
                    pct(g["relative_gain"]),
                ]
            )
    header = ["scheme", "phase", "side", "before", "after", "gain ± 95% CI", "relative"]
    lines += _table(header, rows)
    lines += ["", "One more best-response phase against the final opponent:", ""]
    rows = []
    for scheme, r in schemes.items():
        for side, e in r["equilibrium"].items():
            rows.append(
                [
                    scheme,
                    side,
                    pm(e["before"]),
                    pm(e["after"]),
                    pm(e["gain"]),
                    pct(e["relative_gain"]),
                ]
            )
    lines += _table(["scheme", "who", "before", "after", "gain", "relative"], rows)
    return lines


def render_results(results: list[tuple[str, dict]]) -> str:
    """The docs/RESULTS.md block: which commits, then every experiment's section, in file
    order."""
    sections = [render_commits(results), *(render_experiment(n, d) for n, d in results)]
    return "\n\n".join(sections)


# --- documents ----------------------------------------------------------------------------------
def _span(text: str) -> tuple[int, int] | None:
    """(start, end) of the text between the markers, or None unless there is exactly one pair."""
    if text.count(BEGIN) != 1 or text.count(END) != 1:
        return None
    start = text.index(BEGIN) + len(BEGIN)
    end = text.index(END)
    return (start, end) if start <= end else None


def replace_block(text: str, body: str) -> str:
    """``text`` with the region between the markers replaced by ``body``, which starts on the
    line after the begin marker and ends on the line before the end marker. Raises unless the
    markers occur once each, in order."""
    span = _span(text)
    if span is None:
        raise ValueError(f"need exactly one {BEGIN} followed by one {END}")
    start, end = span
    return text[:start] + "\n" + body.strip("\n") + "\n" + text[end:]


def block(text: str) -> str | None:
    """The text between the markers (stripped of surrounding newlines), or None."""
    span = _span(text)
    return None if span is None else text[span[0] : span[1]].strip("\n")


def _targets(readme_path, results_md_path, results_dir) -> list[tuple[pathlib.Path, str]]:
    results = load(results_dir)
    return [
        (pathlib.Path(readme_path), render_readme(results)),
        (pathlib.Path(results_md_path), render_results(results)),
    ]


def write(
    readme_path: str | pathlib.Path = README,
    results_md_path: str | pathlib.Path = RESULTS_MD,
    results_dir: str | pathlib.Path = RESULTS_DIR,
) -> list[pathlib.Path]:
    """Render the tables from ``results_dir`` into both documents; -> the files that changed."""
    changed = []
    for path, body in _targets(readme_path, results_md_path, results_dir):
        old = path.read_text()
        new = replace_block(old, body)
        if new != old:
            path.write_text(new)
            changed.append(path)
    return changed


def check(
    readme_path: str | pathlib.Path = README,
    results_md_path: str | pathlib.Path = RESULTS_MD,
    results_dir: str | pathlib.Path = RESULTS_DIR,
) -> list[str]:
    """Every disagreement between the committed tables and their JSON: [] when all agree.

    Each entry names the document and shows the differing lines (unified diff: ``-`` committed,
    ``+`` what ``write`` would put there), or says that the markers are missing.
    """
    problems = []
    for path, body in _targets(readme_path, results_md_path, results_dir):
        current = block(path.read_text())
        if current is None:
            problems.append(f"{path}: no single {BEGIN} ... {END} block")
            continue
        if current != body.strip("\n"):
            diff = difflib.unified_diff(
                current.splitlines(),
                body.strip("\n").splitlines(),
                fromfile=f"{path} (committed)",
                tofile=f"{path} (from JSON)",
                lineterm="",
                n=0,
            )
            problems.append("\n".join(diff))
    return problems


def main(check_only: bool = False, root: str | pathlib.Path = ROOT) -> int:
    """``jaxdt report [--check]`` under ``root``: write the tables (or only check them) and
    print what changed or disagrees. -> exit status (1 when ``check_only`` finds a mismatch)."""
    root = pathlib.Path(root)
    paths = (root / "README.md", root / "docs" / "RESULTS.md", root / "docs" / "results")
    if check_only:
        problems = check(*paths)
        for p in problems:
            print(p)
        return 1 if problems else 0
    for path in write(*paths):
        print(f"wrote {path}")
    return 0
