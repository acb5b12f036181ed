"""Batched MuJoCo simulation of the Go2: BatchSim, its configs and the scenes."""

from riskloco.sim.batch import BatchSim, SimFrame
from riskloco.sim.config import SCENE_KINDS, SceneConfig, SimConfig
from riskloco.sim.scenes import ground_height

__all__ = ["BatchSim", "SimFrame", "SimConfig", "SceneConfig", "SCENE_KINDS", "ground_height"]
