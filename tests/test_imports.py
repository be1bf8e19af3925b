"""The package's imports flow one way: no circle, and no module imports from a layer above it.

Layers, lowest first (a module may import its own layer or lower ones, function-level imports
included):
  0 helpers: validation, stats, provenance, physics, rng, parallel, runs, config, rl.checkpoint
  1 the twin's models (twin.*) and spaces
  2 the environments (envs.*, registry, the package's own __init__)
  3 rollout (policy -> action, the deploy scan)
  4 learners (rl.*) and wrappers
  5 algorithms: slam.*, sweep, evaluation
  6 experiments.*
  7 the command line: cli, __main__
"""

from __future__ import annotations

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "jaxdt"

# a table: one row per line reads better than one item per line
LAYERS = {
    "jaxdt.validation": 0,
    "jaxdt.stats": 0,
    "jaxdt.provenance": 0,
    "jaxdt.physics": 0,
    "jaxdt.rng": 0,
    "jaxdt.parallel": 0,
    "jaxdt.runs": 0,
    "jaxdt.config": 0,
    "jaxdt.rl.checkpoint": 0,
    "jaxdt.twin": 1,
    "jaxdt.spaces": 1,
    "jaxdt.envs": 2,
    "jaxdt.registry": 2,
    "jaxdt": 2,
    "jaxdt.rollout": 3,
    "jaxdt.rl": 4,
    "jaxdt.wrappers": 4,
    "jaxdt.slam": 5,
    "jaxdt.sweep": 5,
    "jaxdt.evaluation": 5,
    "jaxdt.experiments": 6,
    "jaxdt.cli": 7,
    "jaxdt.__main__": 7,
}


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str) -> bool:
    p = ROOT / pathlib.Path(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def imports_of(path: pathlib.Path) -> set[str]:
    """The jaxdt modules a file imports (``from jaxdt.x import y`` is jaxdt.x.y if y is a module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "jaxdt"}
        elif (
            isinstance(node, ast.ImportFrom)
            and node.level == 0
            and node.module
            and node.module.split(".")[0] == "jaxdt"
        ):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if is_module(sub) else node.module)
    return found


def layer(name: str) -> int:
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in LAYERS:
            return LAYERS[".".join(parts[:k])]
    raise AssertionError(f"{name} is in no layer: add it to LAYERS in {__file__}")


def graph() -> dict[str, set[str]]:
    return {module_name(f): imports_of(f) - {module_name(f)} for f in sorted(PKG.rglob("*.py"))}


def test_no_module_imports_from_a_layer_above_it():
    upward = [
        f"{m} (layer {layer(m)}) imports {d} (layer {layer(d)})"
        for m, deps in graph().items()
        for d in sorted(deps)
        if layer(d) > layer(m)
    ]
    assert not upward, "\n".join(upward)


def test_no_import_circle():
    g = graph()
    state: dict[str, int] = {}  # 1 on the current path, 2 done

    def visit(m, path):
        state[m] = 1
        for d in sorted(g.get(m, ())):
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join([*path, m, d]))
            if d not in state:
                visit(d, [*path, m])
        state[m] = 2

    for m in g:
        if m not in state:
            visit(m, [])


def test_the_checker_sees_an_upward_import(tmp_path):
    """The checker bites: an envs module importing the learner is reported."""
    f = tmp_path / "bad.py"
    f.write_text("from jaxdt.rl import ppo\nimport jaxdt.slam.algorithm\n")
    assert imports_of(f) == {"jaxdt.rl.ppo", "jaxdt.slam.algorithm"}
    assert layer("jaxdt.rl.ppo") > layer("jaxdt.envs.secure_uav")


def test_importing_the_package_starts_no_jax_backend():
    """Importing any module of jaxdt builds no jax array: a backend started at import would come
    before a user's jax.config updates and jax.distributed.initialize, and before a fork."""
    import subprocess
    import sys

    modules = sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in PKG.rglob("*.py")
        if p.name != "__main__.py"
    )
    code = "\n".join(
        [*(f"import {m}" for m in modules), "from jax._src import xla_bridge",
         "assert not xla_bridge._backends, sorted(xla_bridge._backends)"]
    )  # fmt: skip
    env = {"PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu", "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def _model_code(name: str) -> bool:
    """Is module ``name`` one of provenance.model_files() (the code a cached result is keyed on)?"""
    from jaxdt import provenance

    rel = name.removeprefix("jaxdt").lstrip(".").replace(".", "/")
    files = provenance.model_files()
    return f"{rel}.py" in files or f"{rel}/__init__.py".lstrip("/") in files


def _outside_the_model(g: dict[str, set[str]]) -> set[str]:
    """The jaxdt modules that the model code imports (at any depth) and that are not model code."""
    seen, stack = set(), [m for m in g if _model_code(m)]
    while stack:
        for dep in g.get(stack.pop(), ()):
            dep = dep if dep in g else max((m for m in g if dep.startswith(m + ".")), key=len)
            if dep not in seen:
                seen.add(dep)
                stack.append(dep)
    return {m for m in seen if not _model_code(m)}


def test_what_the_model_code_imports_is_model_code_or_decides_no_number():
    """A cached result is keyed on provenance.MODEL_CODE's files (experiments.common.cached, the
    sweep's chunks): a module the experiments import that computes numbers and is missing there
    would let a cache serve numbers of code that has changed."""
    from jaxdt import provenance

    allowed = {
        "jaxdt." + p.removesuffix(".py").replace("/", ".") for p in provenance.DECIDES_NO_NUMBER
    }
    assert _outside_the_model(graph()) <= allowed


def test_the_model_code_check_sees_a_module_left_out(monkeypatch):
    from jaxdt import provenance

    assert "jaxdt.evaluation" not in _outside_the_model(graph())
    dropped = tuple(p for p in provenance.MODEL_CODE if p != "evaluation.py")
    monkeypatch.setattr(provenance, "MODEL_CODE", dropped)
    assert "jaxdt.evaluation" in _outside_the_model(graph())
