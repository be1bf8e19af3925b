"""The paper's figures, one module each: ``run(out, quick, seeds) -> folder`` writes JSON/CSV + PNG."""

from __future__ import annotations

import importlib
import pathlib

_MODULES = {
    "convergence": "convergence",
    "schemes": "schemes",
    "uav-throughput": "schemes",
    "trajectories": "schemes",
    "num-gus": "num_gus",
    "jamming-power": "jamming",
    "twin": "twin",
    "stackelberg": "stackelberg",
    "schemes-budget": "budget",
    "kappa": "kappa",
    "heads": "heads",
    "association": "association",
    "entropy": "entropy",
    "max-weight": "maxweight",
}


def names() -> list[str]:
    return list(_MODULES)


# experiments that take ``preset`` (SlamConfig.preset: "default" or "paper", Table I's learner)
PRESETS = ("convergence",)

# experiments that take a named ``size`` beyond --quick, and the sizes each has
_DECIDED = ("quick", "medium", "full")  # claims.SIZES, without importing jax at CLI start
SIZES = {
    "convergence": _DECIDED,
    "schemes": _DECIDED,
    "uav-throughput": _DECIDED,
    "trajectories": _DECIDED,
    "kappa": _DECIDED,
    "stackelberg": ("quick", "full", "long"),
    "schemes-budget": _DECIDED,
    "heads": _DECIDED,
    "jamming-power": _DECIDED,
    "num-gus": _DECIDED,
    "twin": _DECIDED,
    "association": _DECIDED,
    "entropy": _DECIDED,
    "max-weight": _DECIDED,
}


def run(
    name: str,
    out: str | pathlib.Path = "runs",
    quick: bool = False,
    seeds: int | None = None,
    preset: str = "default",
    size: str | None = None,
) -> pathlib.Path:
    module = importlib.import_module(f"jaxdt.experiments.{_MODULES[name]}")
    if size is not None:
        if preset != "default" and name not in PRESETS:
            raise ValueError(f"--preset {preset}: {name!r} runs the default learner only")
        if size not in SIZES.get(name, ()):
            raise ValueError(
                f"--size {size}: {name!r} takes "
                + (f"one of {list(SIZES[name])}" if name in SIZES else "--quick only")
            )
        if size == "quick":
            quick, size = True, None
        elif quick:
            raise ValueError(f"--quick and --size {size}: give one")
    if size is not None:
        extra = {"preset": preset} if preset != "default" else {}
        return module.run(name, out=out, seeds=seeds, size=size, **extra)
    if preset != "default":
        if name not in PRESETS:
            raise ValueError(
                f"--preset {preset}: {name!r} runs the default learner only; "
                f"{list(PRESETS)} take a preset"
            )
        return module.run(name, out=out, quick=quick, seeds=seeds, preset=preset)
    return module.run(name, out=out, quick=quick, seeds=seeds)
