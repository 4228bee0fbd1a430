"""MetaDrive adapter: env factory, train/test map split, asset-free mode, top-down frames."""

from agsa.sim.assets import assets_available
from agsa.sim.env import DrivingEnv, StepResult

__all__ = ["DrivingEnv", "StepResult", "assets_available"]
