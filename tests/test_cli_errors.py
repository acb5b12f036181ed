"""Every refusal of the command line, run: the exit status, the message names the value, the
file or the flag and what is allowed, no traceback (unless RISKLOCO_DEBUG asks for one),
nothing written, the fixtures untouched, and a crafted checkpoint runs nothing.

:data:`CASES` is the list; docs/CLI-ERRORS.md is generated from it, grouped by class
(``python tests/test_cli_errors.py`` rewrites it; a test fails when it is out of date).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from riskloco.cli import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "CLI-ERRORS.md"

#: class -> what it covers (the doc's sections, in this order)
CLASSES = {
    "values": "a flag's value outside its domain (every config field and command flag declares one)",
    "files": "an input file that cannot be used (checkpoints, CSVs, folders of checkpoints): missing, a folder, a FIFO or device, a dangling link, under a file, empty, the same checkpoint twice",
    "data": "a data file read like a checkpoint: a corrupt or truncated gzip, bytes that are no text, a bad cell (named by file, row and column), a value outside its column's range",
    "outputs": "an output path that cannot be written (a folder, a FIFO or device, a dangling link, under a file, a virtual or immutable folder, empty), or that is an input: refused before any work, and nothing that is not a regular file is ever replaced",
    "concurrency": "an output another process is writing (its lock is held): refused, not raced",
    "resume": "run history: a resume or a new run that would rewrite a run's records; a damaged checkpoint named part by part",
    "environment": "the machine: a file-size limit, a closed pipe, `RISKLOCO_DEBUG`",
}

#: (class, case, command, exit status, fragments the message contains). Capitals stand for the
#: files the fixture makes (see :data:`NAMES` and docs/CLI-ERRORS.md).
# fmt: off
CASES: list[tuple[str, str, str, int, list[str]]] = [
    # -- values ------------------------------------------------------------------------------------
    ("values", "unknown gymnasium id", "riskloco train env:gym --env.id NotAnEnv-v9", 2, ["NotAnEnv-v9", "not a registered gymnasium env"]),
    ("values", "gymnasium env without Box spaces", "riskloco train env:gym --env.id CartPole-v1", 2, ["CartPole-v1", "Discrete", "Box"]),
    ("values", "riskloco id as a gymnasium env", "riskloco train env:gym --env.id riskloco/Tiny-v0", 2, ["riskloco/Tiny-v0", "env:tiny"]),
    ("values", "scenario on the tiny env", "riskloco train env:tiny --env.scenario push", 2, ["--env.scenario"]),
    ("values", "unknown scenario", "riskloco train --env.scenario lava", 2, ["--env.scenario", "lava", "valid scenarios"]),
    ("values", "zero envs", "riskloco train env:tiny --env.num-envs 0 --steps 100", 2, ["--env.num-envs", "got 0"]),
    ("values", "zero epochs", "riskloco train env:tiny --ppo.num-epochs 0", 2, ["--ppo.num-epochs", "got 0"]),
    ("values", "zero minibatches", "riskloco train env:tiny --ppo.num-minibatches 0", 2, ["--ppo.num-minibatches", "got 0"]),
    ("values", "more minibatches than samples", "riskloco train env:tiny --env.num-envs 2 --ppo.num-steps 2 --ppo.num-minibatches 5", 2, ["--ppo.num-minibatches", "[1, 4]"]),
    ("values", "negative learning rate", "riskloco train --ppo.learning-rate -0.001", 2, ["--ppo.learning-rate", "> 0", "-0.001"]),
    ("values", "negative hidden size", "riskloco train --policy.hidden-dims 128 -4", 2, ["--policy.hidden-dims", "-4"]),
    ("values", "hidden size 0", "riskloco train --policy.hidden-dims 0", 2, ["--policy.hidden-dims", "got 0"]),
    ("values", "zero steps", "riskloco train --steps 0", 2, ["--total-steps", "got 0"]),
    ("values", "negative steps", "riskloco train --steps -5", 2, ["--total-steps", "got -5"]),
    ("values", "absurd step count", "riskloco train --steps 100000000000000", 2, ["--total-steps", "100000000000000"]),
    ("values", "steps not an integer", "riskloco train --steps 1e23", 2, ["1e23"]),
    ("values", "gamma above 1", "riskloco train --ppo.gamma 1.5", 2, ["--ppo.gamma", "[0, 1]", "1.5"]),
    ("values", "negative clip", "riskloco train --ppo.clip-param -0.2", 2, ["--ppo.clip-param", "-0.2"]),
    ("values", "negative value clip", "riskloco train --ppo.value-clip -1", 2, ["--ppo.value-clip", "-1"]),
    ("values", "negative entropy coefficient", "riskloco train --ppo.entropy-coef -0.1", 2, ["--ppo.entropy-coef", "-0.1"]),
    ("values", "mirror augmentation on an env without a mirror", "riskloco train env:tiny --ppo.symmetry augment --steps 100", 2, ["--ppo.symmetry augment", "declares no left-right mirror"]),
    ("values", "unknown symmetry", "riskloco train --ppo.symmetry mirror", 2, ["--ppo.symmetry", "mirror"]),
    ("values", "overlap with an algorithm whose rollout and update share state", "riskloco train env:tiny --algo capped-ppo --ppo.overlap --steps 100", 2, ["--ppo.overlap with --algo capped-ppo", "ppo, cvar-ppo, dppo"]),
    ("values", "negative checkpoints to keep", "riskloco train --runner.keep-checkpoints -1", 2, ["--runner.keep-checkpoints", "got -1"]),
    ("values", "zero save interval", "riskloco train --runner.save-interval 0", 2, ["--runner.save-interval", "got 0"]),
    ("values", "alpha above 1", "riskloco train --alpha 1.5", 2, ["alpha", "(0, 1]", "1.5"]),
    ("values", "alpha 0", "riskloco train --risk.alpha 0", 2, ["alpha", "(0, 1]", "0.0"]),
    ("values", "unknown algorithm", "riskloco train --algo sac", 2, ["sac"]),
    ("values", "DPPO with one quantile", "riskloco train --algo dppo --dppo.num-quantiles 1", 2, ["--dppo.num-quantiles", "got 1"]),
    ("values", "run folder with a slash", "riskloco train --runner.run-name a/b", 2, ["--runner.run-name", "a/b"]),
    ("values", "run name of spaces", "riskloco train --runner.run-name '   '", 2, ["--runner.run-name", "plain folder name"]),
    ("values", "hidden run name (a writer's temporary)", "riskloco train --runner.run-name .x", 2, ["--runner.run-name", "'.'"]),
    ("values", "NaN spread weight (lambda jumped to lam_max)", "riskloco train --risk.lagrangian.spread-ema nan", 2, ["--risk.lagrangian.spread-ema", "(0, 1]", "nan"]),
    ("values", "negative Adam epsilon", "riskloco train --risk.lagrangian.adam-eps -1", 2, ["--risk.lagrangian.adam-eps", "-1"]),
    ("values", "NaN push velocity", "riskloco train --env.perturbations.push-velocity nan", 2, ["--env.perturbations.push-velocity", "nan"]),
    ("values", "reversed command range", "riskloco train --env.commands.lin-vel-x 1 -1", 2, ["--env.commands.lin-vel-x", "low <= high", "(1.0, -1.0)"]),
    ("values", "negative observation noise", "riskloco train --env.noise.joint-vel -1.5", 2, ["--env.noise.joint-vel", "[0, 1000]", "-1.5"]),
    ("values", "termination height above the robot", "riskloco train --env.terminations.min-base-height 99", 2, ["--env.terminations.min-base-height", "[0, 0.2]", "99"]),
    ("values", "negative curriculum threshold", "riskloco train --env.commands.curriculum-threshold -0.5", 2, ["--env.commands.curriculum-threshold", "[0, 1]"]),
    ("values", "an infinite physics step", "riskloco train --env.sim.dt inf", 2, ["--env.sim.dt", "inf"]),
    ("values", "seed of 2^32 + 1 (aliased seed 1)", "riskloco train --seed 4294967297", 2, ["--seed", "[0, 4294967295]", "4294967297"]),
    ("values", "evaluate: seed above 2^32 - 1", "riskloco evaluate GO2 --seed 4294967296", 2, ["--seed", "4294967295"]),
    ("values", "evaluate: CVaR level 0", "riskloco evaluate GO2 --cvar-alpha 0", 2, ["--cvar-alpha", "(0, 1]"]),
    ("values", "evaluate: unknown scenario", "riskloco evaluate GO2 --scenarios lava", 2, ["lava", "valid scenarios"]),
    ("values", "evaluate: negative seed", "riskloco evaluate GO2 --seed -1", 2, ["--seed", "-1"]),
    ("values", "select: unknown bandit", "riskloco select GO2 --bandit nope", 2, ["nope", "eb-ucb"]),
    ("values", "select: block longer than the run", "riskloco select GO2 --block-steps 10 --total-steps 5", 2, ["--total-steps", "5"]),
    ("values", "select: confidence outside (0, 1)", "riskloco select GO2 --confidence 1.5", 2, ["--confidence", "1.5"]),
    ("values", "play: zero length", "riskloco play --seconds 0", 2, ["--seconds", "0"]),
    ("values", "replay: unknown bandit", "riskloco replay CSV --bandits eb-ucb,nope", 2, ["nope"]),
    ("values", "replay: zero trials", "riskloco replay CSVOK --trials 0", 2, ["--trials", "got 0"]),
    ("values", "sweep: negative steps", "riskloco sweep --steps -100", 2, ["--steps", "-100"]),
    ("values", "sweep: unknown algorithm", "riskloco sweep --algos ppo,sac", 2, ["sac", "cvar-ppo"]),
    ("values", "sweep: alpha above 1", "riskloco sweep --alphas 0.5 2", 2, ["--alphas", "2.0"]),
    ("values", "sweep: no alphas", "riskloco sweep --alphas", 2, ["--alphas", "at least 1 value"]),
    ("values", "sweep: zero seeds", "riskloco sweep --seeds 0", 2, ["--seeds", "0"]),
    ("values", "sweep: unknown task", "riskloco sweep --env mars", 2, ["--env", "mars", "go1", "riskloco/Go1Velocity-v0"]),
    ("values", "sweep: negative CPUs per trial", "riskloco sweep --cpus-per-trial -1", 2, ["--cpus-per-trial", "(0, 1024]", "-1.0"]),
    ("values", "study: zero trials", "riskloco study hardware --trials 0", 2, ["--trials", "0"]),
    ("values", "study: unknown study", "riskloco study nope", 2, ["nope", "training"]),
    ("values", "study risk: alpha 1 (the study's levels lie in (0, 1))", "riskloco study risk --alphas 1", 2, ["--alphas", "(0, 1)"]),
    ("values", "bench: unknown benchmark", "riskloco bench nope", 2, ["nope", "walk"]),
    ("values", "bench: zero worlds", "riskloco bench env --sizes 0", 2, ["--sizes", "0"]),
    ("values", "bench update: a million threads (segfault, exit 139)", "riskloco bench update --threads 1000000", 2, ["--threads must be an integer in [1, ", "1000000"]),
    ("values", "bench update: zero threads", "riskloco bench update --threads 0", 2, ["--threads", "got 0"]),
    ("values", "bench bandit: 10^8 worlds (killed for memory after 44 s)", "riskloco bench bandit --worlds 100000000", 2, ["--worlds", "100000000"]),
    ("values", "bench bandit: sizes whose arrays do not fit in memory", "riskloco bench bandit --worlds 5000000 --timing-reps 100000", 2, ["--trials, --horizons, --worlds, --timing-reps", "GiB of arrays", "of this machine's"]),
    ("values", "bench bandit: one trial (named an internal check)", "riskloco bench bandit --trials 1", 2, ["--trials", "[2, 1000000]", "got 1"]),
    ("values", "bench estimator: zero seconds (ZeroDivisionError)", "riskloco bench estimator --seconds 0", 2, ["--seconds", "(0, 86400]", "got 0"]),
    ("values", "bench env: zero seconds", "riskloco bench env --seconds 0", 2, ["--seconds", "got 0"]),
    ("values", "bench deploy: negative seconds", "riskloco bench deploy --seconds -1", 2, ["--seconds", "-1"]),
    ("values", "bench walk: zero minutes", "riskloco bench walk --max-minutes 0", 2, ["--max-minutes", "got 0"]),
    ("values", "bench peer: 10^5 threads", "riskloco bench peer --peer-threads 100000", 2, ["--peer-threads", "100000"]),
    ("values", "bench profile: zero update threads", "riskloco bench profile --before-update-threads 0", 2, ["--before-update-threads", "got 0"]),
    ("values", "bench sim: zero worlds", "riskloco bench sim --sizes 0", 2, ["--sizes", "0"]),
    ("values", "bench floor: a share above 1", "riskloco bench floor --target-share 2", 2, ["--target-share", "(0, 1]"]),
    ("values", "unknown command", "riskloco trian", 2, ["trian", "train"]),
    # -- files -------------------------------------------------------------------------------------
    ("files", "empty checkpoint", "riskloco evaluate EMPTY", 2, ["EMPTY", "empty (0 bytes)"]),
    ("files", "empty checkpoint", "riskloco export EMPTY", 2, ["EMPTY", "empty (0 bytes)"]),
    ("files", "empty checkpoint", "riskloco play EMPTY", 2, ["EMPTY", "empty (0 bytes)"]),
    ("files", "empty checkpoint", "riskloco select EMPTY", 2, ["EMPTY", "empty (0 bytes)"]),
    ("files", "empty checkpoint", "riskloco train --resume EMPTY", 2, ["EMPTY", "empty (0 bytes)"]),
    ("files", "random bytes", "riskloco evaluate RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "random bytes", "riskloco export RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "random bytes", "riskloco play RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "random bytes", "riskloco select RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "random bytes", "riskloco train --resume RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "truncated checkpoint", "riskloco evaluate GO2 TRUNC", 2, ["TRUNC", "corrupt, truncated"]),
    ("files", "truncated checkpoint", "riskloco train --resume TRUNC", 2, ["TRUNC", "corrupt, truncated"]),
    ("files", "crafted `__reduce__`", "riskloco evaluate CRAFTED", 2, ["CRAFTED", "refused", "system"]),
    ("files", "crafted `__reduce__`", "riskloco export CRAFTED", 2, ["CRAFTED", "refused", "system"]),
    ("files", "crafted `__reduce__`", "riskloco play CRAFTED", 2, ["CRAFTED", "refused", "system"]),
    ("files", "crafted `__reduce__`", "riskloco select CRAFTED", 2, ["CRAFTED", "refused", "system"]),
    ("files", "crafted `__reduce__`", "riskloco train --resume CRAFTED", 2, ["CRAFTED", "refused", "system"]),
    ("files", "not a riskloco checkpoint", "riskloco export FOREIGN", 2, ["FOREIGN", "not a riskloco-ckpt-v1 checkpoint"]),
    ("files", "checkpoint is a folder", "riskloco evaluate DIR", 2, ["DIR", "is a folder"]),
    ("files", "checkpoint missing", "riskloco export MISSING", 2, ["MISSING", "not found"]),
    ("files", "tiny-env checkpoint to a Go2 command", "riskloco evaluate TINY", 2, ["TINY", "riskloco/Tiny-v0", "riskloco/Go2Velocity-v0"]),
    ("files", "tiny-env checkpoint to a Go2 command", "riskloco select TINY GO2", 2, ["TINY", "riskloco/Tiny-v0", "riskloco/Go2Velocity-v0"]),
    ("files", "tiny-env checkpoint to a Go2 command", "riskloco play TINY", 2, ["TINY", "riskloco/Tiny-v0", "riskloco/Go2Velocity-v0"]),
    ("files", "bad checkpoint among good ones, checked first", "riskloco evaluate GO2 GO2 EMPTY --protocol smoke", 2, ["EMPTY", "empty"]),
    ("files", "all-NaN weights (evaluate printed a mean for them)", "riskloco evaluate NAN", 2, ["NAN", "model['", "non-finite", "cannot be used"]),
    ("files", "all-NaN weights (export passed them)", "riskloco export NAN --out policy.onnx", 2, ["NAN", "non-finite"]),
    ("files", "all-NaN weights resumed", "riskloco train --resume NAN --steps 100000", 2, ["NAN", "non-finite"]),
    ("files", "NaN in the observation normaliser", "riskloco evaluate NANNORM", 2, ["NANNORM", "obs_normalizer['var']", "non-finite"]),
    ("files", "normaliser missing though trained with one", "riskloco evaluate NONORM", 2, ["NONORM", "normalize_obs", "holds none"]),
    ("files", "normaliser of the wrong size", "riskloco export BADNORM", 2, ["BADNORM", "obs_normalizer", "the env's observations have 4"]),
    ("files", "negative iteration", "riskloco train --resume NEGITER --steps 100000", 2, ["NEGITER", "'iteration' is -5"]),
    ("files", "replay: missing CSV", "riskloco replay MISSING", 2, ["MISSING", "not found"]),
    ("files", "replay: CSV without the columns", "riskloco replay CSV", 2, ["CSV", "needs the column(s) 'policy', 'return'", "missing 'policy', 'return'"]),
    ("files", "study: bad checkpoint", "riskloco study robustness --checkpoints RANDOM", 2, ["RANDOM", "corrupt"]),
    ("files", "demo: bad checkpoint", "riskloco demo --checkpoints EMPTY", 2, ["EMPTY", "empty"]),
    ("files", "reproduce: family folder missing", "riskloco reproduce --family MISSING", 2, ["MISSING", "folder of checkpoints"]),
    ("files", "checkpoint is a FIFO (evaluate called it 'not found')", "riskloco evaluate PIPE", 2, ["checkpoint PIPE", "is a FIFO (named pipe), not a regular file"]),
    ("files", "checkpoint is a FIFO", "riskloco select PIPE", 2, ["checkpoint PIPE", "is a FIFO (named pipe)"]),
    ("files", "checkpoint is a FIFO", "riskloco export PIPE", 2, ["checkpoint PIPE", "is a FIFO (named pipe)"]),
    ("files", "checkpoint is a FIFO", "riskloco train --resume PIPE", 2, ["--resume PIPE", "is a FIFO (named pipe)"]),
    ("files", "CSV is a FIFO", "riskloco replay PIPE", 2, ["PIPE: is a FIFO (named pipe)"]),
    ("files", "checkpoint is a character device (evaluate called /dev/null 'not found')", "riskloco evaluate /dev/null", 2, ["checkpoint /dev/null", "is a character device, not a regular file"]),
    ("files", "checkpoint is a character device", "riskloco select /dev/null", 2, ["checkpoint /dev/null", "is a character device"]),
    ("files", "checkpoint is a character device", "riskloco train --resume /dev/null", 2, ["--resume /dev/null", "is a character device"]),
    ("files", "checkpoint is a dangling link", "riskloco evaluate DANGLING", 2, ["DANGLING", "is a dangling symbolic link"]),
    ("files", "checkpoint is a dangling link", "riskloco export DANGLING", 2, ["DANGLING", "is a dangling symbolic link"]),
    ("files", "checkpoint under a regular file", "riskloco evaluate FILE/x.pt", 2, ["FILE", "is a regular file, so nothing can be under it"]),
    ("files", "a checkpoint flag names the flag", "riskloco demo --checkpoints PIPE", 2, ["--checkpoints PIPE", "is a FIFO (named pipe)"]),
    ("files", "a checkpoint flag names the flag", "riskloco study robustness --checkpoints DANGLING", 2, ["--checkpoints DANGLING", "dangling symbolic link"]),
    ("files", "a checkpoint flag names the flag", "riskloco scenarios --effect PIPE", 2, ["--effect PIPE", "is a FIFO (named pipe)"]),
    ("files", "a policy flag names the flag", "riskloco bench contacts --policy DIR", 2, ["--policy DIR", "is a folder"]),
    ("files", "the same checkpoint twice (counted 128 episodes for 64)", "riskloco evaluate GO2 GO2", 2, ["GO2 is the same checkpoint as GO2", "counted twice", "give each checkpoint once"]),
    ("files", "the same checkpoint through a link", "riskloco evaluate GO2 GO2LINK", 2, ["GO2LINK is the same checkpoint as GO2", "sha256"]),
    ("files", "the same checkpoint as a byte-identical copy", "riskloco evaluate GO2 GO2COPY", 2, ["GO2COPY is the same checkpoint as GO2"]),
    ("files", "the same checkpoint as two arms", "riskloco select GO2COPY GO2", 2, ["GO2 is the same checkpoint as GO2COPY"]),
    ("files", "a deploy policy that is a folder", "riskloco deploy DIR --interface lo", 2, ["policy DIR", "is a folder"]),
    # -- data ----------------------------------------------------------------------------------------
    ("data", "corrupt .csv.gz (exit 1, 'Error -3 while decompressing', no file named)", "riskloco replay GZBAD", 2, ["GZBAD: is a corrupt gzip file"]),
    ("data", "truncated .csv.gz", "riskloco replay GZTRUNC", 2, ["GZTRUNC: is a truncated gzip file"]),
    ("data", "bytes that are no text", "riskloco replay BINCSV", 2, ["BINCSV: is not a text", "is not UTF-8"]),
    ("data", "a cell that is no number (no file, row or column named)", "riskloco replay CSVABC", 2, ["CSVABC: row 3 (line 4), column 'return'", "'abc' is not a number"]),
    ("data", "an empty cell", "riskloco replay CSVBLANK", 2, ["CSVBLANK", "row 2 (line 3), column 'return'", "'' is not a number"]),
    ("data", "a return of 1e308 (printed inf tables)", "riskloco replay CSVHUGE", 2, ["CSVHUGE", "row 2 (line 3), column 'return'", "'1e308' is outside the column's range", "[-1e+09, 1e+09]"]),
    ("data", "a return of inf", "riskloco replay CSVINF", 2, ["CSVINF", "row 1 (line 2)", "'inf' is not finite"]),
    ("data", "a header and no rows", "riskloco replay CSVHEAD", 2, ["CSVHEAD", "has a header but no rows"]),
    # -- outputs -----------------------------------------------------------------------------------
    ("outputs", "output under a regular file (train)", "riskloco train env:tiny --runner.log-dir FILE/runs", 2, ["FILE", "is a regular file"]),
    ("outputs", "output under a regular file (evaluate)", "riskloco evaluate GO2 --out FILE/eval", 2, ["FILE", "is a regular file"]),
    ("outputs", "output is a file (sweep)", "riskloco sweep --root FILE --steps 1000", 2, ["--root", "FILE", "is a regular file; give a folder"]),
    ("outputs", "output is a file (demo)", "riskloco demo --out FILE", 2, ["--out", "FILE", "is a regular file; give a folder"]),
    ("outputs", "output under a file (reproduce)", "riskloco reproduce --out FILE/x", 2, ["FILE", "is a regular file"]),
    ("outputs", "output under a file (select)", "riskloco select GO2 --out FILE/x", 2, ["FILE", "is a regular file"]),
    ("outputs", "play: wrong video suffix", "riskloco play --out clip.avi", 2, ["clip.avi", ".mp4"]),
    ("outputs", "export: wrong suffix", "riskloco export GO2 --out policy.txt", 2, ["policy.txt", ".onnx"]),
    ("outputs", "replay: output is the input log", "riskloco replay CSVOK --out CSVOK", 2, ["CSVOK", "is the input file", "overwrite"]),
    ("outputs", "replay: output is the input log through a link", "riskloco replay CSVOK --out CSVLINK", 2, ["CSVLINK", "is the input file"]),
    ("outputs", "export onto a character device (replaced the node with a file)", "riskloco export TINY --out CHARONNX", 2, ["--out CHARONNX", "is a character device; an output replaces only a regular file"]),
    ("outputs", "replay onto a character device (replaced the node with a file)", "riskloco replay CSVOK --out CHARCSV", 2, ["--out CHARCSV", "is a character device; an output replaces only a regular file"]),
    ("outputs", "play onto a FIFO", "riskloco play --out PIPE", 2, ["--out PIPE", "is a FIFO (named pipe); an output replaces only a regular file"]),
    ("outputs", "an output folder that is a dangling link ('file exists', exit 1)", "riskloco evaluate GO2 --out DANGLING", 2, ["--out DANGLING", "is a dangling symbolic link", "give a folder"]),
    ("outputs", "an output folder that is a device", "riskloco select GO2 --out /dev/null", 2, ["--out /dev/null", "is a character device; give a folder"]),
    ("outputs", "an output folder in /proc (exit 1)", "riskloco evaluate GO2 --out /proc/riskloco", 2, ["--out /proc/riskloco", "/proc cannot hold new files"]),
    ("outputs", "an output folder in /sys (exit 1)", "riskloco sweep --root /sys/riskloco --steps 1000", 2, ["--root /sys/riskloco", "/sys is not writable"]),
    ("outputs", "an output folder in /proc (train)", "riskloco train env:tiny --runner.log-dir /proc/runs", 2, ["--runner.log-dir /proc/runs", "/proc cannot hold new files"]),
    ("outputs", "an immutable output folder", "riskloco evaluate GO2 --out IMMUTABLE", 2, ["--out IMMUTABLE", "not writable (permission denied)"]),
    ("outputs", "a resume into an immutable checkpoints/ (noticed after training)", "riskloco train --resume IMMCKPT --steps 100000", 2, ["--runner.log-dir", "checkpoints", "not writable (permission denied)"]),
    ("outputs", "an empty output folder (wrote into the working directory)", "riskloco evaluate GO2 --out ''", 2, ["--out must be a path to an output folder", "got ''"]),
    ("outputs", "an empty run folder parent", "riskloco train env:tiny --runner.log-dir ''", 2, ["--runner.log-dir must be a path to an output folder", "got ''"]),
    ("outputs", "study risk: --records a regular file (noticed after the first run trained)", "riskloco study risk --records FILE", 2, ["--records FILE", "is a regular file; give a folder"]),
    ("outputs", "study training: --runs under a file", "riskloco study training --runs FILE/x", 2, ["--runs FILE/x", "is a regular file, so nothing can be under it"]),
    ("outputs", "deploy: --log under a file (noticed after work)", "riskloco deploy GO2 --interface lo --log FILE/x.jsonl", 2, ["--log FILE/x.jsonl", "is a regular file, so nothing can be under it"]),
    ("outputs", "sim-bridge: --record under a file (noticed at exit)", "riskloco sim-bridge --record FILE/x.npz", 2, ["--record FILE/x.npz", "is a regular file, so nothing can be under it"]),
    ("outputs", "sim-bridge: --record of the wrong kind", "riskloco sim-bridge --record x.txt", 2, ["--record x.txt", "must end in .npz"]),
    ("outputs", "bench walk: --out a regular file", "riskloco bench walk --out FILE", 2, ["--out FILE", "is a regular file; give a folder"]),
    # -- concurrency -------------------------------------------------------------------------------
    ("concurrency", "a training writes the run folder", "riskloco train env:tiny --runner.log-dir HELDRUNS --runner.run-name x", 2, ["HELDRUNS/x", "in use by another training (pid", "--runner.run-name"]),
    ("concurrency", "an evaluate writes --out", "riskloco evaluate GO2 --protocol smoke --out HELD", 2, ["HELD", "in use by another riskloco evaluate (pid"]),
    ("concurrency", "a study writes --out", "riskloco study robustness --checkpoints GO2 --out HELD", 2, ["HELD", "in use by another"]),
    ("concurrency", "a sweep runs on the root", "riskloco sweep --root HELD --steps 1000", 2, ["HELD", "in use by another", "--root"]),
    ("concurrency", "an export writes the .onnx", "riskloco export TINY --out HELDONNX", 2, ["HELDONNX", "in use by another riskloco export (pid"]),
    ("concurrency", "a replay writes --out", "riskloco replay CSVOK --out HELDCSV --trials 2 --blocks 5", 2, ["HELDCSV", "in use by another"]),
    # -- resume ------------------------------------------------------------------------------------
    ("resume", "another algorithm", "riskloco train --resume TINY --algo ppo --steps 100000", 2, ["TINY", "--algo", "'cvar-ppo' in the checkpoint", "'ppo' requested"]),
    ("resume", "another env", "riskloco train --resume TINY env:go2 --steps 100000", 2, ["TINY", "--env.id", "riskloco/Tiny-v0", "riskloco/Go2Velocity-v0"]),
    ("resume", "another network", "riskloco train --resume TINY --policy.hidden-dims 64 --steps 100000", 2, ["TINY", "--policy.hidden-dims"]),
    ("resume", "another env count", "riskloco train --resume TINY --env.num-envs 4 --steps 100000", 2, ["TINY", "--env.num-envs"]),
    ("resume", "another seed (rewrote the run's recorded seed)", "riskloco train --resume TINY --seed 7 --steps 100000", 2, ["TINY", "--seed", "0 in the checkpoint", "7 requested"]),
    ("resume", "a finished run", "riskloco train --resume TINY", 2, ["TINY", "nothing to continue", "--steps"]),
    ("resume", "an older numbered checkpoint in its own run folder (overwrote later history)", "riskloco train --resume TINYOLD --steps 100000", 2, ["TINYOLD", "iteration 1", "reached iteration 2", "overwrite", "--runner.run-name"]),
    ("resume", "a branch into a folder that holds a run", "riskloco train --resume TINYOLD --steps 100000 --runner.run-name k", 2, ["branch needs a new folder", "metrics.csv with 11 rows"]),
    ("resume", "a new run into a run folder that holds a checkpoint", "riskloco train env:tiny --runner.log-dir TINYRUNS --runner.run-name t", 2, ["already holds a run", "--resume"]),
    ("resume", "a new run into a folder with logs but no checkpoint (took it over)", "riskloco train env:tiny --runner.log-dir TINYRUNS --runner.run-name k", 2, ["TINYRUNS/k", "saved no checkpoint", "metrics.csv with 11 rows"]),
    ("resume", "a checkpoint without 'optimizer' (KeyError: 'optimizer')", "riskloco train --resume NOOPT --steps 100000", 2, ["checkpoint NOOPT cannot be resumed", "'optimizer' is missing"]),
    ("resume", "an optimiser state of the wrong type (AttributeError)", "riskloco train --resume BADOPT --steps 100000", 2, ["checkpoint BADOPT cannot be resumed", "'optimizer' should be a dict with 'state'"]),
    ("resume", "RNG states of the wrong type", "riskloco train --resume BADRNG --steps 100000", 2, ["checkpoint BADRNG cannot be resumed", "'rng'['torch'] should be a Tensor"]),
    ("resume", "every damaged part named at once", "riskloco train --resume BADPARTS --steps 100000", 2, ["checkpoint BADPARTS cannot be resumed", "'optimizer' is missing", "'learning_rate' should be a finite number > 0", "'algo_state' should be a dict"]),
    ("resume", "an optimiser of other parameter groups (torch's message, no file)", "riskloco train --resume BADGROUPS --steps 100000", 2, ["checkpoint BADGROUPS", "'optimizer' does not fit the network", "2 parameter group(s)"]),
    ("resume", "optimiser moments of another shape", "riskloco train --resume BADMOMENTS --steps 100000", 2, ["checkpoint BADMOMENTS", "'optimizer' state 'exp_avg'", "has shape (3,)"]),
    # -- environment -------------------------------------------------------------------------------
    ("environment", "a file-size limit while exporting (a truncated .onnx replaced a good one)", "ulimit -f 16; riskloco export GO2 --out ONNX", 1, ["ONNX", "file too large", "the previous policy.onnx is unchanged"]),
    ("environment", "stdout closed (a pipe into `head`)", "riskloco scenarios >CLOSED", 1, ["broken pipe"]),
    ("environment", "RISKLOCO_DEBUG=1 keeps the exit status of bad input, adds the traceback", "RISKLOCO_DEBUG=1 riskloco train --steps 0", 2, ["--total-steps", "Traceback"]),
    ("environment", "RISKLOCO_DEBUG=1 keeps the exit status of a held output", "RISKLOCO_DEBUG=1 riskloco sweep --root HELD --steps 1000", 2, ["in use by another", "Traceback"]),
]
# fmt: on

#: the capitals of the commands: the files the fixture makes
# fmt: off
NAMES = {
    "TINYRUNS": "the folder of `TINY`'s run and of `k`, a run killed before its first checkpoint (`config.json`, an 11-row `metrics.csv`)",
    "TINYOLD": "`TINY`'s run's first numbered checkpoint (`ckpt_000001.pt`; the run is at iteration 2)",
    "TINY": "a checkpoint trained on `riskloco/Tiny-v0` (the run's own `last.pt`, its run finished)",
    "EMPTY": "an empty `.pt` file",
    "RANDOM": "4 KB of random bytes",
    "TRUNC": "the first half of a real checkpoint",
    "CRAFTED": "a torch file whose pickle calls `os.system` through `__reduce__` (the test checks that the command it carries never ran)",
    "FOREIGN": "a torch file that is not a riskloco checkpoint",
    "NANNORM": "`TINY` with a NaN in its observation normaliser's variance",
    "NONORM": "`TINY` without its observation normaliser (its config says it was trained with one)",
    "BADNORM": "`TINY` with an observation normaliser for 7 observations (the env has 4)",
    "NEGITER": "`TINY` with iteration -5",
    "NAN": "`TINY` with every weight NaN",
    "GO2": "the shipped PPO policy",
    "DIR": "an existing folder",
    "FILE": "a regular file",
    "MISSING": "a path that does not exist",
    "CSVOK": "a CSV that `replay` can read",
    "CSVLINK": "a symbolic link to `CSVOK`",
    "CSV": "a CSV without the columns `replay` needs",
    "HELDRUNS": "a runs folder whose run `x` another process holds (its `.lock`)",
    "HELDONNX": "an `.onnx` path whose lock another process holds",
    "HELDCSV": "a `.csv` path whose lock another process holds",
    "HELD": "a folder whose lock another process holds (an evaluation, a sweep)",
    "ONNX": "a good `.onnx` file (exported from `TINY`), which must stay as it is",
    "CLOSED": "standard output is a pipe whose reader has gone",
    "PIPE": "a FIFO (named pipe) named `fifo.pt`",
    "DANGLING": "a symbolic link to a file that does not exist",
    "CHARONNX": "a character device node named `dev.onnx` (`/dev/null`'s numbers; a link to `/dev/null` where the test cannot make nodes), which must stay a device",
    "CHARCSV": "the same, named `dev.csv`",
    "GO2LINK": "a symbolic link to `GO2`",
    "GO2COPY": "a byte-identical copy of `GO2`",
    "GZBAD": "a `.csv.gz` whose bytes after the gzip header are random",
    "GZTRUNC": "the first half of a gzipped `CSVOK`",
    "BINCSV": "a `.csv` of random bytes",
    "CSVABC": "`CSVOK`'s first rows with the third return `abc`",
    "CSVBLANK": "a CSV whose second return is empty",
    "CSVHUGE": "a CSV whose second return is `1e308`",
    "CSVINF": "a CSV whose first return is `inf`",
    "CSVHEAD": "a CSV with the header `policy,return` and no rows",
    "IMMUTABLE": "a folder made immutable (`chattr +i`; the rows that need it are skipped where the test cannot)",
    "IMMCKPT": "`TINYOLD` in a copy of `TINY`'s run cut back to its first checkpoint, whose `checkpoints/` folder is immutable",
    "NOOPT": "`TINY` without its `optimizer`",
    "BADOPT": "`TINY` whose `optimizer` is a list",
    "BADRNG": "`TINY` whose `rng['torch']` is a number",
    "BADPARTS": "`TINY` without `optimizer`, with `learning_rate` -1 and `algo_state` a string",
    "BADGROUPS": "`TINY` whose optimiser state has its parameter group twice",
    "BADMOMENTS": "`TINY` whose optimiser moments of the first parameter have shape (3,)",
}
# fmt: on

#: how a command line starts when the case sets its environment
_PREFIX = re.compile(r"^(?:(RISKLOCO_DEBUG=1) |ulimit -f (\d+); )?riskloco (.*)$")


def _rows() -> list[tuple[int, str, str, str, int, list[str]]]:
    out, n = [], 0
    for cls in CLASSES:
        for c, case, cmd, code, frags in CASES:
            if c == cls:
                n += 1
                out.append((n, c, case, cmd, code, frags))
    return out


ROWS = _rows()


def render() -> str:
    """docs/CLI-ERRORS.md, from :data:`CASES`."""
    counts = {cls: sum(1 for r in ROWS if r[1] == cls) for cls in CLASSES}
    lines = [
        "# Bad input, unusable files and outputs, and what the CLI says",
        "",
        "<!-- generated from tests/test_cli_errors.py (CASES): run"
        " `python tests/test_cli_errors.py` to regenerate; a test fails when this file is out"
        " of date -->",
        "",
        "Every command checks its inputs (flags, files, checkpoints, output paths, the run",
        "folder's history) before it builds an env, simulates or writes anything. Bad input ends",
        "with **exit status 2** and one line `riskloco COMMAND: error: ...` that names the value,",
        "the file or the flag and what is allowed; no traceback. A flag tyro itself cannot parse",
        "(a misspelt option, `1e23` for an integer, a value outside a fixed choice) is reported",
        "by tyro in its box, also with exit status 2. Every config field and command flag",
        "declares its domain (`riskloco/domains.py`); `tests/test_domains.py` draws values",
        "outside each one (hypothesis) and checks the same for all of them.",
        "",
        "Paths are domains too (`riskloco/paths.py`): a flag or field declares the kind it",
        "names (`InputFile`, `Checkpoint`, `CsvFile`, `InputDir`, `OutputFile`, `OutputDir`),",
        "and after every value's domain the file system is asked, once per path, with one",
        "message per problem: `FLAG PATH: not found`, `is a folder`, `is a FIFO (named pipe)`,",
        "`is a character device`, `is a dangling symbolic link`, `X is a regular file, so",
        "nothing can be under it`, `is not readable`, `is empty (0 bytes)`, `X is not writable`,",
        "`X cannot hold new files` (/proc). A folder's writability is probed (an empty hidden",
        "file made and removed), so an immutable folder or a read-only or virtual file system is",
        "seen before any work. An output replaces only a regular file: a folder, a FIFO, a",
        "device or a socket at an output's path is refused up front and again at the moment of",
        "the write (`riskloco/io.py`).",
        "",
        "## Exit statuses",
        "",
        "One meaning everywhere:",
        "",
        "| status | meaning |",
        "|---|---|",
        "| 0 | done |",
        "| 2 | input the user can fix: a flag, a file or folder given (checked before any work), a checkpoint's or a data file's content, an output another process holds |",
        "| 1 | a failure of the environment while working: a full disk, a file-size limit, a permission or a file that changed under the command, a closed pipe, a lost Ray node or sweep trials that failed after their retries (a lost node alone is retried: `tests/sweep/test_cluster.py`), no OpenGL backend for `play`, anything unexpected (one line) |",
        "| 128 + n | stopped by signal n after saving where the command can: 130 Ctrl-C (SIGINT), 143 SIGTERM (`tests/test_concurrency.py`); `deploy` also 129 SIGHUP, 131 SIGQUIT, 148 SIGTSTP, each after damping |",
        "",
        "An OS error names the path and the cause, and the previous file is left as it was.",
        "`RISKLOCO_DEBUG=1` adds the traceback and keeps the exit status.",
        "",
        "The tables below are the test: `tests/test_cli_errors.py` runs every row in a fresh",
        "folder and checks the exit status, that each quoted fragment is in the message, that",
        "no traceback is printed (unless `RISKLOCO_DEBUG=1` asks for one), that no file was",
        "written and that the fixture files were not touched (a FIFO or a device is still one, a",
        "link points where it did). A row starting with `ulimit -f N;`",
        "runs in a child process with that file-size limit (N KiB). Names in capitals stand for",
        "files the test makes:",
        "",
    ]
    for name, text in NAMES.items():
        lines.append(f"* `{name}` {text};")
    lines[-1] = lines[-1][:-1] + "."
    total = sum(counts.values())
    summary = ", ".join(f"{cls} {n}" for cls, n in counts.items())
    lines += ["", f"**{total} cases**: {summary}.", ""]
    for cls, what in CLASSES.items():
        lines += [
            f"## {cls.capitalize()} ({counts[cls]})",
            "",
            what[0].upper() + what[1:] + ".",
            "",
        ]
        lines += ["| # | case | command | exit | the message contains |", "|---|---|---|---|---|"]
        for n, c, case, cmd, code, frags in ROWS:
            if c == cls:
                f = ", ".join(f"`{x}`" for x in frags)
                lines.append(f"| {n} | {case} | `{cmd}` | {code} | {f} |")
        lines.append("")
    return "\n".join(lines)


class _Payload:
    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


HOLDER = r"""
import fcntl, os, sys, time
fds = []
for p in sys.argv[1:]:
    label, path = p.split("=", 1)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.write(fd, f"{os.getpid()} {label}".encode())
    fds.append(fd)
