"""Environment adapters: MetaDrive (env factory, train/test map split, asset-free mode, top-down frames)
and Gymnasium MuJoCo tasks (paper §4.1), behind one interface."""

from typing import Any

from agsa.config import EnvConfig
from agsa.sim.assets import assets_available
from agsa.sim.env import DrivingEnv, Split, StepResult


def make_env(cfg: EnvConfig, split: Split = "train", seed: int = 0) -> Any:
    """The adapter of ``cfg.kind``: DrivingEnv (MetaDrive, the default) or MujocoEnv."""
    if cfg.kind == "mujoco":
        from agsa.sim.mujoco_env import MujocoEnv

        return MujocoEnv(cfg, split=split, seed=seed)
    return DrivingEnv(cfg, split=split, seed=seed)


__all__ = ["DrivingEnv", "StepResult", "assets_available", "make_env"]
