"""Every committed result file rerun on another CPU, in one table: which verdicts moved, and how
the share that stood depends on the number of seeds.

    python benchmarks/replication_summary.py [--label 528ab04-zen5]

Reads the comparisons ``benchmarks/replication.py`` wrote
(``benchmarks/results/replication_*.json``) whose committed file is one of ``docs/results/``,
takes the rerun called ``--label`` from each, counts the verdicts that stood by seeds and by the
committed p-value's band, writes ``benchmarks/results/replication_summary.json`` and prints the
markdown table that docs/RESULTS.md ("Reproducibility across machines") carries.
"""

from __future__ import annotations

import argparse
import itertools
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
# a verdict that moved with a p-value in this band in either file was near the 5% line: a rerun
# that moves it is the CI's width at work, not a change of what the data say
NEAR = (0.01, 0.15)


def rows(label: str, out: pathlib.Path = OUT, root: pathlib.Path = ROOT) -> list[dict]:
    """One row per comparison of a docs/results file with the rerun ``label``."""
    found = []
    for path in sorted(out.glob("replication_*.json")):
        if path.name == "replication_summary.json":
            continue
        comparison = json.loads(path.read_text())
        committed = comparison["committed"]["path"]
        if not committed.startswith("docs/results/") or label not in comparison["reruns"]:
            continue
        r = comparison["reruns"][label]
        moved = [
            {
                "claim": c["claim"],
                "committed": {k: c["committed"][k] for k in ("p_value", "verdict")},
                "rerun": {k: c["rerun"][k] for k in ("p_value", "verdict")},
                "near": any(NEAR[0] <= c[f]["p_value"] <= NEAR[1] for f in ("committed", "rerun")),
            }
            for c in r["claims"]
            if c["committed"]["verdict"] != c["rerun"]["verdict"]
        ]
        found.append(
            {
                "experiment": path.stem.removeprefix("replication_"),
                "committed": committed,
                "seeds": json.loads((root / committed).read_text()).get("seeds"),
                "numbers": r["numbers"],
                "equal": r["equal"],
                "claims": len(r["claims"]),
                "same_verdicts": r["same_verdicts"],
                "gains": len(r.get("gains", [])),
                "same_gain_signs": r.get("same_gain_signs", 0),
                "moved": moved,
                "committed_p": [
                    [c["committed"]["p_value"], c["committed"]["verdict"] == c["rerun"]["verdict"]]
                    for c in r["claims"]
                ],
            }
        )
    return found


# the committed p-value's bands for by_p: how often a verdict stood, by how decided it was
P_EDGES = (0.001, 0.01, 0.05, 0.15)


def by_p(table: list[dict]) -> dict[str, dict]:
    """{band of the committed p-value: {claims, same_verdicts}} over every claim of ``table``."""
    names = [f"< {P_EDGES[0]}"]
    names += [f"{lo}–{hi}" for lo, hi in itertools.pairwise(P_EDGES)]
    names += [f"≥ {P_EDGES[-1]}"]
    out = {name: {"claims": 0, "same_verdicts": 0} for name in names}
    for row in table:
        for p_value, same in row["committed_p"]:
            band = names[sum(p_value >= edge for edge in P_EDGES)]
            out[band]["claims"] += 1
            out[band]["same_verdicts"] += int(same)
    return out


def by_seeds(table: list[dict]) -> dict[str, dict]:
    """{seeds: {claims, same_verdicts, moved_near}} over the experiments that state claims."""
    out: dict[str, dict] = {}
    for row in table:
        if row["claims"]:
            entry = out.setdefault(
                str(row["seeds"]), {"claims": 0, "same_verdicts": 0, "moved_near": 0}
            )
            entry["claims"] += row["claims"]
            entry["same_verdicts"] += row["same_verdicts"]
            entry["moved_near"] += sum(m["near"] for m in row["moved"])
    return out


def _p(p: float) -> str:
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def markdown(table: list[dict]) -> str:
    def moved(row: dict) -> str:
        return "; ".join(
            f"{_p(m['committed']['p_value'])} → {_p(m['rerun']['p_value'])}" for m in row["moved"]
        )

    lines = [
        "| experiment | seeds | numbers equal | verdicts the same | moved (committed p → rerun p) |",
        "|---|---|---|---|---|",
    ]
    for row in table:
        same = (
            f"{row['same_verdicts']} of {row['claims']}"
            if row["claims"]
            else f"{row['same_gain_signs']} of {row['gains']} gains"
        )
        lines.append(
            f"| {row['experiment']} | {row['seeds']} | {row['equal']:,} of {row['numbers']:,} "
            f"| {same} | {moved(row) or '—'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--label", default="528ab04-zen5", help="the rerun to take from each file")
    args = p.parse_args(argv)
    table = rows(args.label)
    if not table:
        p.error(f"no comparison in {OUT} has a rerun called {args.label!r}")
    result = {
        "command": "python benchmarks/replication_summary.py " + " ".join(argv or sys.argv[1:]),
        "label": args.label,
        "experiments": table,
        "by_seeds": by_seeds(table),
        "by_committed_p": by_p(table),
    }
    (OUT / "replication_summary.json").write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(table))
    for seeds, entry in result["by_seeds"].items():
        print(
            f"{seeds} seeds: {entry['same_verdicts']} of {entry['claims']} verdicts the same; "
            f"of those that moved, {entry['moved_near']} had p in {NEAR} in either file"
        )
    bands = ", ".join(
        f"{band}: {e['same_verdicts']} of {e['claims']}"
        for band, e in result["by_committed_p"].items()
    )
    print(f"verdicts the same, by the committed p-value: {bands}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
