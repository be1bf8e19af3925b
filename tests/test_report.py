"""jaxdt report: tables rendered from result JSON, written between markers, and checked; and
the provenance every result file carries."""

import json
import os
import pathlib
import platform
import subprocess

import pytest

from jaxdt import provenance, stats
from jaxdt.experiments import report


def _result(commit="0123456789abcdef", diff=0.3):
    b = [4.0, 4.2, 3.9, 4.1]
    a = [x + diff + 0.01 * i for i, x in enumerate(b)]
    claims = [
        {
            **stats.paired(
                a,
                b,
                claim="RPPO +8.6% secure throughput",
                metric="secure_throughput",
                a_name="dt-rppo",
                b_name="dt-ppo",
            ),
            "paper": "+8.6%",
        },
        {
            **stats.paired(b, b, claim="a | b claim", metric="m", a_name="x", b_name="y"),
            "paper": "x > y",
        },
    ]
    eval_ = {"greedy": {"mean": 4.25, "ci95": 0.125}, "sampled": {"mean": 4.0, "ci95": 0.5}}
    return {
        "commit": commit,
        "dirty": False,
        "versions": {"jax": "0"},
        "seeds": 4,
        "wall_s": 90.0,
        "methods": {
            "dt-ppo": {"eval": eval_},
            "dt-rppo": {"eval": {**eval_, "gap": eval_["greedy"]}},
        },
        "claims": claims,
    }


@pytest.fixture
def docs(tmp_path):
    results = tmp_path / "docs" / "results"
    results.mkdir(parents=True)
    (results / "convergence.json").write_text(json.dumps(_result()))
    (results / "schemes.json").write_text(
        json.dumps({**_result("fedcba9876543210", -0.5), "dirty": True})
    )
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nintro\n\n{report.BEGIN}\nold\n{report.END}\n\nafter\n")
    results_md = tmp_path / "docs" / "RESULTS.md"
    results_md.write_text(f"# R\n{report.BEGIN}{report.END}\ntail\n")
    return readme, results_md, results


def test_render_is_deterministic_with_fixed_decimals(docs):
    _, _, results = docs
    loaded = report.load(results)
    assert [name for name, _ in loaded] == ["convergence", "schemes"]
    table = report.render_readme(loaded)
    assert table == report.render_readme(report.load(results))
    commits, blank, *lines = table.splitlines()
    assert commits.startswith("2 result files from 2 commits") and blank == ""
    assert len(lines) == 2 + 4  # header, rule, two claims per file
    assert lines[0].startswith("| run | claim |") and lines[2].startswith("| convergence |")
    assert lines[4].startswith("| schemes |")
    assert "`0123456` |" in lines[2] and "`fedcba9-dirty` |" in lines[4]
    assert "dt-rppo − dt-ppo: +0.315 ± " in lines[2] and "(p < 0.001)" in lines[2]
    assert "| reproduced |" in lines[2] and "| contradicted |" in lines[4]
    assert "a \\| b claim" in lines[3] and "| undecided (detectable: ≥ 0.000) |" in lines[3]
    full = report.render_results(loaded)
    assert "### convergence" in full and "Commit `0123456`, 4 seeds, wall time 1.5 min." in full
    assert "| dt-ppo | 4.250 ± 0.125 | 4.000 ± 0.500 | n/a |" in full
    assert "| dt-rppo | 4.250 ± 0.125 | 4.000 ± 0.500 | 4.250 ± 0.125 |" in full


