"""The paper's figures, one module each: ``run(out, quick, seeds) -> folder`` writes JSON/CSV + PNG."""

from __future__ import annotations

import importlib
import pathlib

_MODULES = {
    "convergence": "convergence",
    "schemes": "schemes",
    "uav-throughput": "schemes",
    "trajectories": "schemes",
    "num-gus": "sweeps",
    "jamming-power": "sweeps",
    "twin": "twin",
    "stackelberg": "stackelberg",
}


def names() -> list[str]:
    return list(_MODULES)


def run(name: str, out: str | pathlib.Path = "runs", quick: bool = False, seeds: int | None = None) -> pathlib.Path:
    module = importlib.import_module(f"jaxdt.experiments.{_MODULES[name]}")
    return module.run(name, out=out, quick=quick, seeds=seeds)