print("held", flush=True)
time.sleep(3600)
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    """The files the table's capitals stand for (made once for the module); the held outputs'
    locks belong to a child process for the module's duration."""
    from riskloco.policies import shipped_family
    from riskloco.rl.export import export_onnx

    d = tmp_path_factory.mktemp("cli_error_files")
    go2 = next(p for p in shipped_family() if Path(p).stem == "ppo")
    runs = d / "runs"
    code = main(
        [
            "train",
            "env:tiny",
            "--env.num-envs",
            "8",
            "--ppo.num-steps",
            "8",
            "--policy.hidden-dims",
            "8",
            "--steps",
            "128",
            "--runner.save-interval",
            "1",
            "--runner.log-dir",
            str(runs),
            "--runner.run-name",
            "t",
            "--runner.no-progress",
            "--runner.no-tensorboard",
        ]
    )
    assert code == 0
    tiny = runs / "t" / "checkpoints" / "last.pt"
    killed = runs / "k"
    killed.mkdir()
    (killed / "config.json").write_text((runs / "t" / "config.json").read_text())
    (killed / "metrics.csv").write_text(
        "iteration,env_steps\n" + "".join(f"{i},{64 * i}\n" for i in range(1, 12))
    )
    ck = torch.load(tiny, weights_only=False)

    def variant(name: str, **change) -> Path:
        c = {**ck, **change}
        torch.save(c, d / name)
        return d / name

    nan = variant(
        "nan.pt", model={k: torch.full_like(v, float("nan")) for k, v in ck["model"].items()}
    )
    norm = ck["obs_normalizer"]
    nannorm = variant(
        "nannorm.pt", obs_normalizer={**norm, "var": norm["var"].clone().fill_(float("nan"))}
    )
    nonorm = variant("nonorm.pt", obs_normalizer=None)
    badnorm = variant(
        "badnorm.pt",
        obs_normalizer={
            "mean": torch.zeros(7, dtype=torch.float64),
            "var": torch.ones(7, dtype=torch.float64),
            "count": norm["count"],
        },
    )
    negiter = variant("negiter.pt", iteration=-5)
    (d / "empty.pt").write_bytes(b"")
    (d / "random.pt").write_bytes(os.urandom(4096))
    data = Path(go2).read_bytes()
    (d / "trunc.pt").write_bytes(data[: len(data) // 2])
    torch.save({"format": "riskloco-ckpt-v1", "x": _Payload(d / "CODE_RAN")}, d / "crafted.pt")
    torch.save({"weights": torch.zeros(3)}, d / "foreign.pt")
    (d / "folder").mkdir()
    (d / "file.txt").write_text("a regular file\n")
    (d / "bad.csv").write_text("a,b\n1,2\n")
    (d / "log.csv").write_text(
        "policy,return\n" + "".join(f"{'ab'[i % 2]},{i % 7}\n" for i in range(40))
    )
    (d / "link.csv").symlink_to(d / "log.csv")
    export_onnx(tiny, d / "policy.onnx", verbose=False)
    extra = _special_files(d, ck, go2, tiny, runs)
    held = {
        "HELD": d / "held",
        "HELDRUNS": d / "heldruns",
        "HELDONNX": d / "held.onnx",
        "HELDCSV": d / "held.csv",
    }
    held["HELD"].mkdir()
    (held["HELDRUNS"] / "x").mkdir(parents=True)
    locks = [
        f"riskloco evaluate={held['HELD'] / '.lock'}",
        f"training={held['HELDRUNS'] / 'x' / '.lock'}",
        f"riskloco export={d / '.held.onnx.lock'}",
        f"riskloco replay={d / '.held.csv.lock'}",
    ]
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, *locks], stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    yield {
        "root": str(d),
        "EMPTY": str(d / "empty.pt"),
        "RANDOM": str(d / "random.pt"),
        "TRUNC": str(d / "trunc.pt"),
        "CRAFTED": str(d / "crafted.pt"),
        "FOREIGN": str(d / "foreign.pt"),
        "TINY": str(tiny),
        "TINYOLD": str(runs / "t" / "checkpoints" / "ckpt_000001.pt"),
        "TINYRUNS": str(runs),
        "NAN": str(nan),
        "NANNORM": str(nannorm),
        "NONORM": str(nonorm),
        "BADNORM": str(badnorm),
        "NEGITER": str(negiter),
        "GO2": go2,
        "DIR": str(d / "folder"),
        "FILE": str(d / "file.txt"),
        "MISSING": str(d / "no_such_file.pt"),
        "CSV": str(d / "bad.csv"),
        "CSVOK": str(d / "log.csv"),
        "CSVLINK": str(d / "link.csv"),
        "ONNX": str(d / "policy.onnx"),
        **{k: str(v) for k, v in held.items()},
        **extra,
    }
    holder.kill()
    holder.wait()
    for folder in (d / "immutable", d / "immruns" / "t" / "checkpoints"):
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)


