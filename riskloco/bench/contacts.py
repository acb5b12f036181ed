"""Fast against accurate contacts, side by side, under a walking policy: ``riskloco bench contacts``.

For each contact model (the fast variant at one or more solver iteration counts, and the
accurate variant) and each ground condition (a fixed friction coefficient, by default 0.4,
and the paper's Friction scenario, mu uniform in [0.3, 0.7] per world), it runs a policy
(default: the shipped PPO policy) deterministically in ``num_envs`` worlds for ``num_steps``
control steps with 100-step episodes (the paper's evaluation protocol) and prints:

* ``falls``: terminated episodes / ended episodes, with a 95% Wilson interval;
* stance-foot slip: the horizontal speed of a foot over a control step (finite difference of
  the foot centre) in which it stayed in stance, i.e. it was in contact in that step and in the
  steps before and after it (so touchdown and lift-off steps are left out); median and 90th
  percentile over all such foot-steps;
* ``env steps/s``: env steps per second of ``env.step`` (policy inference excluded).

``--backend warp [--device cuda]`` runs the fast and accurate rows on the MuJoCo Warp engine
and keeps mujoco.batch's accurate variant as the reference row.

Same env seed for every row, so every model sees the same initial states and commands.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Annotated

import numpy as np
import torch

from riskloco.domains import Each, Int, Real
from riskloco.limits import Count, Policy, Seed, Worlds

__all__ = ["ContactRow", "contact_benchmark", "run_contacts", "wilson"]


@dataclass(frozen=True)
class ContactRow:
    """One (contact model, ground condition) measurement."""

    variant: str
    iterations: int | None  # fast variant's solver iterations (None: accurate, 100)
    condition: str
    episodes: int
    falls: int
    slip_median: float  # m/s
    slip_p90: float  # m/s
    steps_per_s: float
    engine: str = "mujoco"  # the backend that ran it

    @property
    def fall_rate(self) -> float:
        return self.falls / max(self.episodes, 1)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def _condition_config(cfg, condition: str):
    from riskloco.envs.scenarios import apply_scenario

    if condition.startswith("mu="):
        mu = float(condition[3:])
        return replace(cfg, perturbations=replace(cfg.perturbations, friction_range=(mu, mu)))
    return apply_scenario(replace(cfg, scenario=condition))


@torch.no_grad()
def measure(
    policy,
    variant: str,
    iterations: int | None,
    condition: str,
    num_envs: int = 64,
    num_steps: int = 1000,
    seed: int = 0,
    engine: tuple[str, str] = ("mujoco", "cpu"),
) -> ContactRow:
    """Run ``policy`` on one contact model in one ground condition (see the module doc), on
    ``engine`` = (backend, device)."""
    from riskloco.envs.config import evaluation_config
    from riskloco.envs.velocity import VelocityEnv

    cfg = evaluation_config(num_envs, seed=seed, variant=variant, episode_length_s=2.0)
    if iterations is not None:
        cfg = replace(cfg, sim=replace(cfg.sim, fast_iterations=int(iterations)))
    cfg = replace(cfg, sim=replace(cfg.sim, backend=engine[0], device=engine[1]))
    cfg = _condition_config(cfg, condition)
    env = VelocityEnv(cfg)
    obs, _, _ = env.reset()
    episodes = falls = 0
    slips: list[np.ndarray] = []
    n, dev = env.num_envs, env.device
    pos_prev = env.frame.foot_pos_w[..., :2].clone()
    # contact two steps back / one step back, and the speed over the last step
    c2 = torch.zeros(n, 4, dtype=torch.bool, device=dev)
    c1 = torch.zeros(n, 4, dtype=torch.bool, device=dev)
    speed_prev = torch.zeros(n, 4, device=dev)
    t_env = 0.0
    for _ in range(num_steps):
        act = policy(obs.cpu()).to(dev)  # the policy on the CPU, as deployed
        t0 = time.perf_counter()
        obs, _, _, term, trunc, info = env.step(act)
        t_env += time.perf_counter() - t0
        done = term | trunc
        f = env.frame
        pos = f.foot_pos_w[..., :2].clone()
        contact = f.foot_contact & ~done[:, None]
        # the previous step was a stance step if the foot touched before, during and after it
        stance = c2 & c1 & contact
        slips.append(speed_prev[stance].cpu().numpy())
        speed_prev = torch.linalg.norm(pos - pos_prev, dim=-1) / env.control_dt
        pos_prev = pos
        c2, c1 = c1, contact
        c2 = c2 & ~done[:, None]
        if "episode" in info:
            episodes += int(info["episode"]["terminated"].numel())
            falls += int(info["episode"]["terminated"].sum())
    env.close()
    s = np.concatenate(slips) if slips else np.zeros(1)
    return ContactRow(
        variant=variant,
        iterations=iterations if variant == "fast" else None,
        condition=condition,
        episodes=episodes,
        falls=falls,
        slip_median=float(np.median(s)),
        slip_p90=float(np.quantile(s, 0.9)),
        steps_per_s=num_envs * num_steps / max(t_env, 1e-9),
        engine=engine[0],
    )


def contact_benchmark(
    policy=None,
    iterations: tuple[int, ...] = (2, 3, 4),
    conditions: tuple[str, ...] = ("mu=0.4", "friction"),
    num_envs: int = 64,
    num_steps: int = 1000,
    seed: int = 0,
    accurate: bool = True,
    engine: tuple[str, str] = ("mujoco", "cpu"),
) -> list[ContactRow]:
    """Measure every fast iteration count and the accurate variant in every condition on
    ``engine`` = (backend, device) (a warp engine adds mujoco.batch's accurate variant as the
    reference row); print the table and return its rows. ``policy``: a checkpoint path or a
    callable ``obs[N, 48] -> actions[N, 12]`` (default: the shipped PPO policy)."""
    from riskloco.rl.checkpoint import load_policy

    if policy is None:
        from riskloco.policies import DIR

        policy = str(DIR / "ppo.pt")
    if isinstance(policy, str):
        policy = load_policy(policy)
    torch.set_num_threads(1)
    models: list[tuple[str, int | None, tuple[str, str]]] = [
        ("fast", int(k), engine) for k in iterations
    ]
    if accurate:
        models.append(("accurate", None, engine))
        if engine[0] != "mujoco":
            models.append(("accurate", None, ("mujoco", "cpu")))
    rows = []
    for cond in conditions:
        for variant, k, eng in models:
            rows.append(measure(policy, variant, k, cond, num_envs, num_steps, seed, eng))
            _print_row(rows[-1])
    return rows


def _print_row(r: ContactRow) -> None:
    lo, hi = wilson(r.falls, r.episodes)
    model = f"fast, {r.iterations} it" if r.variant == "fast" else "accurate"
    if r.engine != "mujoco":
        model = f"{r.engine} {model}"
    print(
        f"{model:>14} | {r.condition:>9} | {r.episodes:>8} | "
        f"{r.fall_rate:>6.1%} [{lo:.1%}, {hi:.1%}] | {r.slip_median:>10.3f} | "
        f"{r.slip_p90:>8.3f} | {r.steps_per_s:>11,.0f}",
        flush=True,
    )


def run_contacts(
    policy: Policy = None,
    iterations: Annotated[tuple[int, ...], Each(Int(1, 1000))] = (2, 3, 4),
    num_envs: Worlds = 64,
    num_steps: Count = 1000,
    friction: Annotated[float, Real(0.0, 10.0)] = 0.4,
    seed: Seed = 0,
    backend: str = "mujoco",
    device: str = "cpu",
) -> list[ContactRow]:
    """``riskloco bench contacts``: fast (each of ``iterations``) vs accurate contacts under
    ``policy`` (default: the shipped PPO) at a fixed ``friction`` and in the Friction
    scenario; 100-step episodes, ``num_envs`` worlds, ``num_steps`` control steps each.

    Args:
        policy: a Go2 checkpoint (default: the shipped PPO policy).
        iterations: solver iteration counts of the fast variant to compare.
        num_envs: worlds per row.
        num_steps: control steps per world (>= 100: one 100-step episode).
        friction: the fixed foot-ground friction coefficient of the first condition.
        seed: env seed, the same for every row.
        backend: the engine of the fast and accurate rows: mujoco or warp (then mujoco.batch's
            accurate variant is added as the reference).
        device: the engine's device: cpu, cuda or cuda:N (cuda with warp only).
    """
    if not (math.isfinite(friction) and friction > 0):
        raise ValueError(f"friction must be > 0, got {friction}")
    if num_envs < 1 or num_steps < 100:
        raise ValueError("num_envs must be >= 1 and num_steps >= 100 (one 100-step episode)")
    from riskloco.bench.env import where_line
    from riskloco.sim.engine import BACKENDS, resolve_device

    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    resolve_device(device, "--device")
    print(
        f"contact models under {policy or 'the shipped PPO policy'}: {num_envs} worlds x "
        f"{num_steps} control steps, 100-step episodes, seed {seed}; "
        f"{where_line(backend, device)}"
    )
    print(
        f"{'model':>14} | {'condition':>9} | {'episodes':>8} | {'falls [95% CI]':>22} | "
        f"{'slip p50 m/s':>10} | {'p90 m/s':>8} | {'env steps/s':>11}"
    )
    return contact_benchmark(
        policy,
        tuple(iterations),
        (f"mu={friction:g}", "friction"),
        num_envs,
        num_steps,
        seed,
        engine=(backend, device),
    )


if __name__ == "__main__":
    run_contacts()
