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

# experiments that take ``association`` (ScenarioConfig.association for every method or scheme:
# the paper's "per_gu" head by default; "max_weight" and "schedule" ask what their claims become
# under another association, docs/RESULTS.md's max-weight study)
ASSOCIATION = ("convergence", "schemes", "uav-throughput", "trajectories")
ASSOCIATIONS_OF = ("per_gu", "schedule", "max_weight")  # jaxdt.config.ASSOCIATIONS, no jax import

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
    association: str = "per_gu",
) -> pathlib.Path:
    module = importlib.import_module(f"jaxdt.experiments.{_MODULES[name]}")
    extra = {"preset": preset} if preset != "default" else {}
    if association != "per_gu":
        extra["association"] = association
    if preset != "default" and name not in PRESETS:
        raise ValueError(
            f"--preset {preset}: {name!r} runs the default learner only; "
            f"{list(PRESETS)} take a preset"
        )
    if association not in ASSOCIATIONS_OF:
        raise ValueError(f"--association {association}: one of {list(ASSOCIATIONS_OF)}")
    if association != "per_gu" and name not in ASSOCIATION:
        raise ValueError(
            f"--association {association}: {name!r} runs the paper's per-GU head only; "
            f"{list(ASSOCIATION)} take another"
        )
    if size is not None:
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
        return module.run(name, out=out, seeds=seeds, size=size, **extra)
    return module.run(name, out=out, quick=quick, seeds=seeds, **extra)
