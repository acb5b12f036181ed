"""``riskloco demo`` (what ``make demo`` runs): the whole system in a few minutes on 2 cores.

With no arguments it loads the shipped policy family, evaluates it in the nominal world and
the paper's eight perturbed ones (a short protocol), runs online bandit selection (EB-UCB,
Algorithm 2) in two scenes, renders a clip when an offscreen GL backend exists, and writes a
Markdown report with figures. Everything it prints is measured in this run.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from riskloco.io import atomic_write_text
from riskloco.policies import manifest, shipped_family
from riskloco.studies.bandit_study import paper_arms
from riskloco.studies.core.configs import BanditStudy, RobustnessStudy
from riskloco.studies.registry import run_study

__all__ = ["bandit_config", "demo_scenes", "levels_of_one_network", "robustness_config", "run_demo"]


def robustness_config(out: Path, checkpoints: Sequence[str]) -> RobustnessStudy:
    """The demo's robustness study: ``checkpoints`` in the nominal world and the paper's eight
    on the demo protocol, into ``out/robustness``, measured in this run (not reused from an
    earlier demo)."""
    return RobustnessStudy(
        checkpoints=tuple(checkpoints),
        scenarios="all",
        protocol="demo",
        out=str(out / "robustness"),
        reuse=False,
    )


def levels_of_one_network(checkpoints: Sequence[str]) -> bool:
    """Whether ``checkpoints`` are all levels (``FILE@ALPHA``) of one alpha-conditioned file,
    two or more distinct ones (:func:`riskloco.rl.checkpoint.levels_by_file`): a family that
    is one policy turned by alpha."""
    from riskloco.rl.checkpoint import levels_by_file, split_alpha_spec

    files = levels_by_file(checkpoints)
    return (
        len(files) == 1
        and len(next(iter(files.values()))) >= 2
        and all(split_alpha_spec(c)[1] is not None for c in checkpoints)
    )


def demo_scenes(arms: Sequence[str]) -> str:
    """The bandit's scenes: the ramp and the grass with its hidden cones when the arms are
    levels of one conditioned network (the bandit turns its knob where the risk is), else
    flat ground and the ramp (the paper's hardware pair)."""
    return "ramp,grass" if levels_of_one_network(arms) else "flat,ramp"


def bandit_config(out: Path, arms: Sequence[str]) -> BanditStudy:
    """The demo's bandit study: EB-UCB over ``arms`` in :func:`demo_scenes`, 7 trials of 2500
    control steps (T = 10), each arm's reference run 500 steps, into ``out/bandit``."""
    return BanditStudy(
        checkpoints=tuple(arms),
        scenes=demo_scenes(arms),
        trials=7,
        block_steps=10,
        total_steps=2500,
        reference_steps=500,
        out=str(out / "bandit"),
    )


def spec_name(spec: str) -> str:
    """A checkpoint's short name: its file's stem, and its risk level when it is given as
    ``CKPT@ALPHA`` (``last@0.05``)."""
    from riskloco.rl.checkpoint import split_alpha_spec

    path, alpha = split_alpha_spec(spec)
    return Path(path).stem + (f"@{alpha:g}" if alpha is not None else "")


def run_demo(
    out: str = "demo_output", checkpoints: list[str] | None = None, video: bool = True
) -> Path:
    """Run the demo into ``out`` (the shipped family unless ``checkpoints`` are given);
    returns the report's path."""
    t_start = time.perf_counter()
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    from riskloco.rl.checkpoint import expand_alpha_specs

    ckpts = expand_alpha_specs(list(checkpoints)) if checkpoints else shipped_family()
    print(f"riskloco demo: {len(ckpts)} policies, output in {o.resolve()}")
    if not checkpoints:
        for m in manifest():
            print(
                f"  shipped: {m['label']:>11s}  ({m['algo']}, trained {m.get('train_minutes', float('nan')):.0f} min, {m.get('env_steps', 0) / 1e6:.1f}M steps)"
            )
    print(
        "\n[1/3] robustness: mean and CVaR of return in the nominal and the paper's eight scenarios"
    )
    t0 = time.perf_counter()
    rob = run_study("robustness", robustness_config(o, ckpts))
    t_rob = time.perf_counter() - t0
    arms = paper_arms(ckpts)
    where = {
        "flat,ramp": "on flat ground and on the ramp",
        "ramp,grass": "on the ramp and on grass",
    }
    print(f"\n[2/3] online selection with EB-UCB (T = 10 control steps) {where[demo_scenes(arms)]}")
    t0 = time.perf_counter()
    whose = "one network's levels" if levels_of_one_network(arms) else "the paper's"
    print(f"  arms ({whose}): {', '.join(map(spec_name, arms))}")
    ban = run_study("bandit", bandit_config(o, arms))
    t_ban = time.perf_counter() - t0
    clip = None
    if video:
        print(f"\n[3/3] a 6 s clip of {spec_name(ckpts[-1])} walking at 0.5 m/s")
        try:
            from riskloco.play import play
            from riskloco.sim.render import check_backend

            check_backend()
            clip = play(ckpts[-1], seconds=6.0, out=str(o / "clip.mp4"))
        except Exception as e:  # noqa: BLE001 - the demo goes on without a video
            print(f"  no video: {e}")
    rob_md = Path(rob["report"]).read_text()
    ban_md = Path(ban["report"]).read_text()
    total = time.perf_counter() - t_start
    report = (
        "\n".join(
            [
                "# riskloco demo report",
                "",
                f"Policies: {', '.join(map(spec_name, ckpts))}. Wall time {total / 60:.1f} min "
                f"(robustness {t_rob:.0f} s, bandit {t_ban:.0f} s).",
                "",
                rob_md.replace("# Robustness study", "## Robustness (demo protocol)")
                .replace("](robustness.png", "](robustness/robustness.png")
                .replace("](knob.png", "](robustness/knob.png"),
                "",
                ban_md.replace("# Bandit study: online policy selection", "## Online selection"),
                "",
                f"Clip: [{Path(clip).name}]({Path(clip).name})" if clip else "",
            ]
        )
        .replace("](cumulative_selection", "](bandit/cumulative_selection")
        .replace("](regret_", "](bandit/regret_")
    )
    path = atomic_write_text(o / "REPORT.md", report)
    print(f"\ndemo finished in {total / 60:.1f} min. Report: {path.resolve()}")
    return path
