"""What each scenario does to a policy: ``riskloco scenarios --effect POLICY``.

For every named world it runs the policy (deterministic actions) in ``num_envs`` worlds for
``num_steps`` control steps with episodes of ``episode_steps`` (the paper's protocol: 100),
once in the world and once in ``nominal``, with the same env seed, and compares them world
by world: for world i, the mean episode return and the fall rate (terminated / ended
episodes) in the scenario minus the same in nominal, and the falls split by the time since
the spawn (the episode's start): within the first 50 control steps (1 s; share of the
world's episodes) and after them (share of the episodes that lived past them). The effect is the mean of those paired
differences with a 95% t-interval over worlds; an interval that contains 0 is a tie, so a
scenario that does nothing shows at a glance.

Pairing: world i has the same seed, initial states and command stream in both runs up to
the point where a scenario draws its own random numbers (a friction per world, a push), so
the pairs share most of their randomness; the interval is the paired one either way.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from riskloco.studies.core.stats import SPAWN_STEPS, ratio_parts

__all__ = ["ScenarioEffect", "paired_interval", "per_world", "scenario_effects", "run_effect"]


@dataclass(frozen=True)
class ScenarioEffect:
    """Paired effect of one scenario against nominal (scenario minus nominal)."""

    scenario: str
    worlds: int
    nominal_return: float
    scenario_return: float
    d_return: float
    d_return_ci: tuple[float, float]
    nominal_falls: float
    scenario_falls: float
    d_falls: float
    d_falls_ci: tuple[float, float]
    nominal_spawn_falls: float = float("nan")
    scenario_spawn_falls: float = float("nan")
    d_spawn_falls: float = float("nan")
    d_spawn_falls_ci: tuple[float, float] = (float("nan"), float("nan"))
    nominal_walk_falls: float = float("nan")
    scenario_walk_falls: float = float("nan")
    d_walk_falls: float = float("nan")
    d_walk_falls_ci: tuple[float, float] = (float("nan"), float("nan"))
    """falls split by the time since the spawn (module docstring); walk: over the worlds
    where both runs had an episode that lived past the spawn (NaN with fewer than 2)"""

    @property
    def relative_return(self) -> float:
        """d_return as a fraction of the nominal mean return."""
        return self.d_return / self.nominal_return if self.nominal_return else float("nan")

    @property
    def return_tie(self) -> bool:
        lo, hi = self.d_return_ci
        return lo <= 0.0 <= hi

    @property
    def falls_tie(self) -> bool:
        lo, hi = self.d_falls_ci
        return lo <= 0.0 <= hi


def paired_interval(d: np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high) of paired differences d[n] with a Student-t 95% interval (n >= 2);
    all-equal differences give a zero-width interval."""
    from riskloco.studies.core.stats import t95

    d = np.asarray(d, dtype=np.float64)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"need at least 2 paired differences, got shape {d.shape}")
    m = float(d.mean())
    h = t95(d.size - 1) * float(d.std(ddof=1)) / math.sqrt(d.size)
    return m, m - h, m + h


def per_world(
    episodes: pd.DataFrame, num_envs: int, spawn_steps: int = SPAWN_STEPS
) -> pd.DataFrame:
    """Mean return, fall rate and (with a ``length`` column) the spawn-split falls per world
    (index 0..num_envs-1) from a frame with columns world, return, terminated: ``spawn``
    (share of the world's episodes that fell within ``spawn_steps``), ``walk`` (share of
    those that lived past them that fell later); a world that finished no episode has NaN,
    as has ``walk`` for a world whose episodes all ended within the spawn."""
    g = episodes.groupby("world")
    out = pd.DataFrame({"return": g["return"].mean(), "falls": g["terminated"].mean()})
    if "length" in episodes.columns:  # the shares as the paired statistics define them
        args = (episodes["return"], episodes["terminated"], episodes["length"], spawn_steps)
        for col, metric in (("spawn", "spawn_fall_rate"), ("walk", "walk_fall_rate")):
            num, den = ratio_parts(metric, *args)
            sums = pd.DataFrame({"num": num, "den": den}, index=episodes.index)
            sums = sums.groupby(episodes["world"]).sum()
            out[col] = (sums["num"] / sums["den"]).where(sums["den"] > 0)
    return out.reindex(range(num_envs))


def _paired(base: pd.Series, w: pd.Series) -> tuple[float, float, float, tuple[float, float]]:
    """(nominal, scenario, effect, interval) over the worlds defined in both; NaN with
    fewer than 2 such worlds."""
    ok = base.notna() & w.notna()
    if int(ok.sum()) < 2:
        nan = float("nan")
        return nan, nan, nan, (nan, nan)
    m, lo, hi = paired_interval((w - base)[ok].to_numpy())
    return float(base[ok].mean()), float(w[ok].mean()), m, (lo, hi)


def _run(policy, scenario: str, num_envs: int, num_steps: int, episode_steps: int, variant, seed):
    from riskloco.envs.config import evaluation_config
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.studies.core.evaluate import rollout_returns
    from riskloco.studies.core.policies import policy_env_config

    base = policy_env_config(policy)
    dt = base.control_dt
    cfg = evaluation_config(
        num_envs,
        base=base,
        seed=seed,
        variant=variant,
        scenario=scenario,
        episode_length_s=episode_steps * dt,
    )
    env = VelocityEnv(cfg)
    try:
        return rollout_returns(policy, env, num_steps)
    finally:
        env.close()


