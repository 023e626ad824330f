"""Summary of the robot models: ``python -m swbc.models [--json]``.

Builds each robot alone (on its own ground plane), compiles it and prints, per robot, ``nq``, ``nv``,
``nu``, total ``mass`` (kg), the hinge ``joints`` in qpos order and the ``actuators`` with the joint each
drives and its torque limit (N·m). ``--json`` prints one JSON object keyed by robot name; otherwise a
readable table.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any

import mujoco

from common.cli import OneLineParser
from configs.schema import RobotParams
from swbc.robots import ROBOTS
from swbc.robots.common import DEFAULT_PARAMS


def describe_model(model: mujoco.MjModel) -> dict[str, Any]:
    """Counts, mass, hinge joints (qpos order) and actuators (name, joint, torque limit) of ``model``."""
    joints = [model.joint(j).name for j in range(model.njnt) if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE]
    actuators = []
    for i in range(model.nactuator):
        limit = float(model.actuator_forcerange[i, 1]) if model.actuator_forcelimited[i] else float("inf")
        speed = no_load_speed(model, i)
        actuators.append({"name": model.actuator(i).name, "joint": model.joint(model.actuator_trnid[i, 0]).name,
                          "torque_limit": limit, "no_load_speed": speed})
    return {"nq": int(model.nq), "nv": int(model.nv), "nu": int(model.nactuator), "nctrl": int(model.nu),
            "mass": round(float(model.body_mass.sum()), 6), "joints": joints, "actuators": actuators}


def no_load_speed(model: mujoco.MjModel, actuator: int) -> float:
    """The speed (rad/s) at which a dcmotor actuator's envelope leaves no driving torque: its controller
    voltage clamp over its motor constant (gainprm[7] / gainprm[1]); inf for other actuators."""
    if model.actuator_gaintype[actuator] != mujoco.mjtGain.mjGAIN_DCMOTOR:
        return float("inf")
    k, vmax = float(model.actuator_gainprm[actuator, 1]), float(model.actuator_gainprm[actuator, 7])
    return vmax / k if k > 0 and vmax > 0 else float("inf")


def describe(name: str, params: RobotParams = DEFAULT_PARAMS) -> dict[str, Any]:
    """:func:`describe_model` of robot ``name`` ("g1" or "go2") built alone with ``params``."""
    if name not in ROBOTS:
        raise KeyError(f"unknown robot {name!r}; known: {', '.join(ROBOTS)}")
    return describe_model(ROBOTS[name].build(params=params).compile())


def _table(name: str, info: dict[str, Any]) -> str:
    lines = [f"{name}: nq={info['nq']} nv={info['nv']} nu={info['nu']} mass={info['mass']:.3f} kg",
             f"  {'actuator':<28} {'joint':<28} {'torque limit (N·m)':>18} {'no-load speed (rad/s)':>22}"]
    for a in info["actuators"]:
        lines.append(f"  {a['name']:<28} {a['joint']:<28} {a['torque_limit']:>18.2f} {a['no_load_speed']:>22.2f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    parser = OneLineParser(prog="python -m swbc.models", description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    infos = {name: describe(name) for name in ROBOTS}
    if args.json:
        print(json.dumps(infos, indent=2))
    else:
        print("\n\n".join(_table(name, info) for name, info in infos.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
