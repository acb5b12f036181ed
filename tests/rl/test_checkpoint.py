"""The one policy-fits-env check (:func:`riskloco.rl.checkpoint.check_policy_fits`) that
evaluate, the studies, deploy and ``check_checkpoint_env`` share."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from riskloco.rl.checkpoint import CheckpointError, check_checkpoint_env, check_policy_fits

GO2 = "riskloco/Go2Velocity-v0"


def test_a_fitting_policy_passes_in_every_form():
    spec = {"env_id": GO2, "num_obs": 48, "num_actions": 12}
    check_policy_fits(spec, "a.pt", GO2, 48, 12)
    check_policy_fits(SimpleNamespace(env_spec=spec), "a.pt", GO2, 48, 12)
    check_policy_fits(SimpleNamespace(), "hand-built", GO2, 48, 12)  # no spec: not checked
    check_policy_fits({"num_obs": 48, "num_actions": 12}, "a.onnx", GO2, 48, 12)  # no env id
    check_checkpoint_env({"env_spec": spec}, "a.pt", GO2, 48, 12, "evaluate")


def test_another_env_is_refused_naming_the_file_both_envs_and_sizes():
    spec = {"env_id": "riskloco/Tiny-v0", "num_obs": 4, "num_actions": 2}
    with pytest.raises(CheckpointError) as e:
        check_policy_fits(spec, "runs/x/last.pt", GO2, 48, 12, command="deploy")
    msg = str(e.value)
    assert msg == (
        "checkpoint runs/x/last.pt was trained on riskloco/Tiny-v0 (obs 4, actions 2); "
        f"deploy needs a {GO2} policy (obs 48, actions 12)"
    )
    assert isinstance(e.value, ValueError)
    with pytest.raises(CheckpointError, match=r"last\.pt was trained on riskloco/Tiny-v0"):
        check_checkpoint_env({"env_spec": spec}, "last.pt", GO2, 48, 12, "evaluate")


@pytest.mark.parametrize(
    "obs, act",
    [(45, 12), (48, 8), ("batch", 12), (48, None)],
)
def test_other_sizes_are_refused_naming_what_was_found_and_needed(obs, act):
    spec = {"num_obs": obs} if act is None else {"num_obs": obs, "num_actions": act}
    if act is None:  # an absent size is not checked
        check_policy_fits(spec, "p.onnx", GO2, 48, 12)
        return
    with pytest.raises(CheckpointError) as e:
        check_policy_fits(spec, "p.onnx", GO2, 48, 12, kind="ONNX policy")
    assert str(e.value) == (
        f"ONNX policy p.onnx expects obs {obs} and actions {act}; the {GO2} env here has "
        "obs 48 and actions 12 (trained on another version of the env?)"
    )


def test_evaluate_uses_the_same_check():
    from riskloco.studies.core import evaluate

    assert evaluate.check_policy_fits is check_policy_fits


def test_levels_by_file_groups_one_files_levels_whatever_the_spelling(tmp_path, monkeypatch):
    from riskloco.rl.checkpoint import levels_by_file

    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    a = tmp_path / "runs" / "a.pt"
    at = tmp_path / "x@y.pt"  # a file whose name holds an '@'
    for f in (a, at):
        f.write_bytes(b"x")
    specs = ["runs/a.pt@0.25", "./runs/a.pt@0.05", f"{a}@0.25", "b.pt@1", str(at), "a.pt"]
    groups = levels_by_file(specs + ["gone@file/last.pt"])  # no level after its '@': left out
    assert groups == {
        str(a): {0.25: "runs/a.pt@0.25", 0.05: "./runs/a.pt@0.05"},  # the first spec at a level
        str(tmp_path / "b.pt"): {1.0: "b.pt@1"},
    }
    assert list(groups) == [str(a), str(tmp_path / "b.pt")]  # in the order given
    assert levels_by_file(["a.pt", str(at)]) == {}