def test_a_claims_greedy_and_sampled_decisions_share_one_readme_row():
    b = [4.0, 4.2, 3.9, 4.1]
    up = [x + 0.3 + 0.01 * i for i, x in enumerate(b)]
    down = [x - 0.3 - 0.01 * i for i, x in enumerate(b)]
    claims = [
        {
            **stats.paired(
                a, b, claim=f"A above B ({m})", metric="m", a_name="A", b_name="B", direction=+1
            ),
            "paper": "A > B",
        }
        for a, m in ((up, "greedy"), (down, "sampled"))
    ] + [{**stats.paired(up, b, claim="alone", metric="m", a_name="A", b_name="B"), "paper": "p"}]
    table = report.render_readme([("run", {**_result(), "claims": claims})]).splitlines()[2:]
    assert len(table) == 2 + 2  # the two modes of "A above B" in one row, then "alone"
    row = table[2]
    assert row.startswith("| run | A above B | A > B | A − B: greedy: +0.315 ± ")
    assert "; sampled: -0.315 ± " in row and "| greedy: reproduced; sampled: contradicted |" in row
    assert table[3].startswith("| run | alone | p | A − B: +0.315 ± ")


def test_write_then_check_passes_and_an_edit_fails(docs):
    readme, results_md, results = docs
    assert report.check(readme, results_md, results)  # "old" and an empty block disagree
    changed = report.write(readme, results_md, results)
    assert changed == [readme, results_md]
    assert report.check(readme, results_md, results) == []
    assert report.write(readme, results_md, results) == []  # idempotent
    text = readme.read_text()
    assert text.startswith("# x\n\nintro\n\n") and text.endswith(f"{report.END}\n\nafter\n")
    assert results_md.read_text().endswith(f"{report.END}\ntail\n")
    # a number edited by hand in the committed table
    edited = text.replace("+0.315", "+0.415", 1)
    assert edited != text
    readme.write_text(edited)
    problems = report.check(readme, results_md, results)
    assert len(problems) == 1 and "+0.415" in problems[0] and "+0.315" in problems[0]
    # the JSON changes and the docs are not regenerated
    report.write(readme, results_md, results)
    (results / "schemes.json").write_text(json.dumps(_result("fedcba9876543210", -0.6)))
    assert len(report.check(readme, results_md, results)) == 2


def test_missing_markers(docs):
    readme, results_md, results = docs
    readme.write_text("no markers\n")
    assert any("no single" in p for p in report.check(readme, results_md, results))
    with pytest.raises(ValueError):
        report.write(readme, results_md, results)


def test_main_writes_and_checks(docs, capsys):
    readme, _, _ = docs
    root = readme.parent
    assert report.main(check_only=True, root=root) == 1
    assert report.main(root=root) == 0
    assert report.main(check_only=True, root=root) == 0


def test_provenance_of_this_checkout():
    info = provenance.provenance()
    assert set(info) >= {"commit", "dirty", "versions", "python"}
    assert set(info["versions"]) == set(provenance.PACKAGES)
    assert info["versions"]["jax"] and info["versions"]["numpy"]
    top = subprocess.run(
        ["git", "rev-parse", "--show-toplevel"], cwd=provenance.ROOT, capture_output=True, text=True
    )
    if top.returncode == 0 and pathlib.Path(top.stdout.strip()).resolve() == provenance.ROOT:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=provenance.ROOT, capture_output=True, text=True
        )
        assert info["commit"] == head.stdout.strip() and isinstance(info["dirty"], bool)


def test_machine_names_the_cpu_and_its_widest_vector_extension(tmp_path):
    """What a result file says of the machine: the first processor's model, vendor, family and
    model number, and the widest x86 vector extension of its flags (XLA's CPU kernels target
    it); the architecture where there is no /proc/cpuinfo."""
    first = [
        "processor\t: 0",
        "vendor_id\t: AuthenticAMD",
        "cpu family\t: 25",
        "model\t\t: 17",
        "model name\t: AMD EPYC 9R14",
        "flags\t\t: fpu sse4_2 avx avx2 avx512f",
    ]
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("\n".join(first) + "\n\nprocessor\t: 1\nmodel name\t: other\n")
    m = provenance.machine(str(cpuinfo))
    assert m["cpu"] == "AMD EPYC 9R14 (AuthenticAMD family 25 model 17)"
    assert m["simd"] == "avx512f" and m["cores"] == os.cpu_count()
    intel = tmp_path / "intel"
    intel.write_text("model name\t: Xeon\nflags\t\t: fpu sse4_2 avx avx2 fma\n")
    assert (provenance.machine(str(intel))["cpu"], provenance.machine(str(intel))["simd"]) == (
        "Xeon",
        "avx2",
    )
    none = provenance.machine(str(tmp_path / "missing"))  # not Linux: the architecture
    assert none["simd"] == platform.machine() and none["cpu"]
    assert provenance.provenance()["machine"] == provenance.machine()
    json.dumps(provenance.provenance())


