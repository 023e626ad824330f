"""The in-process reference of a match: the same deploy chain in one process, without the transport.

Both robots' policies decide through the same :class:`~deploy.decider.Decider` (history window, frame checks,
safety gate, rate limits) on the same frames the sim world publishes (the last row of each env history,
stamped with the simulation time), and both skills act through :class:`~deploy.skill_host.ClampedSkill`
(adapter → clamps → actuators) inside :class:`actors.env.PenaltyEnv`. The match over Zenoh
(:mod:`deploy.match`) is compared with this episode of the same seed: what differs is only the transport
(and, in the match, the runner's mirror of its body and any tick whose answer came late).

Calling loop::

    result = reference_episode({"g1": g1_bundle, "go2": go2_bundle}, env, seed=3)   # dict like the match's
"""

from __future__ import annotations

import dataclasses
from typing import Any

from actors.env import PenaltyEnv
from configs.schema import EnvConfig
from deploy.decider import Decider
from deploy.policy_runtime import policy_from_bundle
from deploy.safety import SafetyConfig
from deploy.sim import ROLE_OF
from deploy.skill_host import ClampedSkill, skill_command
from deploy.verify import Bundle
from swbc.factory import make_skills
from swbc.scene import build_scene


def reference_episode(bundles: dict[str, Bundle], env: EnvConfig, seed: int) -> dict[str, Any]:
    """One episode of both bundles' policies and skills in-process (see the module docstring)."""
    _, scene = build_scene(env)
    shooter, keeper = make_skills(env, scene)
    world = PenaltyEnv(env, ClampedSkill(shooter, "g1", env), ClampedSkill(keeper, "go2", env))
    safety = SafetyConfig(decision_period_s=1.0 / env.timing.decision_hz)
    deciders = {r: Decider(policy_from_bundle(b), safety) for r, b in bundles.items()}
    obs, _ = world.reset(seed=seed)
    actions: dict[str, list[int]] = {r: [] for r in bundles}
    while world.agents:
        t = float(world.data.time)
        commands: dict[str, Any] = {"g1": None, "go2": None}
        for robot, decider in deciders.items():
            decision = decider.on_frame(obs[ROLE_OF[robot]][-1], stamp=t, episode=1, estop=False)
            if decision is not None:
                actions[robot].append(decision.command.action)
                commands[robot] = skill_command(robot, decision.command.action, env)
        obs, *_ = world.step_commands(commands["g1"], commands["go2"])
    result = dataclasses.asdict(world.result())
    result["actions"] = actions
    result["clamped"] = {"g1": world.shooter.clamped, "go2": world.keeper.clamped}  # type: ignore[attr-defined]
    return result


__all__ = ["reference_episode"]