def scenario_effects(
    policy,
    scenarios: Sequence[str],
    num_envs: int = 64,
    num_steps: int = 500,
    episode_steps: int = 100,
    variant: str = "fast",
    seed: int = 0,
    progress: bool = True,
) -> list[ScenarioEffect]:
    """The paired effect of each scenario in ``scenarios`` against nominal (see the module
    docstring). ``policy``: a callable ``obs[N, 48] -> actions[N, 12]``."""
    from riskloco.envs.scenarios import check_scenario

    for s in scenarios:
        check_scenario(s)
    if num_envs < 2:
        raise ValueError(f"num_envs must be >= 2 for a paired interval, got {num_envs}")
    if episode_steps < 1 or num_steps < episode_steps:
        raise ValueError(
            f"need num_steps ({num_steps}) >= episode_steps ({episode_steps}) >= 1, "
            "or no episode would end"
        )
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    base = per_world(
        _run(policy, "nominal", num_envs, num_steps, episode_steps, variant, seed), num_envs
    )
    if progress:
        print(
            f"{'nominal':>24s} | {base['return'].mean():7.3f} | {'':26s} {'':7s} | "
            f"{base['falls'].mean():6.1%} | {'':24s} | {base['spawn'].mean():6.1%} | "
            f"{'':24s} | {base['walk'].mean():6.1%} |",
            flush=True,
        )
    out = []
    for scen in (s for s in scenarios if s != "nominal"):
        w = per_world(
            _run(policy, scen, num_envs, num_steps, episode_steps, variant, seed), num_envs
        )
        ok = base["return"].notna() & w["return"].notna()
        dr = (w["return"] - base["return"])[ok].to_numpy()
        df = (w["falls"] - base["falls"])[ok].to_numpy()
        mr, lr, hr = paired_interval(dr)
        mf, lf, hf = paired_interval(df)
        sp = _paired(base["spawn"][ok], w["spawn"][ok])
        wk = _paired(base["walk"][ok], w["walk"][ok])
        out.append(
            ScenarioEffect(
                scenario=scen,
                worlds=int(ok.sum()),
                nominal_return=float(base["return"][ok].mean()),
                scenario_return=float(w["return"][ok].mean()),
                d_return=mr,
                d_return_ci=(lr, hr),
                nominal_falls=float(base["falls"][ok].mean()),
                scenario_falls=float(w["falls"][ok].mean()),
                d_falls=mf,
                d_falls_ci=(lf, hf),
                nominal_spawn_falls=sp[0],
                scenario_spawn_falls=sp[1],
                d_spawn_falls=sp[2],
                d_spawn_falls_ci=sp[3],
                nominal_walk_falls=wk[0],
                scenario_walk_falls=wk[1],
                d_walk_falls=wk[2],
                d_walk_falls_ci=wk[3],
            )
        )
        if progress:
            print(_row(out[-1]), f"({time.perf_counter() - t0:.0f}s)", flush=True)
    return out


def _share(v: float, d: float, ci: tuple[float, float]) -> str:
    if math.isnan(d):
        return f"{'n/a':>6s} | {'n/a':>24s}"
    return f"{v:6.1%} | {d:+6.1%} [{ci[0]:+.1%}, {ci[1]:+.1%}]"


def _row(e: ScenarioEffect) -> str:
    lo, hi = e.d_return_ci
    tag = "no effect (tie)" if (e.return_tie and e.falls_tie) else ""
    return (
        f"{e.scenario:>24s} | {e.scenario_return:7.3f} | {e.d_return:+7.3f} [{lo:+.3f}, {hi:+.3f}] "
        f"{e.relative_return:+7.1%} | {_share(e.scenario_falls, e.d_falls, e.d_falls_ci)} | "
        f"{_share(e.scenario_spawn_falls, e.d_spawn_falls, e.d_spawn_falls_ci)} | "
        f"{_share(e.scenario_walk_falls, e.d_walk_falls, e.d_walk_falls_ci)} {tag}"
    )


def run_effect(
    policy: str,
    scenarios: str = "all",
    num_envs: int = 64,
    num_steps: int = 500,
    episode_steps: int = 100,
    variant: str = "fast",
    seed: int = 0,
) -> list[ScenarioEffect]:
    """``riskloco scenarios --effect POLICY``: for each named world (``scenarios``: a comma
    list, 'all' = the paper's eight, 'mismatch', 'hardware'), the change in mean return and
    fall rate against nominal with paired 95% intervals over worlds (same seed)."""
    from riskloco.envs.scenarios import parse_scenarios
    from riskloco.rl.checkpoint import load_policy

    names = [s for s in parse_scenarios(scenarios) if s != "nominal"]
    if not names:
        raise ValueError(f"no scenario to compare with nominal in {scenarios!r}")
    pol = load_policy(policy)
    print(
        f"scenario effects on {policy}: {num_envs} worlds x {num_steps} control steps, "
        f"{episode_steps}-step episodes, variant {variant}, seed {seed}; "
        "each scenario minus nominal, paired over worlds, 95% t-intervals; falls split by "
        f"the time since the spawn (first {SPAWN_STEPS} control steps, and after)"
    )
    print(
        f"{'scenario':>24s} | {'return':>7s} | {'d return [95% CI]':>26s} {'rel':>7s} | "
        f"{'falls':>6s} | {'d falls [95% CI]':>24s} | {'spawn':>6s} | {'d spawn falls':>24s} | "
        f"{'walk':>6s} | d walking falls"
    )
    return scenario_effects(pol, names, num_envs, num_steps, episode_steps, variant, seed)