def test_provenance_outside_git(tmp_path, monkeypatch):
    assert provenance.git_state(tmp_path) == {"commit": "unknown", "dirty": None}
    monkeypatch.setenv("PATH", str(tmp_path))  # no git binary at all
    assert provenance.git_state() == {"commit": "unknown", "dirty": None}


def test_stamp():
    import dataclasses

    @dataclasses.dataclass
    class Cfg:
        lr: float = 1e-4
        sizes: tuple = (64, 64)

    out = provenance.stamp({"methods": {}, "commit": "stale"}, Cfg(), 16, 12.5)
    assert out["config"] == {"lr": 1e-4, "sizes": [64, 64]}
    assert out["seeds"] == 16 and out["wall_s"] == 12.5 and out["methods"] == {}
    assert out["commit"] != "stale" and "versions" in out
    json.dumps(out)


def test_committed_tables_agree_with_their_json():
    """README.md and docs/RESULTS.md as committed: every table is what docs/results/*.json
    renders (a hand-edited number, or a JSON copied in without ``jaxdt report``, fails here)."""
    assert any(report.RESULTS_DIR.glob("*.json")), "docs/results/ must hold the result JSON"
    assert report.check() == []


def test_cli_report_subcommand(docs, monkeypatch):
    from jaxdt import cli

    readme, _, _ = docs
    monkeypatch.setattr(report, "ROOT", readme.parent)
    assert cli.main(["report", "--check"]) == 1
    assert cli.main(["report"]) == 0
    assert cli.main(["report", "--check"]) == 0


def test_a_game_result_renders_its_phase_gains_and_diagnostic():
    e = {"mean": 0.5, "ci95": 0.1}
    data = {
        "commit": "abcdef1234567890",
        "seeds": 8,
        "wall_s": 60.0,
        "schemes": {
            "no_jamming": {
                "phase_gains": [
                    {
                        "index": 3,
                        "side": "follower",
                        "before": 2.0,
                        "after": 2.5,
                        "gain": e,
                        "relative_gain": {"mean": 0.25, "ci95": 0.05},
                    },
                ],
                "equilibrium": {"leader": {"before": e, "after": e, "gain": e, "relative_gain": e}},
            }
        },
    }
    text = report.render_experiment("stackelberg", data)
    assert "| no_jamming | 2 | follower | 2.000 | 2.500 | +0.500 ± 0.100 | +25.0% ± 5.0% |" in text
    assert "| no_jamming | leader | +0.500 ± 0.100 |" in text


def _reproduce_docs_specs() -> list[str]:
    """The ``make reproduce-docs`` list: every quoted ``jaxdt reproduce`` argument string."""
    import re

    text = (report.ROOT / "Makefile").read_text()
    block = text[text.index("REPRODUCE_DOCS :=") : text.index("reproduce-docs: install")]
    return re.findall(r'"([^"]+)"', block)


