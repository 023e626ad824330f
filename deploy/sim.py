"""The ``sim`` backend: a MuJoCo world that plays the robots over the same topics as real ones.

The world is :class:`actors.env.PenaltyEnv` itself (its physics loop, launch protocol and scoring from
realized physics), with each served robot's controller replaced by a :class:`SimBody`: per control tick it
publishes the robot's state (``penalty/<robot>/state``), waits for the joint command that answers it
(``penalty/<robot>/joint_cmd``, until the tick's deadline), passes it through the robot's
:class:`~deploy.guard.RobotGuard` (watchdog → damping, separation zone, e-stop, clamps) and drives the motors
with the result (:func:`deploy.mj_adapter.apply_command`). Each decision it publishes every served robot's
observation frame (``penalty/<robot>/obs``, the last row of the env's history: the initiator's frames carry
its delay ℓ) and takes the strategic command that answers it (``penalty/<robot>/cmd``) for the env's
bookkeeping (observations, switch counts, logs). A robot that is not served is run by its own skill in the
world through the same mirror and clamps (:class:`~deploy.skill_host.MirrorBody`), with a fixed command.

Pacing: ``pace`` wall seconds per simulated second (1: real time; 0: lockstep, each tick waits for its
answers up to ``answer_timeout_s``). Robot time is the simulation time, so the watchdog and every
staleness check run on it, as they run on the robot's clock on hardware.

Calling loop (:mod:`deploy.robot` ``--backend sim``)::

    world = SimWorld(env_cfg, {"go2": endpoint_go2, "g1": endpoint_g1}, pace=1.0)
    world.wait_armed(timeout_s=30)              # the operator arms every served robot
    result = world.run_episode(seed)            # dict: the env's result plus each body's guard record
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import mujoco
import numpy as np

from actors.env import PenaltyEnv
from configs.schema import EnvConfig
from deploy.endpoint import RobotEndpoint
from deploy.guard import GuardOutput
from deploy.messages import Channel, RobotState, StateFlag, Status
from deploy.mj_adapter import apply_command, state_values
from deploy.skill_host import MirrorBody, SkillHost, skill_command
from swbc.core import RobotHandle, SkillController, StateBlob

ROLE_OF = {"g1": "initiator", "go2": "responder"}


@dataclasses.dataclass
class BodyRecord:
    """What happened to one body in an episode (robot time)."""

    ticks: int = 0
    late: int = 0
    clamped: int = 0
    damping_ticks: int = 0
    first_damping_time: float | None = None
    damping_reason: str = ""
    last_fresh_time: float | None = None


class SimBody(SkillController):
    """The world's driver of one robot's motors (in place of its skill in the env; see the module docstring)."""

    def __init__(self, world: SimWorld, robot: str, handle: RobotHandle, endpoint: RobotEndpoint | None,
                 local: MirrorBody | None) -> None:
        self.world, self.robot, self.handle = world, robot, handle
        self.endpoint, self.local = endpoint, local
        self.record = BodyRecord()
        self._out: GuardOutput | None = None
        self._last_status: tuple[int, int] | None = None

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self.record = BodyRecord()
        if self.local is not None:
            self.local.reset(model, data, rng)

    def set_command(self, command: Any) -> None:
        if self.local is not None:
            self.local.set_command(command)

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.world.begin_tick(data)
        self.record.ticks += 1
        if self.local is not None:
            self.local.act(model, data)
            return
        ep = self.endpoint
        assert ep is not None
        if not ep.wait(lambda: ep.answered >= ep.state_seq, self.world.deadline):
            self.record.late += 1
        other = self.world.other_handle(self.robot)
        q = data.qpos[self.handle.qpos_adr[7:]]
        out = ep.guard.output(float(data.time), q=q, dq=data.qvel[self.handle.dof_adr[6:]],
                              base=data.qpos[self.handle.qpos_adr[:3]],
                              other_base=None if other is None else data.qpos[other.qpos_adr[:3]])
        self._out = out
        if out.flags & StateFlag.ARMED and ep.guard.last_fresh_time == float(data.time):
            self.record.last_fresh_time = float(data.time)
        if out.flags & StateFlag.DAMPING:
            self.record.damping_ticks += 1
            if self.record.first_damping_time is None:
                self.record.first_damping_time = float(data.time)
                self.record.damping_reason = out.reason.name or "NONE"
        self.record.clamped += out.clamped
        apply_command(model, data, self.handle, out.command)
        key = (int(out.flags), int(out.reason))
        if key != self._last_status:
            self._last_status = key
            self.world.publish_status(self.robot, out)

    def get_state(self) -> StateBlob:
        raise NotImplementedError("a body driven over the network cannot be snapshotted")

    def set_state(self, state: StateBlob) -> None:
        raise NotImplementedError("a body driven over the network cannot be restored")


class SimWorld:
    """The penalty world serving ``endpoints`` (robot → :class:`RobotEndpoint`); see the module docstring."""

    def __init__(self, env: EnvConfig, endpoints: dict[str, RobotEndpoint], *, pace: float = 1.0,
                 answer_timeout_s: float = 0.5, local_actions: dict[str, int] | None = None) -> None:
        if not endpoints:
            raise ValueError("a sim world serves at least one robot")
        self.cfg = env
        self.endpoints = endpoints
        self.pace = float(pace)
        self.answer_timeout_s = float(answer_timeout_s)
        local_actions = local_actions or {}
        self.env = PenaltyEnv(env, *self._bodies(env, local_actions))
        self.local_actions = {r: local_actions.get(r, (env.pitch.num_regions - 1) if r == "g1" else 0)
                              for r in ("g1", "go2") if r not in endpoints}
        self.dt = 1.0 / env.timing.control_hz
        self.tick = -1
        self.episode = 0
        self.deadline = 0.0
        self._tick_time: float | None = None
        self._t0_wall = 0.0
        self.late_decisions = 0
        self.actions: dict[str, list[int]] = {r: [] for r in endpoints}

    def _bodies(self, env: EnvConfig, local_actions: dict[str, int]) -> tuple[SimBody, SimBody]:
        # The env builds its scene itself; the bodies need handles of that scene, so build a probe scene
        # with the same config for the handles (ids are identical for the same config).
        from swbc.scene import build_scene

        _, scene = build_scene(env)
        bodies = []
        for robot, handle in (("g1", scene.g1), ("go2", scene.go2)):
            ep = self.endpoints.get(robot)
            local = None if ep is not None else MirrorBody(SkillHost(robot, env), scene, local_command=True)
            bodies.append(SimBody(self, robot, handle, ep, local))
        return bodies[0], bodies[1]

    @property
    def bodies(self) -> dict[str, SimBody]:
        return {"g1": self.env.shooter, "go2": self.env.keeper}  # type: ignore[dict-item]

    def other_handle(self, robot: str) -> RobotHandle | None:
        sc = self.env.scene
        return sc.go2 if robot == "g1" else sc.g1

    # ---------------------------------------------------------------- per tick
    def begin_tick(self, data: mujoco.MjData) -> int:
        """Start control tick at ``data.time`` once (the first body to act): pace, then publish every state."""
        t = float(data.time)
        if self._tick_time == t:
            return self.tick
        self._tick_time = t
        self.tick += 1
        if self.tick == 1:                       # paced from the first answered tick on (see below)
            self._t0_wall = time.monotonic() - t * self.pace
        if self.pace > 0:
            target = self._t0_wall + t * self.pace
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        # The first tick of an episode waits up to answer_timeout_s in any pace: the runners reset their
        # skills on it (a robot would wait for its first command after being armed, in damping).
        paced = self.pace > 0 and self.tick > 0
        self.deadline = time.monotonic() + (self.dt * self.pace * 0.9 if paced else self.answer_timeout_s)
        start = StateFlag.EPISODE_START if self.tick == 0 else StateFlag(0)
        for robot, ep in self.endpoints.items():
            self.publish_state(robot, ep, data, start)
        return self.tick

    def publish_state(self, robot: str, ep: RobotEndpoint, data: mujoco.MjData, extra: StateFlag) -> None:
        sc = self.env.scene
        handle = sc.g1 if robot == "g1" else sc.go2
        fields = state_values(self.env.model, data, handle, sc, self.other_handle(robot))
        guard = ep.guard
        flags = extra | StateFlag.OTHER_KNOWN | (StateFlag.ARMED if guard.armed else StateFlag.DAMPING)
        if guard.estop.engaged:
            flags |= StateFlag.ESTOP
        state = RobotState(**fields, flags=flags)
        ep.state_seq = ep.bridge.send(robot, Channel.STATE, state.values(), flags=int(flags), stamp=float(data.time),
                                      ref_seq=ep.frame_seq, episode=self.episode)

    def publish_status(self, robot: str, out: GuardOutput) -> None:
        ep = self.endpoints[robot]
        g = ep.guard
        status = Status(flags=out.flags, reason=out.reason, trips=g.trips, clamped=g.clamped, rejected=ep.bad)
        ep.bridge.send(robot, Channel.STATUS, status.values(), flags=int(out.flags), stamp=float(self.env.data.time))

    # ---------------------------------------------------------------- episodes
    def wait_armed(self, timeout_s: float) -> None:
        """Block until every served robot has been armed by the operator (``RuntimeError`` on timeout)."""
        deadline = time.monotonic() + timeout_s
        for robot, ep in self.endpoints.items():
            if not ep.wait(ep.has_reader, deadline):
                raise RuntimeError(f"no runner subscribed to {robot}'s state within {timeout_s} s")
            while not ep.guard.armed:
                if not ep.wait(lambda e=ep: e.arm_requests > 0, deadline):
                    raise RuntimeError(f"{robot} was not armed within {timeout_s} s")
                with ep._cond:
                    ep.arm_requests = 0
                refusal = ep.guard.arm(0.0)
                if refusal is not None:
                    ep.refused_arms.append(refusal)

    def run_episode(self, seed: int) -> dict[str, Any]:
        """One whole penalty; returns the env's result and each body's record."""
        self.episode += 1
        self.late_decisions = 0
        self.actions = {r: [] for r in self.endpoints}
        self.tick, self._tick_time = -1, None
        obs, _ = self.env.reset(seed=seed)
        self._t0_wall = time.monotonic()
        while self.env.agents:
            commands = self._decide(obs)
            obs, *_ = self.env.step_commands(*commands)
        result = dataclasses.asdict(self.env.result())
        result["bodies"] = {r: dataclasses.asdict(b.record) for r, b in self.bodies.items()}
        result["late_decisions"] = self.late_decisions
        result["actions"] = self.actions
        result["served"] = sorted(self.endpoints)
        return result

    def _decide(self, obs: dict[str, np.ndarray]) -> tuple[Any, Any]:
        t = float(self.env.data.time)
        for robot, ep in self.endpoints.items():
            ep.frame_seq = ep.bridge.send(robot, Channel.OBS, obs[ROLE_OF[robot]][-1], stamp=t, episode=self.episode)
        out: dict[str, Any] = {}
        for robot in ("g1", "go2"):
            ep = self.endpoints.get(robot)
            if ep is None:
                out[robot] = skill_command(robot, self.local_actions[robot], self.cfg)
                continue
            deadline = time.monotonic() + (self.dt * self.pace if self.pace > 0 else self.answer_timeout_s)
            seq = ep.frame_seq
            if not ep.wait(lambda e=ep, s=seq: s in e.strategic, deadline):
                self.late_decisions += 1
                out[robot] = None
                continue
            with ep._cond:
                command = ep.strategic.pop(seq)
                ep.strategic.clear()
            self.actions[robot].append(command.action)
            out[robot] = skill_command(robot, command.action, self.cfg)
        return out["g1"], out["go2"]


__all__ = ["BodyRecord", "SimBody", "SimWorld"]
