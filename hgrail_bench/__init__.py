"""hgrail-bench: autonomous open-ended learning of tasks with non-stationary interdependencies."""

from . import envs  # registers the Gymnasium environments

__version__ = "0.1.0"
__all__ = ["__version__", "envs"]
