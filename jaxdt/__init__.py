"""jaxdt: DT-SLAM for UAV-assisted secure communications, in JAX."""

from jaxdt.config import EnvParams, ScenarioConfig
from jaxdt.registry import make, registered

__version__ = "0.1.0"
__all__ = ["EnvParams", "ScenarioConfig", "__version__", "make", "registered"]
