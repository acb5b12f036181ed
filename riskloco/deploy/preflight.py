"""The checks before anything moves (nothing is sent in them; a failure raises
:class:`DeployRefused`): the first valid ``rt/lowstate``, the motion switcher (no built-in
controller owns the motors, or ``release_sport_mode`` releases it), and the velocity source
delivering (see :mod:`riskloco.deploy.runner`'s docstring)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from riskloco.deploy import sdk

if TYPE_CHECKING:
    from riskloco.deploy.link import RobotLink
    from riskloco.deploy.runner import DeployConfig
    from riskloco.deploy.safety import EventLog

__all__ = ["DeployRefused", "Preflight"]


class DeployRefused(RuntimeError):
    """A check before anything moved failed; nothing was sent."""


class Preflight:
    """The three checks in turn (:meth:`run`); :attr:`mode` is what the motion switcher said
    (None before it was asked)."""

    def __init__(self, cfg: DeployConfig, link: RobotLink, events: EventLog):
        self.cfg = cfg
        self.link = link
        self.events = events
        self.mode: dict[str, Any] | None = None

    def run(self) -> None:
        """The first state, the motion switcher, the velocity source."""
        self.wait_first_state()
        self.check_motion_switcher()
        self.check_velocity_source()

    def wait_first_state(self) -> None:
        """The first rt/lowstate within ``connect_timeout_s`` (a ``waiting`` line every 2 s),
        handed to the safety layer."""
        cfg, low = self.cfg, self.link.low
        t0 = time.perf_counter()
        nxt = t0 + 2.0
        while True:
            if low.wait_newer(0, min(nxt, t0 + cfg.connect_timeout_s)):
                self.link.feed_safety(time.perf_counter())
                return
            now = time.perf_counter()
            if now >= t0 + cfg.connect_timeout_s:
                raise DeployRefused(
                    f"no {sdk.TOPIC_LOWSTATE} on interface {cfg.interface!r}, domain "
                    f"{cfg.domain_id} within {cfg.connect_timeout_s:g} s (nothing was "
                    "sent): check the cable and the PC's address (192.168.123.x), the interface "
                    "name, and that the robot (or `riskloco sim-bridge`) runs on this domain"
                )
            self.events("waiting", topic=sdk.TOPIC_LOWSTATE, waited_s=now - t0)
            nxt = now + 2.0

    def check_motion_switcher(self) -> None:
        """No built-in controller may own the motors (the motion switcher's CheckMode);
        ``release_sport_mode`` releases one as Unitree's examples do."""
        cfg = self.cfg
        if not cfg.mode_check:
            self.mode = {"checked": False}
            self.events(
                "motion_switcher", checked=False,
                warning="--skip-mode-check: the operator vouches that the sport mode is off",
            )  # fmt: skip
            return
        ms = sdk.MotionSwitcher(self.link.part)
        try:
            form, name = ms.check_mode(cfg.mode_timeout_s)
        except sdk.RpcTimeout as e:
            raise DeployRefused(
                f"{e}: cannot tell whether the Go2's sport mode is released (nothing was sent). "
                "The motion switcher runs on Go2 firmware 1.1 and later; on firmware without it, "
                "release the sport mode with the Unitree app and pass --skip-mode-check"
            ) from e
        self.mode = {"checked": True, "form": form, "name": name, "released_by_deploy": False}
        self.events("motion_switcher", form=form, name=name, released=not name)
        if not name:
            return
        if not cfg.release_sport_mode:
            raise DeployRefused(
                f"the Go2's built-in controller {name!r} owns the motors (motion switcher "
                "CheckMode): the policy and it would both drive them. Release it: add "
                "--release-sport-mode (StandDown, then ReleaseMode, as Unitree's examples do), "
                "or switch it off in the Unitree app; nothing was sent"
            )
        self._release_sport_mode(ms, name)

    def _release_sport_mode(self, ms: Any, name: str) -> None:
        """StandDown (the sport service), then ReleaseMode, until CheckMode names no mode
        (each attempt polled for 2 s), or :class:`DeployRefused` after
        ``release_timeout_s``."""
        cfg = self.cfg
        t0 = time.perf_counter()
        self.events(
            "sport_mode_release", mode=name,
            how="StandDown (sport service), then ReleaseMode, until CheckMode names no mode",
        )  # fmt: skip
        attempt = 0
        while True:
            attempt += 1
            try:
                sd: Any = ms.stand_down(timeout=1.0)
            except sdk.RpcTimeout:
                sd = "no answer"
            try:
                rel: Any = ms.release_mode(cfg.mode_timeout_s)
            except sdk.RpcTimeout:
                rel = "no answer"
            poll_end = time.perf_counter() + 2.0
            while True:
                time.sleep(0.25)
                _, now_name = ms.check_mode(cfg.mode_timeout_s)
                if not now_name or time.perf_counter() >= poll_end:
                    break
            self.events(
                "sport_mode_release", attempt=attempt, stand_down=sd, release_mode=rel,
                mode_now=now_name,
            )  # fmt: skip
            if not now_name:
                self.mode.update(name="", released_by_deploy=True, was=name)
                self.events(
                    "sport_mode_released", was=name, seconds=time.perf_counter() - t0,
                    message=f"released the sport mode {name!r}: CheckMode names no mode",
                )  # fmt: skip
                return
            if time.perf_counter() - t0 > cfg.release_timeout_s:
                raise DeployRefused(
                    f"the sport mode is still {now_name!r} after {attempt} StandDown + "
                    f"ReleaseMode attempts in {cfg.release_timeout_s:g} s; release it with the "
                    "Unitree app; nothing was sent"
                )

    def check_velocity_source(self) -> None:
        """The velocity source must deliver before anything moves: the estimator a finite
        estimate after at least 20 updates, or (``sport``) a fresh rt/sportmodestate, within
        ``source_timeout_s``."""
        cfg, link = self.cfg, self.link
        est = link.estimator
        src = cfg.velocity_source
        end = time.perf_counter() + cfg.source_timeout_s
        while True:
            now = time.perf_counter()
            v_est = est.velocity_b()
            est_ok = (
                est.updates >= 20
                and bool(np.all(np.isfinite(v_est)))
                and link.low.hook_error is None
            )
            sm, st, _ = link.sport.latest()
            sport_ok = sm is not None and now - st <= max(cfg.safety.watchdog_s, 0.1)
            if (src == "sport" and sport_ok) or (src != "sport" and est_ok):
                break
            if now >= end:
                if src == "sport":
                    raise DeployRefused(
                        f"--velocity-source sport: no {sdk.TOPIC_SPORTSTATE} within "
                        f"{cfg.source_timeout_s:g} s (a Go2 whose sport mode is released does not "
                        "publish it): use --velocity-source estimator (the default) or auto; "
                        "nothing was sent"
                    )
                raise DeployRefused(
                    f"the estimator has no valid estimate after {cfg.source_timeout_s:g} s "
                    f"({est.updates} updates, {link.est_rejected} states rejected, "
                    f"error: {link.low.hook_error}); nothing was sent"
                )
            time.sleep(0.01)
        self.events(
            "velocity_source_check",
            source=src,
            estimator_updates=est.updates,
            v_est=est.velocity_b(),
            sportmodestate="arrives" if sport_ok else "absent",
        )
