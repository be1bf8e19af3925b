"""Carry docs/RESULTS.md's discussion from one set of result files to another.

The generated tables are rewritten by ``report.write``; the discussion around them quotes
numbers too ("+0.36 ± 0.63"), by hand. When an experiment is run again, every such number must
follow its JSON, so this module does it mechanically and lists what it could not:

- every ``m ± h`` of the discussion (outside the generated block) is looked up among the
  ``(mean, ci95)`` and ``(diff_mean, diff_ci95)`` pairs of the *old* result files, at the digits
  the text shows;
- a pair found at one place of one file (or at several places whose *new* values read the same)
  is replaced by the new file's values at that place, with the text's digits and sign style;
- a pair found nowhere (a derived or historical number), or at places whose new values differ,
  is listed with its line, for a person to read again; so is a value whose sign changed (the
  sentence around it may say "above"), and an unsigned size of a negative difference ("below it
  by 0.26 ± 0.32") that is now positive is left as it was.

A quote of the earlier run itself ("2.30 ± 0.34 then, 2.44 ± 0.42 now") is carried too, as any
other: restate first, then write what changed, and read the diff.

``unmatched`` lists the discussion's pairs that no current result file holds: after a rerun and
a restate, what it lists is what was left to edit by hand (or a number that is not a result of
the committed files, which the text must then say).
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Iterator
from typing import NamedTuple

from jaxdt.experiments import report

# "+0.36 ± 0.63", "−1.98 ± 0.66", "3.98 ± 0.76": a sign (ASCII or the typographic minus), digits
PAIR = re.compile(r"(?<![\w.])([+\u2212-]?)(\d+(?:\.\d+)?) ± (\d+(?:\.\d+)?)")
_PAIR_KEYS = (("mean", "ci95"), ("diff_mean", "diff_ci95"))


class Quoted(NamedTuple):
    start: int
    end: int
    line: int
    text: str
    mean: float
    ci: float
    mean_digits: int
    ci_digits: int
    signed: bool  # the text writes a sign on positive numbers too (a difference)
    unsigned: bool  # no sign at all: a level, or a difference's size ("below it by 0.26 ± 0.32")


def pairs(obj, path: tuple = ()) -> Iterator[tuple[tuple, float, float]]:
    """Every (path, mean, ci95) of a result file's JSON, lists element by element."""
    if isinstance(obj, dict):
        for mk, hk in _PAIR_KEYS:
            m, h = obj.get(mk), obj.get(hk)
            if isinstance(m, int | float) and isinstance(h, int | float):
                yield (*path, mk), float(m), float(h)
            elif isinstance(m, list) and isinstance(h, list):
                for i, (a, b) in enumerate(zip(m, h, strict=False)):
                    if isinstance(a, int | float) and isinstance(b, int | float):
                        yield (*path, mk, i), float(a), float(b)
        for k, v in obj.items():
            yield from pairs(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from pairs(v, (*path, i))


def _digits(s: str) -> int:
    return len(s.split(".")[1]) if "." in s else 0


def quoted(text: str) -> list[Quoted]:
    """The discussion's ``m ± h`` pairs: the text outside the generated block."""
    span = report._span(text)
    out = []
    for m in PAIR.finditer(text):
        if span and span[0] <= m.start() < span[1]:
            continue
        sign = -1.0 if m[1] in ("-", "\u2212") else 1.0
        out.append(
            Quoted(
                m.start(),
                m.end(),
                text.count("\n", 0, m.start()) + 1,
                m[0],
                sign * float(m[2]),
                float(m[3]),
                _digits(m[2]),
                _digits(m[3]),
                m[1] == "+",
                m[1] == "",
            )
        )
    return out


def _shows(q: Quoted, mean: float, ci: float) -> str | None:
    """Does the text's pair read (mean, ci) at its digits? "value" if so; "size" if the text
    writes a negative value's size without its sign (the sentence says "below"); else None.
    (Half a last digit either side: the text may round a value on a rounding edge either way.)"""
    tol_m, tol_h = 0.5001 * 10.0**-q.mean_digits, 0.5001 * 10.0**-q.ci_digits
    if abs(ci - q.ci) > tol_h:
        return None
    if abs(mean - q.mean) <= tol_m:
        return "value"
    if q.unsigned and mean < 0 and abs(-mean - q.mean) <= tol_m:
        return "size"
    return None


def _format(q: Quoted, mean: float, ci: float, size: bool = False) -> str:
    """The text's style: a sign on positives only where the text wrote one on its number
    ("+0.31" or "−0.10"); a negative that rounds to zero keeps its minus, as Python writes it."""
    m = f"{abs(mean):.{q.mean_digits}f}"
    sign = "" if size else "\u2212" if mean < 0 else ("" if q.unsigned else "+")
    return f"{sign}{m} ± {ci:.{q.ci_digits}f}"


def restate(text: str, old: dict[str, dict], new: dict[str, dict]) -> tuple[str, list[str]]:
    """``text`` with each discussion pair found in ``old`` (file stem -> JSON) replaced by the
    same place of ``new``; and one line per pair left as it was (why, and where)."""
    index = [(name, path, m, h) for name, data in old.items() for path, m, h in pairs(data)]
    now = {(name, path): (m, h) for name, data in new.items() for path, m, h in pairs(data)}
    pieces, last, notes = [], 0, []
    for q in quoted(text):
        found = [(n, p, m, how) for n, p, m, h in index if (how := _shows(q, m, h))]
        if not found:
            notes.append(f"line {q.line}: {q.text}: in no old result file")
            continue
        moved, flipped = {}, False
        for name, path, was, how in found:
            if (name, path) in now:
                m, h = now[name, path]
                moved[_format(q, m, h, size=how == "size")] = (name, path)
                flipped |= (m < 0) != (was < 0)
        where = ", ".join(f"{n}:{'/'.join(map(str, p))}" for n, p, _, _ in found[:4])
        if len(moved) != 1:
            why = "not in the new files" if not moved else f"{len(moved)} different new values"
            notes.append(f"line {q.line}: {q.text}: {why} ({where})")
            continue
        (new_text,) = moved
        if flipped and q.unsigned:
            # "below it by 0.26", "above it by 0.72": the sign is in the words, which only a
            # person can rewrite
            notes.append(f"line {q.line}: {q.text}: its sign changed, now {new_text} ({where})")
            continue
        if flipped:
            notes.append(
                f"line {q.line}: {q.text} -> {new_text}: its sign changed, read the sentence"
            )
        pieces += [text[last : q.start], new_text]
        last = q.end
    return "".join(pieces) + text[last:], notes


def unmatched(text: str, results: dict[str, dict]) -> list[str]:
    """The discussion's pairs that no file of ``results`` holds, one line each."""
    index = [(m, h) for data in results.values() for _, m, h in pairs(data)]
    return [
        f"line {q.line}: {q.text}"
        for q in quoted(text)
        if not any(_shows(q, m, h) == "value" for m, h in index)
    ]


def results_at(ref: str, root=report.ROOT) -> dict[str, dict]:
    """docs/results/*.json as they were at git ``ref`` (stem -> JSON)."""
    rel = report.RESULTS_DIR.relative_to(report.ROOT).as_posix()
    names = subprocess.run(
        ["git", "ls-tree", "--name-only", f"{ref}:{rel}"],
        cwd=root,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    out = {}
    for n in names:
        if n.endswith(".json"):
            blob = subprocess.run(
                ["git", "show", f"{ref}:{rel}/{n}"],
                cwd=root,
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            out[n.removesuffix(".json")] = json.loads(blob)
    return out


def current(results_dir=report.RESULTS_DIR) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(results_dir.glob("*.json"))}


def write(ref: str, results_md=report.RESULTS_MD) -> tuple[int, list[str]]:
    """``restate`` docs/RESULTS.md in place from docs/results at git ``ref`` to the current
    files. -> (lines changed, the notes). ``ValueError`` if ``ref`` holds no docs/results."""
    try:
        old = results_at(ref)
    except subprocess.CalledProcessError as e:
        raise ValueError(f"--restate {ref}: no docs/results at that git ref") from e
    text = results_md.read_text()
    new, notes = restate(text, old, current())
    results_md.write_text(new)
    return sum(a != b for a, b in zip(text.splitlines(), new.splitlines(), strict=False)), notes
