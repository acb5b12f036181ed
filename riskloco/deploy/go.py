"""The operator's goes (:mod:`riskloco.deploy.operator` reads the remote and the keyboard):
the first before the ramp (:func:`wait_go`: the remote's START or Enter; B or any other key
aborts, nothing sent), the second after the stand (:class:`PolicyGo`: the remote's A or
Enter, and at least ``stand_s``), and the dry run's state lines (:func:`dry_run`). ``yes``
skips both goes; the stops stay."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from riskloco.deploy.link import RobotLink
    from riskloco.deploy.runner import DeployConfig
    from riskloco.deploy.safety import EventLog

__all__ = ["wait_go", "dry_run", "PolicyGo"]


def wait_go(cfg: DeployConfig, link: RobotLink, events: EventLog) -> bool:
    """The operator's go before the ramp (the remote's START or Enter; ``yes`` skips it);
    then the ramp starts. False when the operator aborted (B or another key: nothing was
    sent)."""
    kb = link.keyboard.mode if link.keyboard is not None else "off"
    events(
        "waiting_for_go",
        phase="ramp",
        prompt=f"press START on the remote or Enter here to start the {cfg.safety.ramp_s:g} s "
        "ramp to the home pose (B or any other key: abort, nothing is sent)",
        keyboard=kb,
        remote=link.remote.describe(),
    )
    if cfg.yes:
        events("go", phase="ramp", by="--yes")
    elif not _wait_first_go(cfg, link, events):
        return False
    now = time.perf_counter()
    link.feed_safety(now)
    link.safety.start_ramp(now)
    return True


def _wait_first_go(cfg: DeployConfig, link: RobotLink, events: EventLog) -> bool:
    """Wait for the remote's START or Enter (a go while rt/lowstate is older than the
    watchdog's time is ignored, logged); False when the operator aborted."""
    remote, keyboard = link.remote, link.keyboard
    seen = remote.describe()
    if (keyboard is None or not keyboard.available) and (
        seen["lowstate_bytes"] == "all zero" and not seen["wirelesscontroller_samples"]
    ):
        events(
            "warning",
            message="no keyboard and nothing from the remote yet: only the remote's "
            "START can give the go (Ctrl-C ends the wait; scripts pass --yes)",
        )
    remote.take_pressed()
    if keyboard is not None:
        keyboard.clear_go()
    while True:
        now = time.perf_counter()
        link.feed_safety(now)
        who = link.stop_request()
        if who is not None:
            events("aborted", phase="ramp", by=who, sent="nothing")
            return False
        by = "remote START" if "start" in remote.take_pressed() else None
        if keyboard is not None and keyboard.take_go():
            by = "keyboard Enter"
        if by is not None:
            age = now - link.low.latest()[1]
            if age <= cfg.safety.watchdog_s:
                events("go", phase="ramp", by=by)
                return True
            events("go_ignored", by=by, reason=f"rt/lowstate is {1e3 * age:.0f} ms old")
        link.status(now, "waiting for the go")
        link.check_state_flows(now)
        time.sleep(0.01)


def dry_run(cfg: DeployConfig, link: RobotLink, events: EventLog) -> None:
    """The state lines until ``duration_s`` or a stop; nothing is sent."""
    t0 = time.perf_counter()
    end = None if cfg.duration_s is None else t0 + cfg.duration_s
    events(
        "dry_run",
        message=f"nothing is sent; the state every {cfg.status_every_s:g} s until "
        + ("a stop" if end is None else f"{cfg.duration_s:g} s have passed or a stop")
        + " (the remote's B, any key, Ctrl-C)",
    )
    while True:
        now = time.perf_counter()
        link.feed_safety(now)
        who = link.stop_request()
        if who is not None:
            events("dry_run_stop", by=who)
            break
        link.status(now, "dry run")
        if end is not None and now >= end:
            break
        link.check_state_flows(now)
        time.sleep(0.01)


class PolicyGo:
    """The second go, after the ramp: :meth:`start_stand` as the stand begins (the go latched
    from then), :meth:`ready` on every tick of the stand."""

    def __init__(self, cfg: DeployConfig, link: RobotLink, events: EventLog):
        self.cfg = cfg
        self.link = link
        self.events = events
        self.stand_end: float | None = None  # when the stand may end (set as it begins)
        self.by: str | None = None  # who gave the go

    def start_stand(self, now: float) -> None:
        """The stand begins: at least ``stand_s``, and the second go latched from now."""
        self.stand_end = now + self.cfg.stand_s
        self.events(
            "waiting_for_go",
            phase="policy",
            prompt="standing: press A on the remote or Enter here to start the "
            "policy (B or any other key: damping)",
            at_least_s=self.cfg.stand_s,
        )
        self.link.remote.take_pressed()
        if self.link.keyboard is not None:
            self.link.keyboard.clear_go()

    def ready(self, now: float) -> bool:
        """The second go (the remote's A or Enter, latched since the stand began; ``yes``
        skips it), and at least ``stand_s`` of standing."""
        keyboard = self.link.keyboard
        if self.by is None:
            if self.cfg.yes:
                self.by = "--yes"
            else:
                if "A" in self.link.remote.take_pressed():
                    self.by = "remote A"
                if keyboard is not None and keyboard.take_go():
                    self.by = "keyboard Enter"
            if self.by is None:
                self.link.status(now, "standing, waiting for the go")
        if now < self.stand_end or self.by is None:
            return False
        self.events("go", phase="policy", by=self.by)
        return True
