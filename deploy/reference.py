"""The in-process reference of a match: the same deploy chain in one process, without the transport.

Both robots' policies decide through the same :class:`~deploy.decider.Decider` (history window, frame checks,
safety gate, rate limits) on the same frames the sim world publishes (the last row of each env history,
stamped with the simulation time), and both skills run on a :class:`~deploy.skill_host.SkillHost` mirror fed
with the world's state, their clamped commands applied through the one adapter
(:class:`~deploy.skill_host.MirrorBody`), inside :class:`actors.env.PenaltyEnv`. The match over Zenoh
(:mod:`deploy.match`) is compared with this episode of the same seed: what differs is only the transport
(and any tick whose answer came late).

:func:`plain_episode` is the training env itself with the same policies deciding in-process (skills acting on
the world's data, no mirror, no clamps): how far the deployed chain is from what the policies were trained in.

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
from deploy.skill_host import MirrorBody, SkillHost, skill_command
from deploy.verify import Bundle
from swbc.scene import build_scene


def _play(world: PenaltyEnv, bundles: dict[str, Bundle], env: EnvConfig, seed: int,
          hosts: dict[str, SkillHost] | None) -> dict[str, Any]:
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
                if hosts is not None:
                    hosts[robot].decide(decision.command.action)
        obs, *_ = world.step_commands(commands["g1"], commands["go2"])
    result = dataclasses.asdict(world.result())
    result["actions"] = actions
    if hosts is not None:
        result["clamped"] = {r: h.clamped for r, h in hosts.items()}
    return result


def reference_episode(bundles: dict[str, Bundle], env: EnvConfig, seed: int) -> dict[str, Any]:
    """One episode of both bundles' policies and skills through the deploy chain in-process."""
    _, scene = build_scene(env)
    hosts = {r: SkillHost(r, env) for r in ("g1", "go2")}
    world = PenaltyEnv(env, MirrorBody(hosts["g1"], scene), MirrorBody(hosts["go2"], scene))
    return _play(world, bundles, env, seed, hosts)


def plain_episode(bundles: dict[str, Bundle], env: EnvConfig, seed: int) -> dict[str, Any]:
    """The same policies in the training env itself (skills on the world's data, no mirror, no clamps)."""
    return _play(PenaltyEnv(env), bundles, env, seed, None)


__all__ = ["plain_episode", "reference_episode"]