def _special_files(d: Path, ck: dict, go2: str, tiny: Path, runs: Path) -> dict[str, str]:
    """The fixture's FIFOs, devices, links, damaged data files and checkpoints (see NAMES)."""
    import gzip
    import shutil
    import stat

    out: dict[str, str] = {}
    os.mkfifo(d / "fifo.pt")
    (d / "dangling.pt").symlink_to(d / "gone.pt")
    for key, name in (("CHARONNX", "dev.onnx"), ("CHARCSV", "dev.csv")):
        try:
            os.mknod(d / name, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except (PermissionError, OSError):
            (d / name).symlink_to("/dev/null")
        out[key] = str(d / name)
    (d / "go2link.pt").symlink_to(go2)
    shutil.copyfile(go2, d / "go2copy.pt")
    (d / "gzbad.csv.gz").write_bytes(b"\x1f\x8b\x08\x00\x00\x00\x00\x00" + os.urandom(256))
    good = gzip.compress((d / "log.csv").read_bytes())
    (d / "gztrunc.csv.gz").write_bytes(good[: len(good) // 2])
    (d / "bin.csv").write_bytes(bytes(range(128, 256)) * 8)
    (d / "abc.csv").write_text("policy,return\na,1\nb,2\na,abc\nb,3\n")
    (d / "blank.csv").write_text("policy,return\na,1\nb,\n")
    (d / "huge.csv").write_text("policy,return\na,1\nb,1e308\n")
    (d / "inf.csv").write_text("policy,return\na,inf\nb,1\n")
    (d / "head.csv").write_text("policy,return\n")
    imm = d / "immutable"
    imm.mkdir()
    # a copy of TINY's run at its first checkpoint, its checkpoints/ immutable
    run = d / "immruns" / "t"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copyfile(runs / "t" / "config.json", run / "config.json")
    shutil.copyfile(runs / "t" / "checkpoints" / "ckpt_000001.pt", run / "checkpoints" / "last.pt")
    immutable = all(
        subprocess.run(["chattr", "+i", str(f)], capture_output=True).returncode == 0
        for f in (imm, run / "checkpoints")
    )
    out["IMMUTABLE"] = str(imm) if immutable else ""
    out["IMMCKPT"] = str(run / "checkpoints" / "last.pt") if immutable else ""

    def variant(name: str, drop: tuple[str, ...] = (), **change) -> str:
        c = {k: v for k, v in {**ck, **change}.items() if k not in drop}
        torch.save(c, d / name)
        return str(d / name)

    opt = ck["optimizer"]
    first = opt["param_groups"][0]["params"][0]
    moments = {**opt["state"][first], "exp_avg": torch.zeros(3), "exp_avg_sq": torch.zeros(3)}
    out.update(
        PIPE=str(d / "fifo.pt"),
        DANGLING=str(d / "dangling.pt"),
        GO2LINK=str(d / "go2link.pt"),
        GO2COPY=str(d / "go2copy.pt"),
        GZBAD=str(d / "gzbad.csv.gz"),
        GZTRUNC=str(d / "gztrunc.csv.gz"),
        BINCSV=str(d / "bin.csv"),
        CSVABC=str(d / "abc.csv"),
        CSVBLANK=str(d / "blank.csv"),
        CSVHUGE=str(d / "huge.csv"),
        CSVINF=str(d / "inf.csv"),
        CSVHEAD=str(d / "head.csv"),
        NOOPT=variant("noopt.pt", drop=("optimizer",)),
        BADOPT=variant("badopt.pt", optimizer=[1, 2]),
        BADRNG=variant("badrng.pt", rng={**ck["rng"], "torch": 5}),
        BADPARTS=variant("badparts.pt", drop=("optimizer",), learning_rate=-1.0, algo_state="cvar"),
        BADGROUPS=variant(
            "badgroups.pt",
            optimizer={**opt, "param_groups": opt["param_groups"] + opt["param_groups"]},
        ),
        BADMOMENTS=variant(
            "badmoments.pt", optimizer={**opt, "state": {**opt["state"], first: moments}}
        ),
    )
    return out


def _tree(root: Path) -> dict[str, tuple]:
    """Every entry under ``root``: a regular file's mtime and bytes, a link's target, and the
    kind of anything else (a FIFO or a device must stay one)."""
    import stat

    out: dict[str, tuple] = {}
    for p in root.rglob("*"):
        st = os.lstat(p)
        key = str(p.relative_to(root))
        if stat.S_ISLNK(st.st_mode):
            out[key] = ("link", os.readlink(p))
        elif stat.S_ISREG(st.st_mode):
            out[key] = (st.st_mtime, p.read_bytes())
        elif not stat.S_ISDIR(st.st_mode):
            out[key] = ("kind", stat.S_IFMT(st.st_mode), st.st_rdev)
    return out


def test_the_table_is_complete_and_the_doc_is_generated_from_it():
    assert len(ROWS) >= 120
    assert set(CLASSES) == {r[1] for r in ROWS}, "every class has cases"
    for _, _, case, cmd, code, frags in ROWS:
        assert _PREFIX.match(cmd), cmd
        assert code in (1, 2) and frags, case
    assert DOC.read_text() == render(), (
        "docs/CLI-ERRORS.md is out of date: python tests/test_cli_errors.py"
    )


def _run_child(
    argv: list[str], cwd: Path, fsize_kib: int | None, closed_stdout: bool
) -> tuple[int, str]:
    """``python -m riskloco.cli ARGV`` in a child process (a file-size limit, a closed pipe)."""
    import resource

    def limit() -> None:
        if fsize_kib is not None:
            resource.setrlimit(
                resource.RLIMIT_FSIZE,
                (fsize_kib * 1024, resource.getrlimit(resource.RLIMIT_FSIZE)[1]),
            )

    proc = subprocess.Popen(
        [sys.executable, "-m", "riskloco.cli", *argv],
        cwd=cwd,
        stdout=subprocess.PIPE if closed_stdout else subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=limit,
        text=True,
    )
    if closed_stdout:
        proc.stdout.close()  # the reader goes before the command writes anything
    err = proc.stderr.read()
    return proc.wait(timeout=300), err


@pytest.mark.parametrize(
    "num, cls, case, cmd, code, frags", ROWS, ids=[f"{r[0]}-{r[1]}-{r[2]}" for r in ROWS]
)
def test_bad_input(num, cls, case, cmd, code, frags, files, tmp_path, monkeypatch, capsys):
    pattern = re.compile(r"\b(" + "|".join(sorted(NAMES, key=len, reverse=True)) + r")\b")
    debug, fsize, rest = _PREFIX.match(cmd).groups()
    tokens = shlex.split(rest)
    closed = tokens[-1] == ">CLOSED"
    tokens = tokens[:-1] if closed else tokens
    argv = [pattern.sub(lambda m: files[m.group(1)], tok) for tok in tokens]
    want = [pattern.sub(lambda m: files[m.group(1)], f) for f in frags]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RISKLOCO_DEBUG", raising=False)
    if debug:
        monkeypatch.setenv("RISKLOCO_DEBUG", "1")
    if any(files.get(n) == "" for n in pattern.findall(rest)):
        pytest.skip("needs an immutable folder (chattr +i as root)")
    fixture_root = Path(files["root"])
    before = _tree(fixture_root)
    if fsize or closed:
        got, text = _run_child(argv, tmp_path, int(fsize) if fsize else None, closed)
    else:
        got = main(argv)
        out = capsys.readouterr()
        text = out.out + out.err
    assert got == code, f"#{num} {case}: exit {got}, expected {code}\n{text}"
    if not debug:
        assert "Traceback" not in text, text
        errors = [ln for ln in text.splitlines() if ln.startswith("riskloco ")]
        assert len(errors) <= 1, text
    for f in want:
        assert f in text, f"#{num} {case}: {f!r} not in the message:\n{text}"
    assert list(tmp_path.iterdir()) == [], f"#{num} wrote {list(tmp_path.rglob('*'))}"
    assert _tree(fixture_root) == before, f"#{num} changed files of the fixtures"
    assert not (fixture_root / "CODE_RAN").exists(), "the crafted checkpoint ran code"


if __name__ == "__main__":  # regenerate docs/CLI-ERRORS.md from CASES
    DOC.write_text(render())
    print(f"wrote {DOC} ({len(ROWS)} cases)")
