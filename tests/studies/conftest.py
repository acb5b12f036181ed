"""Real checkpoints for the study tests, trained for one tiny iteration on the Go2 env.

The family: PPO (seed 0), CVaR-PPO alpha = 0.05 (seeds 1 and 2: two seeds give Student t
intervals) and alpha = 0.25 (seed 3). Different seeds make the policies differ after one
update. Built once per session (about a second).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from riskloco.rl.config import (
    Go2EnvConfig,
    PolicyConfig,
    PPOConfig,
    RiskConfig,
    RunnerConfig,
    TrainConfig,
)

#: (key, algo, alpha, seed)
FAMILY = (
    ("ppo", "ppo", 1.0, 0),
    ("a0.05_s1", "cvar-ppo", 0.05, 1),
    ("a0.05_s2", "cvar-ppo", 0.05, 2),
    ("a0.25", "cvar-ppo", 0.25, 3),
)


def train_tiny(
    log_dir: Path, name: str, algo: str, alpha: float, seed: int, task: str | None = None
) -> Path:
    """One PPO iteration of 16 worlds x 8 steps with a (16, 16) net on the Go2 (or the robot
    task ``task``); returns last.pt."""
    from riskloco.envs.tasks import get_task
    from riskloco.rl.runner import train

    env = Go2EnvConfig if task is None else get_task(task).config_class
    cfg = TrainConfig(
        algo=algo,
        seed=seed,
        total_steps=8 * 16,
        env=env(num_envs=16),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=8),
        risk=RiskConfig(alpha=alpha if alpha < 1.0 else 0.25),
        runner=RunnerConfig(
            log_dir=str(log_dir),
            run_name=name,
            progress=False,
            tensorboard=False,
        ),
    )
    run_dir = train(cfg)
    ckpt = Path(run_dir) / "checkpoints" / "last.pt"
    assert ckpt.is_file(), f"train() wrote no {ckpt}"
    return ckpt


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="session")
def family(tmp_path_factory) -> dict[str, Path]:
    """{key: checkpoint path} for :data:`FAMILY`."""
    root = tmp_path_factory.mktemp("family")
    return {key: train_tiny(root, key, algo, alpha, seed) for key, algo, alpha, seed in FAMILY}


@pytest.fixture(scope="session")
def go1_pair(tmp_path_factory) -> list[Path]:
    """Two tiny Go1 policies (PPO seeds 0 and 1), for the commands that follow the robot."""
    root = tmp_path_factory.mktemp("go1")
    return [
        train_tiny(root, f"go1_s{s}", "ppo", 1.0, s, task="riskloco/Go1Velocity-v0") for s in (0, 1)
    ]


@pytest.fixture(scope="session")
def conditioned(tmp_path_factory) -> Path:
    """One tiny alpha-conditioned policy (alpha-DPPO, seed 0): a family in one file."""
    return train_tiny(tmp_path_factory.mktemp("conditioned"), "alpha_dppo", "alpha-dppo", 1.0, 0)


@pytest.fixture
def fall_episodes():
    """A builder of alpha-study episode tables with known fall shares (the alpha study's and
    its report's tests): ``fall_episodes({(policy, seed): share}, worlds=20)``.

    For each (policy, seed): every shifted world with the given fall share (falls at step 10,
    the rest time out at 1000), and nominal worlds with return 30 (seed-dependent)."""
    import pandas as pd

    from riskloco.studies.alpha_study import SHIFTED_WORLDS

    def build(falls: dict[tuple[str, int], float], worlds: int = 20) -> pd.DataFrame:
        rows = []
        for (pol, seed), share in falls.items():
            for part in ("nominal", *SHIFTED_WORLDS):
                for w in range(worlds):
                    fell = part != "nominal" and w < round(share * worlds)
                    rows.append({"policy": pol, "run": f"{pol}_{seed}", "seed": seed,
                                 "part": part, "world": w, "return": 5.0 if fell else 30.0 + seed,
                                 "length": 10 if fell else 1000, "terminated": fell})  # fmt: skip
        return pd.DataFrame(rows)

    return build
