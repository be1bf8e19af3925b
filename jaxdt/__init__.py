"""jaxdt: DT-SLAM for UAV-assisted secure communications, in JAX."""

from jaxdt.config import EnvParams, ScenarioConfig

__version__ = "0.1.0"
__all__ = ["EnvParams", "ScenarioConfig", "__version__"]