def test_a_run_under_another_association_is_a_study_not_a_readme_row():
    """``jaxdt reproduce convergence --association max_weight`` makes the paper's claims about
    another system (a rule schedules): its rows go to docs/RESULTS.md, not to the README's table
    of the paper's claims; the default run's rows stay."""
    paper = {**_result(), "experiment": "convergence-medium", "config": {"association": "per_gu"}}
    rule = {**paper, "experiment": "convergence-max-weight-medium"}
    rule["config"] = {"association": "max_weight"}
    results = [("convergence-medium", paper), ("convergence-max-weight-medium", rule)]
    rows = report.render_readme(results).splitlines()[4:]
    assert rows and all(r.startswith("| convergence-medium |") for r in rows), rows
    assert not report.is_study("convergence", {**paper, "config": {}})  # older files: no key
    assert report.is_study("x", {"experiment": "kappa-medium"})
    assert "convergence-max-weight-medium" in report.render_results(results)


def test_make_reproduce_docs_reruns_every_result_file_at_its_size_and_seeds():
    """Each committed result file is what one entry of ``make reproduce-docs`` writes: the same
    experiment, size, preset and seed count (so the target regenerates docs/results as it is)."""
    import shlex

    from jaxdt import experiments
    from jaxdt.experiments import claims

    entries = set()
    for spec in _reproduce_docs_specs():
        words = shlex.split(spec)
        name, opts = words[0], dict(zip(words[1::2], words[2::2], strict=True))
        assert name in experiments.names(), name
        preset, size = opts.get("--preset", "default"), opts["--size"]
        tag = claims.tag(name, preset, size, opts.get("--association", "per_gu"))
        entries.add((tag, int(opts["--seeds"])))
    for path in sorted(report.RESULTS_DIR.glob("*.json")):
        data = json.loads(path.read_text())
        assert (data["experiment"], data["seeds"]) in entries, path.name


# --- the discussion's numbers follow their JSON (jaxdt report --restate) ---------------------


def test_restate_carries_each_quoted_pair_to_the_same_place_of_the_new_files():
    from jaxdt.experiments import restate

    old = {"x": _result(), "y": {"rows": [{"mean": [1.0, -2.345], "ci95": [0.1, 0.25]}]}}
    other = {"mean": 5.0, "ci95": 0.2}  # dt-ppo's numbers at one place only
    old["x"]["methods"]["dt-rppo"]["eval"] = {"greedy": other, "sampled": other, "gap": other}
    new = json.loads(json.dumps(old))
    new["x"]["methods"]["dt-ppo"]["eval"]["greedy"] = {"mean": 4.5, "ci95": 0.0625}
    claim = new["x"]["claims"][0]
    claim["diff_mean"], claim["diff_ci95"] = -0.25, 0.5
    new["y"]["rows"][0]["mean"][1], new["y"]["rows"][0]["ci95"][1] = 3.0, 1.0
    d, h = old["x"]["claims"][0]["diff_mean"], old["x"]["claims"][0]["diff_ci95"]
    table = f"{report.BEGIN}\n| 4.25 ± 0.125 |\n{report.END}"  # generated: never touched
    text = (
        f"{table}\nGreedy 4.25 ± 0.12 (MS); the gain +{d:.2f} ± {h:.2f}, and "
        f"+{d:.3f} ± {h:.3f}; a row −2.35 ± 0.25; seen nowhere 9.99 ± 0.01; sampled 4.0 ± 0.5.\n"
    )
    assert d > 0
    out, notes = restate.restate(text, old, new)
    assert out.startswith(table)
    assert "Greedy 4.50 ± 0.06 (MS)" in out  # the text's digits
    assert "the gain −0.25 ± 0.50" in out  # the new sign, said below
    assert "and −0.250 ± 0.500" in out  # the same value, quoted at other digits
    assert "a row +3.00 ± 1.00" in out  # an element of a list of means and of its CIs
    assert "sampled 4.0 ± 0.5" in out  # its place is unchanged in the new file
    assert notes == [
        f"line 4: +{d:.2f} ± {h:.2f} -> −0.25 ± 0.50: its sign changed, read the sentence",
        f"line 4: +{d:.3f} ± {h:.3f} -> −0.250 ± 0.500: its sign changed, read the sentence",
        "line 4: −2.35 ± 0.25 -> +3.00 ± 1.00: its sign changed, read the sentence",
        "line 4: 9.99 ± 0.01: in no old result file",
    ]
    assert restate.restate(text, old, old) == (text, notes[-1:])  # same files: same text
    assert restate.unmatched(out, new) == ["line 4: 9.99 ± 0.01"]


