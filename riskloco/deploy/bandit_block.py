"""Online selection on the robot, the control loop's plug-in (``--family ... --select eb-ucb
--block-steps T``): Algorithm 2 in blocks of T control steps. Each block runs the arm the
bandit picks; every step's :class:`riskloco.deploy.signals.HardwareReward` goes into the
block (:class:`riskloco.bandit.selector.BlockSchedule`, as in simulation), and at its end
the bandit is updated and picks the next arm. The control loop
(:class:`riskloco.deploy.control.ControlLoop`) calls :meth:`BanditBlocks.start` on the
policy's first tick, :meth:`BanditBlocks.step` on every later one and
:meth:`BanditBlocks.end_of_run` when the run ends."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from riskloco.deploy.control import Tick
    from riskloco.deploy.robot import RobotState
    from riskloco.deploy.safety import EventLog
    from riskloco.deploy.signals import HardwareReward

__all__ = ["BanditBlocks"]


class BanditBlocks:
    """``bandit`` (a scalar bandit of :func:`riskloco.bandit.make`, one arm per name in
    ``names``) in blocks of ``block_steps``, each step scored by ``reward``. :attr:`blocks`
    holds the ended blocks' records (``block, arm, policy, return, steps, counts``)."""

    def __init__(
        self,
        bandit: Any,
        names: list[str],
        block_steps: int,
        reward: HardwareReward,
        events: EventLog,
    ):
        from riskloco.bandit.selector import BlockSchedule

        self.names = list(names)
        self.bandit = bandit
        self.schedule = BlockSchedule(bandit, block_steps)
        self.reward = reward
        self.events = events
        self.blocks: list[dict[str, Any]] = []

    def start(self) -> int:
        """A new block: the bandit's arm for it (logged)."""
        arm = int(self.schedule.start())
        self.events("block_start", arm=arm, policy=self.names[arm], block=len(self.blocks))
        return arm

    def step(
        self, arm: int, tick: Tick, rs: RobotState, action: np.ndarray, last_action: np.ndarray
    ) -> int | None:
        """The step's reward (``arm``'s policy took ``action`` after ``last_action``; ``rs``
        and ``tick`` the state it led to) into the block; at the block's end the block is
        recorded and the next block's arm returned (None while the block runs)."""
        reward = self.reward(
            cmd=tick.command,
            v_b=rs.base_lin_vel_b,
            gyro=tick.state.gyro,
            grav=rs.projected_gravity_b,
            action=action.astype(np.float64),
            last_action=last_action.astype(np.float64),
            tau_est=tick.state.tau_est,
        )
        if not self.schedule.add(reward):
            return None
        self._end_block(arm)
        return self.start()

    def _end_block(self, arm: int) -> None:
        """The block that just ended (the bandit already has its return), recorded."""
        rec = {
            "block": len(self.blocks),
            "arm": arm,
            "policy": self.names[arm],
            "return": float(self.schedule.ret),
            "steps": self.schedule.steps,
            "counts": np.asarray(self.bandit.counts).tolist(),
        }
        self.blocks.append(rec)
        self.events("block", **rec)

    def end_of_run(self, arm: int) -> None:
        """The run ends: a block under way is logged as aborted (the bandit never sees it)."""
        if self.schedule.steps:
            self.events("block_aborted", arm=arm, steps=self.schedule.steps, reason="end of run")
