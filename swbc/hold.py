"""HoldSWBC: the simplest skill, a PD hold of the robot's stand pose (commands are accepted and logged)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from swbc.core import KeeperCommand, RobotHandle, SkillController, StateBlob, expect_command


class HoldSWBC(SkillController):
    """Holds the joint targets it finds at :meth:`reset` (the placed stand pose) whatever the command."""

    def __init__(self, handle: RobotHandle, command_type: type) -> None:
        self.handle = handle
        self._command_type = command_type
        self._targets = np.zeros(len(handle.actuator_ids))
        self._command: Any = None

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._targets = self.handle.read_command(data)[0]
        self._command = None

    def set_command(self, command: Any) -> None:
        self._command = expect_command(command, self._command_type, self.handle.name)

    def act(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.handle.write_command(data, self._targets)

    def get_state(self) -> StateBlob:
        return {"targets": self._targets.copy(), "command": self._command}

    def set_state(self, state: StateBlob) -> None:
        self._targets = np.array(state["targets"], dtype=float)
        self._command = state["command"]


def hold_keeper(handle: RobotHandle) -> HoldSWBC:
    return HoldSWBC(handle, KeeperCommand)