def test_restate_leaves_a_pair_whose_places_now_differ_and_says_so():
    from jaxdt.experiments import restate

    old = {"a": {"mean": 1.0, "ci95": 0.5}, "b": {"k": {"mean": 1.0, "ci95": 0.5}}}
    new = {"a": {"mean": 2.0, "ci95": 0.5}, "b": {}}
    out, notes = restate.restate("level 1.0 ± 0.5 here\n", old, new)
    assert out == "level 2.0 ± 0.5 here\n"  # b's place is gone: a's is the only one left
    new["b"] = {"k": {"mean": 3.0, "ci95": 0.5}}
    out, notes = restate.restate("level 1.0 ± 0.5 here\n", old, new)
    assert out == "level 1.0 ± 0.5 here\n"
    assert notes == ["line 1: 1.0 ± 0.5: 2 different new values (a:mean, b:k/mean)"]


def test_cli_restate_reads_git_and_says_a_bad_ref_in_one_line(capsys):
    from jaxdt import cli

    assert cli.main(["report", "--restate", "no-such-ref-xyz"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no-such-ref-xyz" in err, err


def test_restate_leaves_a_sign_written_in_words_to_a_person():
    from jaxdt.experiments import restate

    old = {
        "c": {"claims": [{"diff_mean": -0.5, "diff_ci95": 0.25}], "m": {"mean": 0.75, "ci95": 1}}
    }
    new = {"c": {"claims": [{"diff_mean": 0.5, "diff_ci95": 0.25}], "m": {"mean": -1.0, "ci95": 1}}}
    text = "d −0.50 ± 0.25; below it by 0.50 ± 0.25; above it by 0.75 ± 1.00\n"
    out, notes = restate.restate(text, old, new)
    assert out == "d +0.50 ± 0.25; below it by 0.50 ± 0.25; above it by 0.75 ± 1.00\n"
    assert notes == [
        "line 1: −0.50 ± 0.25 -> +0.50 ± 0.25: its sign changed, read the sentence",
        "line 1: 0.50 ± 0.25: its sign changed, now 0.50 ± 0.25 (c:claims/0/diff_mean)",
        "line 1: 0.75 ± 1.00: its sign changed, now −1.00 ± 1.00 (c:m/mean)",
    ]
    same = {"c": {"claims": [{"diff_mean": -0.25, "diff_ci95": 0.125}], "m": old["c"]["m"]}}
    out, _ = restate.restate(text, old, same)  # a size keeps its words: "below it by 0.25"
    assert out == "d −0.25 ± 0.12; below it by 0.25 ± 0.12; above it by 0.75 ± 1.00\n"


def test_the_commits_line_says_when_every_file_comes_from_one_commit():
    same = [("a", _result("abcdef0123")), ("b", _result("abcdef0123"))]
    assert report.render_commits(same) == "All 2 result files from commit `abcdef0`."
    mixed = [*same, ("c", _result("9999999999"))]
    assert report.render_commits(mixed) == (
        "3 result files from 2 commits: `abcdef0` (a, b); `9999999` (c)."
    )
    assert report.render_results(same).startswith("All 2 result files from commit `abcdef0`.\n\n")
    assert report.render_readme(mixed).startswith("3 result files from 2 commits")
    dirty = [*same, ("d", {**_result("abcdef0123"), "dirty": True})]
    assert "`abcdef0-dirty` (d)" in report.render_commits(dirty)  # a dirty tree is not the commit
