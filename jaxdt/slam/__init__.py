"""DT-SLAM, Algorithm 1 of the paper, over a batch of runs in one compiled program per phase.

- ``config``: ``SlamConfig``, what a run is (method, scenario, timescales, learner preset);
- ``sampler``: the real-environment sampler feeding the fusion buffer (21)-(22);
- ``fit``: the intra-DT update, refitting the GPR twin (23)-(26) and the demand posterior;
- ``state``: the state carried between rounds and its crash-safe checkpoints;
- ``algorithm``: the loop over rounds, ``run_batch`` (seeds x methods on one axis);
- ``ideal``: Ideal PPO, the real-env baseline.

    result = slam.run(SlamConfig(method="dt-rppo"), num_seeds=16)
    result[0].history["secure_throughput"]       # run 0: one value per round
"""

from __future__ import annotations

from jaxdt.slam import ideal
from jaxdt.slam.algorithm import HISTORY_KEYS, PHASES, SlamResult, SlamRun, run_batch
from jaxdt.slam.config import DT_METHODS, IDEAL_BUDGETS, METHODS, PRESETS, SlamConfig
from jaxdt.slam.state import SlamState, has_checkpoint


def run(cfg: SlamConfig, num_seeds: int = 1, methods=None, scenarios=None, **kwargs) -> SlamResult:
    """``num_seeds`` runs of ``cfg.method`` (or of ``methods``, all DT methods or Ideal PPO
    alone) with seeds ``cfg.seed + s``: ``run_batch`` for the DT methods, ``ideal.run_batch``
    for Ideal PPO. kwargs (mesh, checkpoint_dir, resume, progress, callback) go to run_batch."""
    methods = [cfg.method] if methods is None else list(methods)
    if "ideal-ppo" in methods:
        if len(methods) > 1:
            raise ValueError(
                f"methods={methods}: run Ideal PPO apart from the DT methods "
                "(its history has a point per update, theirs one per round)"
            )
        if kwargs.get("resume") or kwargs.get("checkpoint_dir") or kwargs.get("variants"):
            raise ValueError(
                "Ideal PPO trains in one call: no rounds to checkpoint or resume, no variants"
            )
        return ideal.run_batch(cfg, num_seeds, scenarios)
    return run_batch(cfg, num_seeds, methods, scenarios, **kwargs)


# a table: one row per line reads better than one item per line
__all__ = [
    "DT_METHODS", "HISTORY_KEYS", "IDEAL_BUDGETS", "METHODS", "PHASES", "PRESETS", "SlamConfig",
    "SlamResult", "SlamRun", "SlamState", "has_checkpoint", "ideal", "run", "run_batch",
]  # fmt: skip
