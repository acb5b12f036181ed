"""The batched Go2 velocity-tracking environment (the paper's Problem Statement).

State the MDP terms read (all ``[N, ...]`` torch tensors on ``env.device``, the engine's):

``frame``                 the :class:`riskloco.sim.SimFrame` after the last physics step
``commands[N,3]``         (vx, vy, yaw rate) command, base frame
``actions[N,12]``         the policy action of this step (clipped); ``last_actions`` the one before
``joint_acc[N,12]``       finite-difference joint acceleration over the control step
``feet_first_contact``    ``[N,4]`` float, 1 where a foot touched down this step
``feet_last_air_time``    ``[N,4]`` air time of the flight that just ended (seconds)
``default_joint_pos[12]`` the nominal standing pose

Every MDP term is declared once (:mod:`riskloco.envs.mdp.terms`): rewards on
:class:`~riskloco.envs.config.RewardsConfig`, terminations in
:mod:`riskloco.envs.mdp.terminations` (trunk contact, tilt beyond a limit, base too low,
physics diverged; the time-out is a truncation, never merged with them), events (reset
randomisation, pushes, per-world model parameters) in :mod:`riskloco.envs.mdp.events`, the
command curriculum in :mod:`riskloco.envs.mdp.commands`. This class wires them together.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.mdp import events, terminations
from riskloco.envs.mdp import observations as obs_terms
from riskloco.envs.mdp.commands import CommandManager, curriculum_terms
from riskloco.envs.mdp.terms import EventManager, TerminationManager, reward_terms
from riskloco.envs.perturbations import ActionDelay, build_obs_transforms
from riskloco.robots import get_robot
from riskloco.sim.engine import make_engine


class VelocityEnv:
    """N worlds of a robot (the config's ``robot``: the Go2 by default) tracking random
    velocity commands. See the module docstring."""

    num_actions = 12
    num_obs = obs_terms.OBS_DIM
    num_critic_obs = obs_terms.OBS_DIM
    device = torch.device("cpu")
    """where the env's tensors live: the engine's device (set per instance)."""

    def __init__(self, cfg: VelocityEnvConfig | None = None, **overrides):
        from riskloco.envs.scenarios import apply_scenario

        cfg = cfg or VelocityEnvConfig()
        if overrides:
            cfg = replace(cfg, **overrides)
        cfg = apply_scenario(cfg)
        cfg.validate()
        self.cfg = cfg
        self.num_envs = cfg.num_envs
        self.robot = get_robot(cfg.robot)
        self.sim = make_engine(
            cfg.sim, num_worlds=cfg.num_envs, seed=int(cfg.seed), robot=self.robot
        )
        self.device = dev = self.sim.device
        self.gen = torch.Generator(device=dev).manual_seed(int(cfg.seed))
        self.control_dt = self.sim.control_dt
        self.flat_ground = cfg.sim.scene.kind == "plane"
        self.max_episode_steps = cfg.max_episode_steps
        n = self.num_envs
        self.default_joint_pos = torch.as_tensor(
            self.robot.default_joint_pos, dtype=torch.float32
        ).to(dev)
        self.joint_ranges = torch.as_tensor(self.robot.joint_range_array, dtype=torch.float32).to(
            dev
        )
        self.commands_mgr = CommandManager(cfg.commands, n, self.control_dt, self.gen)
        p = cfg.perturbations
        self.kp = torch.full((n, 12), 25.0, device=dev)
        self.kd = torch.full((n, 12), 0.5, device=dev)
        self.obs_transforms = build_obs_transforms(p, n, self.num_obs, self.gen, self.control_dt)
        delay_sub = int(round(p.action_delay_s / cfg.sim.dt))
        delay_top = delay_sub
        if p.action_delay_max_s is not None:
            delay_top = int(round(p.action_delay_max_s / cfg.sim.dt))
        self.action_delay = (
            ActionDelay(n, 12, delay_sub, cfg.sim.decimation, delay_top, self.gen, device=dev)
            if delay_top > 0
            else None
        )
        self.push_count = 0
        # per-world values the startup events draw (envs/mdp/events.py); None while the event
        # is off, so a reader can tell a nominal world from a randomised one
        self.friction: torch.Tensor | None = None
        """[N] sliding friction of every geom (Friction scenario)."""
        self.foot_friction: torch.Tensor | None = None
        """[N] the feet's sliding friction (foot_friction mismatch world)."""
        self.joint_damping: torch.Tensor | None = None
        """[N] passive damping of the leg joints (damping mismatch world)."""
        self.trunk_mass_add: torch.Tensor | None = None
        """[N] kg added to the trunk (mass mismatch world)."""
        self.motor_strength: torch.Tensor | None = None
        """[N] motor scale (motor mismatch world)."""
        self.events = EventManager(events.terms(cfg), n, self.control_dt, device=dev)
        self.push_steps = self.events.period.get(events.push_by_setting_velocity.__name__, 0)
        self.events.startup(self)
        self.terminations = TerminationManager(terminations.terms(cfg))
        all_rewards = reward_terms(cfg.rewards)
        self.reward_terms = [t for t in all_rewards if t.weight != 0.0]
        self.curriculum = curriculum_terms(cfg, n, self.control_dt)
        self.curriculum_state = {"sum": 0.0, "n": 0}
        self.noise_scale = obs_terms.noise_scale_vector(cfg.noise).to(dev)
        self._cmd_slice = obs_terms.obs_slices()["velocity_command"]
        self.max_tracking = cfg.rewards.track_lin_vel_xy * self.max_episode_steps * self.control_dt
        # buffers
        self.actions = torch.zeros(n, 12, device=dev)
        self.last_actions = torch.zeros(n, 12, device=dev)
        self.joint_acc = torch.zeros(n, 12, device=dev)
        self.prev_joint_vel = torch.zeros(n, 12, device=dev)
        self.feet_air_time = torch.zeros(n, 4, device=dev)
        self.feet_last_air_time = torch.zeros(n, 4, device=dev)
        self.feet_first_contact = torch.zeros(n, 4, device=dev)
        self.last_contacts = torch.zeros(n, 4, dtype=torch.bool, device=dev)
        self.episode_step = torch.zeros(n, dtype=torch.long, device=dev)
        self.episode_return = torch.zeros(n, device=dev)
        self.episode_sums = {t.name: torch.zeros(n, device=dev) for t in all_rewards}
        self.total_steps = 0
        self.diverged_count = 0
        self.frame = self.sim.frame()
        self._needs_reset = True

    # -- public API -------------------------------------------------------------------------
    @property
    def commands(self) -> torch.Tensor:
        return self.commands_mgr.commands

    def reset(self, seed: int | None = None):
        if seed is not None:
            self.gen.manual_seed(int(seed))
        for t in self.obs_transforms:
            t.restart()
        ids = torch.arange(self.num_envs, device=self.device)
        self._reset_worlds(ids)
        self.frame = self.sim.frame()
        self._needs_reset = False
        obs, critic = self._first_observations(
            ids, torch.zeros(self.num_envs, self.num_obs, device=self.device)
        )
        return obs, critic, {}

    def step(self, actions: torch.Tensor):
        if self._needs_reset:
            self.reset()
        cfg = self.cfg
        a = torch.as_tensor(actions, dtype=torch.float32).to(self.device)
        if a.shape != (self.num_envs, 12):
            raise ValueError(f"actions must have shape ({self.num_envs}, 12), got {tuple(a.shape)}")
        a = torch.nan_to_num(a).clamp(-cfg.clip_actions, cfg.clip_actions)
        self.last_actions = self.actions
        self.actions = a
        targets = self.default_joint_pos + cfg.action_scale * a
        if self.action_delay is not None:
            targets = self.action_delay(targets)
        self.events.interval(self)
        self.frame = self.sim.step(targets)
        self.total_steps += 1
        self.episode_step += 1
        f = self.frame
        self.joint_acc = (f.joint_vel - self.prev_joint_vel) / self.control_dt
        self.prev_joint_vel = f.joint_vel
        self._update_feet()

        # the reward scores the command the policy saw; commands resample after it
        reward = self._rewards()
        # the walk the step made against that command: planar speed and tracking error (m/s)
        v_xy = f.base_lin_vel_b[:, :2]
        walk = torch.stack(
            [torch.norm(v_xy, dim=1), torch.norm(self.commands[:, :2] - v_xy, dim=1)], -1
        )
        terminated, truncated, why = self.terminations.compute(self)
        diverged = why.get(terminations.diverged.__name__, torch.zeros_like(terminated))
        self.diverged_count += int(diverged.sum())
        done = terminated | truncated
        self.commands_mgr.step()

        info: dict = {"walk": walk}
        # observations of the state the step ended in (every transform advances once per
        # step); the worlds that ended get their next episode's first observation below
        obs, critic = self._observations()
        info["final_critic_obs"] = critic
        info["final_obs"] = obs
        ended = torch.nonzero(done).squeeze(1)
        log: dict[str, float] = {}
        scores = torch.zeros(0, device=self.device)
        if ended.numel() > 0:
            info["episode"] = {
                "return": self.episode_return[ended].clone(),
                "length": self.episode_step[ended].clone(),
                "terminated": terminated[ended].clone(),
            }
            ep_s = self.episode_step[ended].float() * self.control_dt
            for k, v in self.episode_sums.items():
                log[f"episode_reward/{k}"] = float((v[ended] / ep_s).mean())
            scores = self.episode_sums["track_lin_vel_xy"][ended] / self.max_tracking
            log["episode/tracking_score"] = float(scores.mean())
            self._reset_worlds(ended)
            self.frame = self.sim.frame()
            obs, critic = self._first_observations(ended, obs)
        for c in self.curriculum:
            log[f"curriculum/{c.log_key or c.name}"] = float(c.func(self, scores, **c.params))
        log["env/diverged_total"] = float(self.diverged_count)
        log["env/diverged_step"] = float(diverged.sum())
        info["log"] = log
        return obs, critic, reward, terminated, truncated, info

    def set_commands(
        self, commands: torch.Tensor, obs: torch.Tensor | None = None
    ) -> torch.Tensor | None:
        """Replace every world's velocity command (scripted tasks: see
        :func:`riskloco.envs.config.evaluation_config`); with ``obs``, the command entries of
        that observation (noise-free) are overwritten too, in place, and it is returned."""
        self.commands_mgr.commands[:] = commands
        if obs is None:
            return None
        obs[:, self._cmd_slice] = self.commands_mgr.commands
        return obs

    def close(self) -> None:
        pass

    def state_dict(self) -> dict:
        """What a resumed run needs to continue this one: the random generator's state (every
        draw the env makes: resets, commands, noise, perturbations), the command curriculum
        (level and the current window's tally) and the step count. The worlds' physical
        state is not kept: after :meth:`load_state_dict`, call ``reset()`` without a seed."""
        return {
            "commands": self.commands_mgr.state_dict(),
            "curriculum": dict(self.curriculum_state),
            "total_steps": int(self.total_steps),
            "rng": self.gen.get_state().clone(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (a checkpoint's older ``{"commands": ...}`` form too)."""
        self.commands_mgr.load_state_dict(state["commands"])
        if "curriculum" in state:
            self.curriculum_state = {
                "sum": float(state["curriculum"]["sum"]),
                "n": int(state["curriculum"]["n"]),
            }
        if "total_steps" in state:
            self.total_steps = int(state["total_steps"])
        if "rng" in state:
            self.gen.set_state(torch.as_tensor(state["rng"], dtype=torch.uint8).cpu())
        self._needs_reset = True

    def spec(self) -> dict:
        return {
            "env_id": self.cfg.id,
            "num_obs": self.num_obs,
            "num_critic_obs": self.num_critic_obs,
            "num_actions": self.num_actions,
            "env_config": asdict(self.cfg),
        }

    def mirrors(self) -> tuple:
        """The task's left-right (observation, critic observation, action) mirrors
        (:mod:`riskloco.envs.mdp.symmetry`), for ``ppo.symmetry = "augment"``."""
        from riskloco.envs.mdp.symmetry import task_mirrors

        return task_mirrors(self.robot.joint_names)

    # -- internals ----------------------------------------------------------------------------
    def _noisy(self, clean: torch.Tensor) -> torch.Tensor:
        if not self.cfg.noise.enabled:
            return clean
        u = torch.rand(clean.shape, generator=self.gen, device=self.device) * 2.0 - 1.0
        return clean + u * self.noise_scale

    def _observations(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor obs, critic obs) of every world: noise, then each transform, once."""
        clean = obs_terms.compute(self)
        obs = self._noisy(clean)
        for t in self.obs_transforms:
            obs = t(obs)
        return obs, clean

    def _first_observations(
        self, ids: torch.Tensor, obs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs`` with rows ``ids`` replaced by the first observation of their new episode
        (the transforms start their state from it); the critic's observation of all worlds."""
        clean = obs_terms.compute(self)
        rows = self._noisy(clean[ids])
        for t in self.obs_transforms:
            rows = t.first(ids, rows)
        obs = obs.clone()
        obs[ids] = rows
        return obs, clean

    def _rewards(self) -> torch.Tensor:
        total = torch.zeros(self.num_envs, device=self.device)
        dt = self.control_dt
        for t in self.reward_terms:
            value = t.func(self, **t.params) * (t.weight * dt)
            self.episode_sums[t.name] += value
            total += value
        if self.cfg.rewards.clip_negative_total:
            total = torch.clamp(total, min=0.0)
        self.episode_return += total
        return total

    def ground_height_under(self, pos: torch.Tensor) -> torch.Tensor:
        """Terrain height [n] under world positions pos[n, 3]."""
        if self.flat_ground:
            return torch.zeros(pos.shape[0], device=self.device)
        return self.sim.ground_height(pos[:, :2])

    def _update_feet(self) -> None:
        contact = self.frame.foot_contact
        first = contact & ~self.last_contacts
        dt = self.control_dt
        self.feet_air_time += dt
        self.feet_last_air_time = torch.where(first, self.feet_air_time, self.feet_last_air_time)
        self.feet_first_contact = first.float()
        self.feet_air_time = torch.where(
            contact, torch.zeros_like(self.feet_air_time), self.feet_air_time
        )
        self.last_contacts = contact

    def _reset_worlds(self, ids: torch.Tensor) -> None:
        n = ids.numel()
        if n == 0:
            return
        self.events.reset(self, ids)  # initial state and gains (domain randomisation)
        # buffers
        self.actions[ids] = 0.0
        self.last_actions[ids] = 0.0
        self.joint_acc[ids] = 0.0
        qvel = self.sim.qvel  # the engine's live view: NumPy (mujoco) or a device tensor (warp)
        if isinstance(qvel, torch.Tensor):
            self.prev_joint_vel[ids] = qvel[ids, 6:].float()
        else:
            self.prev_joint_vel[ids] = torch.as_tensor(
                qvel[ids.cpu().numpy(), 6:], dtype=torch.float32
            ).to(self.device)
        self.feet_air_time[ids] = 0.0
        self.feet_last_air_time[ids] = 0.0
        self.feet_first_contact[ids] = 0.0
        self.last_contacts[ids] = False
        self.episode_step[ids] = 0
        self.episode_return[ids] = 0.0
        for v in self.episode_sums.values():
            v[ids] = 0.0
        self.commands_mgr.resample(ids)
        for t in self.obs_transforms:
            t.reset(ids)
        if self.action_delay is not None:
            self.action_delay.reset(ids)
        self.events.reset_timers(ids, self.gen)


def make_robot_env(
    num_envs: int, seed: int = 0, variant: str | None = "fast", *, cls: type, cfg=None, **kwargs
) -> VelocityEnv:
    """A robot task's env (the builder of the registry's robot tasks): ``cfg`` (default
    ``cls()``, the task's config) on the ``variant`` contacts (None: ``cfg``'s); other
    keywords are :class:`~riskloco.envs.config.VelocityEnvConfig` fields
    (``scenario="push"``, ...)."""
    cfg = cfg or cls()
    if variant is not None:
        cfg = replace(cfg, sim=replace(cfg.sim, variant=variant))
    return VelocityEnv(cfg, num_envs=num_envs, seed=seed, **kwargs)
