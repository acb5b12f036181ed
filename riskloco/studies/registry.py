"""The studies ``riskloco study NAME`` runs: each is one typed config (in
:mod:`riskloco.studies.core.configs`) and one ``run(cfg) -> dict[str, Path]`` in its module.
Add a study with one line in :data:`STUDIES`; its module is imported only when it runs (or
when its help is shown)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from riskloco.studies.core.configs import (
    AlphaStudy,
    BanditStudy,
    ConvergenceStudy,
    HardwareStudy,
    RiskStudy,
    RobustnessStudy,
    ScreenReread,
    TrainingStudy,
)

__all__ = ["Study", "STUDIES", "run_study"]


@dataclass(frozen=True)
class Study:
    """One study: its config class and its ``run`` as ``"module:function"``."""

    config: type
    run: str

    def load(self) -> Callable[[Any], dict[str, Path]]:
        """The study's ``run(cfg) -> paths`` (imports its module)."""
        mod, fn = self.run.split(":")
        return getattr(importlib.import_module(mod), fn)


#: study name -> its config and run (one line per study)
STUDIES: dict[str, Study] = {
    "training": Study(TrainingStudy, "riskloco.studies.training:run"),
    "robustness": Study(RobustnessStudy, "riskloco.studies.robustness:run"),
    "hardware": Study(HardwareStudy, "riskloco.studies.hardware:run"),
    "bandit": Study(BanditStudy, "riskloco.studies.bandit_study:run"),
    "risk": Study(RiskStudy, "riskloco.studies.risk.study:run"),
    "alpha": Study(AlphaStudy, "riskloco.studies.alpha_study:run"),
    "convergence": Study(ConvergenceStudy, "riskloco.studies.convergence:convergence"),
    "reread": Study(ScreenReread, "riskloco.studies.alpha_study:screen_reread"),
}


def run_study(name: str, cfg: Any) -> dict[str, Path]:
    """Study ``name``'s ``run(cfg)`` with its typed config ``cfg``, as ``riskloco study NAME``
    runs it (the pipeline's steps, :mod:`riskloco.studies.pipeline`). Raises ValueError for
    a name not in :data:`STUDIES` or a config of another study."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; valid: {', '.join(STUDIES)}")
    study = STUDIES[name]
    if not isinstance(cfg, study.config):
        raise ValueError(
            f"study {name!r} takes a {study.config.__name__}, got {type(cfg).__name__}"
        )
    return study.load()(cfg)
