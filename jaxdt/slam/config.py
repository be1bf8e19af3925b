"""What one DT-SLAM run is: the method, the scenario, the two timescales and the learner."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jaxdt
from jaxdt import config, validation
from jaxdt.rl import ppo

METHODS = ("dt-rppo", "dt-ppo", "ideal-ppo")
DT_METHODS = ("dt-rppo", "dt-ppo")
PRESETS = ("default", "paper")
IDEAL_BUDGETS = ("interactions", "compute")
BONUS_SCALES = ("none", "reward")

# The twin learner's settings. "default": tuned for this project's twin (docs/MODEL.md lists
# where and why they leave Table I); "paper": Table I's learning settings (PPOConfig.paper()).
# a table: one row per line reads better than one item per line
_LEARNERS = {
    "default": dict(
        num_envs=64, num_steps=50, num_minibatches=8, num_epochs=4, gamma=0.95, actor_lr=3e-4,
        critic_lr=1e-3, ent_coef=0.003, reward_scale=0.2, hidden_sizes=(128, 128), anneal_lr=False,
    ),
    "paper": dict(
        num_envs=10, num_steps=150, num_minibatches=10, num_epochs=4, gamma=0.95, actor_lr=1e-4,
        critic_lr=1e-3, clip_eps=0.1, vf_clip_eps=0.0, ent_coef=0.003, reward_scale=0.2,
        hidden_sizes=(128, 128), anneal_lr=False,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class SlamConfig:
    """One DT-SLAM run. ``scenario``: ScenarioConfig overrides; ``ppo``: PPOConfig overrides on
    top of the ``preset``'s learner."""

    method: str = "dt-rppo"
    scenario: dict = field(default_factory=dict)
    rounds: int = 6
    deploy_slots: int = 100  # real slots per round (x Z interactions)
    twin_timesteps: int = 60_000  # PPO env steps in the twin per round
    kappa: float = 0.5  # RPPO weight of the mismatch bonus (27); forced to 0 for dt-ppo
    buffer_capacity: int = 1024
    delta_min: float = 25.0  # fusion radius (m) of (21)
    window: int = 2000  # H_t, slots kept in the buffer
    grid_size: int = 40  # channel-map grid nodes per side
    gp_steps: int = 30  # L-BFGS iterations per refit (warm-started)
    motion_capacity: int = 128  # most recent EA transitions the motion GP keeps
    demand_forget: float = 0.98  # per-round discount of old demand evidence
    # RPPO's bonus kappa * c on which scale: "none" = c, the GPs' standardised variance, as is;
    # "reward" = c / c_ref * r_ref, on the real reward's scale [I-22] (fit.reward_bonus_scale)
    bonus_scale: str = "none"
    # the EA-motion GP also takes the LE-UAVs' jamming modes as inputs [I-23] (static: it
    # changes the GP's input dimension, so it is another compiled program)
    motion_modes: bool = False
    ppo: dict = field(default_factory=dict)
    preset: str = "default"
    seed: int = 0
    log: bool = True
    # Ideal PPO: "interactions" = the DT methods' real budget (rounds x deploy_slots slots, or
    # ideal_steps env steps) with a learner small enough to update on it; "compute" = the DT
    # methods' own learner, env steps and gradient updates (rounds x twin_timesteps), in the
    # real env with ideal observations.
    ideal_budget: str = "interactions"
    ideal_steps: int | None = None

    def __post_init__(self):
        def check(name, ok, expected):
            validation.check("SlamConfig", name, getattr(self, name), ok, expected)

        is_int, is_num = validation.is_int, validation.is_number
        check("method", self.method in METHODS, f"one of {list(METHODS)}")
        check("preset", self.preset in PRESETS, f"one of {list(PRESETS)}")
        check("ideal_budget", self.ideal_budget in IDEAL_BUDGETS, f"one of {list(IDEAL_BUDGETS)}")
        check("bonus_scale", self.bonus_scale in BONUS_SCALES, f"one of {list(BONUS_SCALES)}")
        check("motion_modes", isinstance(self.motion_modes, bool), "true or false")
        for name in (
            "rounds",
            "deploy_slots",
            "twin_timesteps",
            "buffer_capacity",
            "window",
            "gp_steps",
        ):
            value = getattr(self, name)
            check(name, is_int(value) and value >= 1, "an integer >= 1")
        check("seed", is_int(self.seed) and 0 <= self.seed < 2**31, "an integer in [0, 2^31)")
        check(
            "grid_size",
            is_int(self.grid_size) and 4 <= self.grid_size <= 256,
            "an integer in [4, 256]",
        )
        check(
            "motion_capacity",
            is_int(self.motion_capacity) and 8 <= self.motion_capacity <= 1024,
            "an integer in [8, 1024]",
        )
        check(
            "ideal_steps",
            self.ideal_steps is None or (is_int(self.ideal_steps) and self.ideal_steps >= 1),
            "None or an integer >= 1",
        )
        check("kappa", is_num(self.kappa) and self.kappa >= 0, "a number >= 0")
        check("delta_min", is_num(self.delta_min) and self.delta_min >= 0, "a number >= 0")
        check(
            "demand_forget",
            is_num(self.demand_forget) and 0.0 < self.demand_forget <= 1.0,
            "a number in (0, 1]",
        )
        check("log", isinstance(self.log, bool), "true or false")
        check("scenario", isinstance(self.scenario, dict), "a dict of ScenarioConfig overrides")
        check("ppo", isinstance(self.ppo, dict), "a dict of PPOConfig overrides")
        config.validate_overrides(self.scenario)  # names the field: scenario.<name>
        ppo.validate_overrides(self.ppo)  # ppo.<name>
        self.ppo_config(self.twin_timesteps)  # ... and the rules that tie the learner's fields

    @property
    def kappa_value(self) -> float:
        """kappa as the twin uses it: 0 for DT-PPO (the same program as DT-RPPO, kappa is data)."""
        return float(self.kappa) if self.method == "dt-rppo" else 0.0

    @property
    def observation(self) -> str:
        """What the method's policy observes: Ideal PPO the true queues and rates ("ideal"), the
        DT methods the scenario's observation ("partial" unless ``scenario.observation``)."""
        if self.method == "ideal-ppo":
            return "ideal"
        return self.scenario_config().observation

    @property
    def policy_scenario(self) -> dict:
        """``scenario`` with the observation the method's policy was trained on: the overrides of
        the real env its policy is deployed in."""
        return {**self.scenario, "observation": self.observation}

    @property
    def real_interactions(self) -> int:
        """The DT methods' real-interaction budget: every LE-UAV report of every deployed slot."""
        return self.rounds * self.deploy_slots * self.scenario_config().num_uavs

    def scenario_config(self) -> jaxdt.ScenarioConfig:
        return jaxdt.ScenarioConfig().replace(**self.scenario)

    def ppo_config(
        self, env_steps: int, log_keys=("secure_throughput", "mismatch", "bonus")
    ) -> ppo.PPOConfig:
        """The twin learner for ``env_steps`` steps (rounded down to whole updates, at least one)."""
        cfg = {**_LEARNERS[self.preset], "log_info_keys": log_keys, **self.ppo}
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}  # JSON lists
        unknown = set(cfg) - {f.name for f in dataclasses.fields(ppo.PPOConfig)}
        if unknown:
            raise ValueError(f"unknown ppo setting(s) {sorted(unknown)}: see PPOConfig's fields")
        try:
            batch = int(cfg["num_envs"]) * int(cfg["num_steps"])
            return ppo.PPOConfig(total_timesteps=max(batch, (env_steps // batch) * batch), **cfg)
        except TypeError as e:  # a wrong type deep in a comparison: name the section at least
            raise ValueError(f"ppo settings {self.ppo!r}: {e}") from e

    def twin_learner(self) -> ppo.PPOConfig:
        """The DT methods' learner: kappa * c enters as info["bonus"] with weight 1, so DT-PPO,
        DT-RPPO and every kappa share one compiled program (kappa is the twin's data)."""
        pcfg = self.ppo_config(self.twin_timesteps)
        return dataclasses.replace(pcfg, bonus_info_key="bonus", bonus_coef=1.0)

    def ideal_learner(self) -> ppo.PPOConfig:
        """Ideal PPO's learner for ``ideal_budget`` (see the field's comment)."""
        if self.ideal_budget == "compute":
            return self.ppo_config(
                self.ideal_steps or self.rounds * self.twin_timesteps,
                log_keys=("secure_throughput",),
            )
        budget = self.ideal_steps or self.rounds * self.deploy_slots
        pcfg = self.ppo_config(budget, log_keys=("secure_throughput",))
        pcfg = dataclasses.replace(
            pcfg,
            num_envs=min(pcfg.num_envs, 4),
            num_steps=min(pcfg.num_steps, 25),
            num_minibatches=2,
            total_timesteps=1 << 30,
        )
        return dataclasses.replace(
            pcfg, total_timesteps=max(pcfg.batch_size, budget // pcfg.batch_size * pcfg.batch_size)
        )


__all__ = ["BONUS_SCALES", "DT_METHODS", "IDEAL_BUDGETS", "METHODS", "PRESETS", "SlamConfig"]
