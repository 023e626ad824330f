"""One robot's network side in a robot process: its bridge (its own identity), its guard, what arrives.

A :class:`RobotEndpoint` subscribes its robot's joint commands (offered to the :class:`~deploy.guard.RobotGuard`,
which keeps only answers to newer states), strategic commands (kept by the frame they answer), arm and
e-stop messages (the e-stop persisted at once), and lets the process wait, on the wall clock, for the
answer to the state it has just published. The sim world and the Unitree loop both use it.

Calling loop (each control tick of a robot process)::

    ep.state_seq = ep.bridge.send(robot, Channel.STATE, state.values(), stamp=robot_time, ...)
    ep.wait(lambda: ep.answered >= ep.state_seq, deadline)      # False: late (the guard holds or damps)
    out = ep.guard.output(robot_time, q=..., dq=..., base=..., other_base=...)
"""

from __future__ import annotations

import threading
import time
from typing import Any

from deploy.bridge import Bridge, Delivery
from deploy.guard import RobotGuard
from deploy.messages import Channel, Command, JointCommand
from deploy.wire import DecodeError


class RobotEndpoint:
    """One served robot: its bridge (its own identity), its guard, and what arrives for it."""

    def __init__(self, robot: str, bridge: Bridge, guard: RobotGuard) -> None:
        self.robot = robot
        self.bridge = bridge
        self.guard = guard
        self._cond = threading.Condition()
        self.answered = -1                 # the newest state seq a joint command has answered
        self.state_seq = 0                 # wire seq of the last state published
        self.frame_seq = 0                 # wire seq of the last observation frame published
        self.strategic: dict[int, Command] = {}
        self.arm_requests = 0
        self.refused_arms: list[str] = []
        self.bad = 0
        n = guard.facts.num_joints
        self._n = n
        bridge.subscribe(robot, Channel.JOINT_CMD, self._on_joint_cmd)
        bridge.subscribe(robot, Channel.CMD, self._on_cmd)
        bridge.subscribe(robot, Channel.ARM, self._on_arm)
        bridge.subscribe(robot, Channel.ESTOP, self._on_estop)

    def _on_joint_cmd(self, d: Delivery) -> None:
        try:
            command = JointCommand.from_values(d.msg.values, self._n)
        except DecodeError:
            self.bad += 1
            return
        if self.guard.offer(command, d.msg.ref_stamp):
            with self._cond:
                self.answered = max(self.answered, d.msg.ref_seq)
                self._cond.notify_all()

    def _on_cmd(self, d: Delivery) -> None:
        try:
            command = Command.from_message(d.msg)
        except DecodeError:
            self.bad += 1
            return
        with self._cond:
            self.strategic[d.msg.ref_seq] = command
            self._cond.notify_all()

    def _on_arm(self, _: Delivery) -> None:
        with self._cond:
            self.arm_requests += 1
            self._cond.notify_all()

    def _on_estop(self, _: Delivery) -> None:
        self.guard.estop.engage("zenoh")

    def has_reader(self) -> bool:
        """A runner subscribes to this robot's state (always True on transports that cannot tell)."""
        matching = getattr(self.bridge, "has_subscriber", None)
        return True if matching is None else bool(matching(self.robot, Channel.STATE))

    def wait(self, predicate: Any, deadline: float) -> bool:
        """Wait (wall clock) until ``predicate()`` holds or ``deadline`` passes."""
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
            return True


__all__ = ["RobotEndpoint"]
