"""Risk-aware PPO: the shared PPO core, CVaR-PPO (Algorithm 1) and the baselines CPPO,
return-capped PPO and DPPO, with the runner, checkpoints and ONNX export.

Entry points: :func:`train` (what ``riskloco train`` calls), :class:`TrainConfig` and its
component configs, :func:`load_policy`, :func:`export_onnx`.
"""

from riskloco.rl.checkpoint import Policy, load_checkpoint, load_policy
from riskloco.rl.config import (
    ALGORITHMS,
    CappedConfig,
    DPPOConfig,
    EnvConfig,
    PolicyConfig,
    PPOConfig,
    RiskConfig,
    RunnerConfig,
    TrainConfig,
)
from riskloco.rl.export import export_onnx
from riskloco.rl.overlap import OverlapRunner  # registers itself with make_runner
from riskloco.rl.risk import LagrangianConfig, cvar, var
from riskloco.rl.runner import Runner, make_runner, make_train_env, train
from riskloco.rl.storage import NonFiniteError

__all__ = [
    "ALGORITHMS",
    "TrainConfig",
    "EnvConfig",
    "PolicyConfig",
    "PPOConfig",
    "RiskConfig",
    "LagrangianConfig",
    "CappedConfig",
    "DPPOConfig",
    "RunnerConfig",
    "Runner",
    "OverlapRunner",
    "make_runner",
    "train",
    "make_train_env",
    "Policy",
    "load_policy",
    "load_checkpoint",
    "export_onnx",
    "NonFiniteError",
    "var",
    "cvar",
]
