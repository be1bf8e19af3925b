"""One locked environment: requirements.lock pins every package exactly (no index URLs), covers the
dependencies and the test/bench/profile extras, every Makefile install goes through it, the
benchmarks' imports are all in an extra, and the jax installed here is the lock's."""

from __future__ import annotations

import ast
import importlib.metadata
import pathlib
import re
import sys
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]
EXTRAS = PROJECT["optional-dependencies"]
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9][A-Za-z0-9.+!_-]*)$")


def norm(name: str) -> str:
    """PEP 503 normalised distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def req_name(spec: str) -> str:
    return norm(re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", spec.strip()).group(0))


def read_lock(name: str) -> dict[str, str]:
    """{normalised name: version}; fails on anything but `name==version` lines and comments."""
    pins = {}
    for line in (ROOT / name).read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        m = PIN.match(line)
        assert m, f"{name}: not an exact pin: {line!r} (no options, URLs, markers or ranges)"
        assert norm(m[1]) not in pins, f"{name}: {m[1]} pinned twice"
        pins[norm(m[1])] = m[2]
    return pins


LOCK = read_lock("requirements.lock")
SB3_LOCK = read_lock("requirements-sb3.lock")


def test_locks_hold_no_index_urls_or_options():
    for name in ("requirements.lock", "requirements-sb3.lock"):
        text = (ROOT / name).read_text()
        code = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        assert not [ln for ln in code if ln.lstrip().startswith("-") or "://" in ln or "@" in ln]


@pytest.mark.parametrize("group", ["dependencies", "test", "bench", "profile"])
def test_every_requirement_is_pinned_in_the_lock(group):
    specs = PROJECT["dependencies"] if group == "dependencies" else EXTRAS[group]
    missing = [s for s in specs if req_name(s) not in LOCK]
    assert not missing, f"{group}: not in requirements.lock: {missing} (run `make lock`)"


def test_sb3_lock_adds_torch_without_repinning_the_main_lock():
    assert not set(SB3_LOCK) & set(LOCK)
    assert {"stable-baselines3", "torch"} <= set(SB3_LOCK)
    assert "torch" not in LOCK
    assert all(req_name(s) in LOCK or req_name(s) in SB3_LOCK for s in EXTRAS["sb3"])


def test_lock_holds_the_versions_the_project_needs():
    jax = tuple(int(x) for x in LOCK["jax"].split(".")[:2])
    assert jax == (0, 11), (
        "gymnax (test, bench) caps jax < 0.12; 0.11.x for run, test and bench alike"
    )
    assert LOCK["jax"] == LOCK["jaxlib"]
    assert "dev" in LOCK["tfp-nightly"]  # distrax's tfp-nightly: one exact nightly build
    assert "jax>=0.11.1" in PROJECT["dependencies"]
    assert "scipy" in {req_name(s) for s in PROJECT["dependencies"]}


@pytest.mark.parametrize("dist", ["jax", "jaxlib"])
def test_installed_jax_is_the_locked_one(dist):
    installed = importlib.metadata.version(dist)
    assert installed == LOCK[dist], (
        f"{dist} {installed} is installed but requirements.lock pins {LOCK[dist]}: "
        "install with `make install-test` (pip install -c requirements.lock)"
    )


def _recipes(makefile: str) -> dict[str, list[str]]:
    out, target = {}, None
    for line in makefile.splitlines():
        m = re.match(r"^([A-Za-z0-9_./$()-]+):", line)
        if m:
            target = m[1]
            out[target] = []
        elif line.startswith("\t") and target:
            out[target].append(line.strip())
    return out


def test_every_make_install_goes_through_the_lock():
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^PIP = .*pip install .*-c \$\(LOCK\)", makefile, re.M)
    assert re.search(r"^LOCK := requirements\.lock$", makefile, re.M)
    recipes = _recipes(makefile)
    for target in ("install", "install-test", "install-bench", "install-sb3"):
        assert recipes[target] and all(ln.startswith("$(PIP) ") for ln in recipes[target]), target
    for target, install in (
        ("run", "install"),
        ("test", "install-test"),
        ("bench", "install-bench"),
    ):
        assert re.search(rf"^{target}: {install}$", makefile, re.M), target
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^timeout \S+ make test\b", ci, re.M)
    assert "--timeout=" in "".join(recipes["test"]) and "timeout " in recipes["test"][0]


# import name -> distribution, where they differ
_DIST = {"sklearn": "scikit-learn", "stable_baselines3": "stable-baselines3", "PIL": "pillow"}
_LOCAL = {"jaxdt", "tests", *(p.stem for p in (ROOT / "benchmarks").glob("*.py"))}


def _imports(path: pathlib.Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return {n for n in names if n not in sys.stdlib_module_names and n not in _LOCAL}


def test_every_benchmark_import_is_in_an_extra():
    runtime = {req_name(s) for s in PROJECT["dependencies"]}
    extras = {k: {req_name(s) for s in v} for k, v in EXTRAS.items()}
    jax_side = runtime | extras["bench"]
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        for mod in _imports(path):
            dist = _DIST.get(mod, norm(mod))
            if dist == "stable-baselines3":
                assert dist in extras["sb3"], path.name
            elif dist == "xprof":
                assert dist in extras["profile"], path.name
            else:
                assert dist in jax_side, f"{path.name} imports {mod}: add {dist} to the bench extra"


def test_license_is_an_spdx_string_with_its_file():
    assert PROJECT["license"] == "MIT"
    assert PROJECT["license-files"] == ["LICENSE"]
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert any(
        re.fullmatch(r"setuptools>=(\d+)", r) and int(r.split(">=")[1]) >= 77
        for r in PYPROJECT["build-system"]["requires"]
    )
