"""The two robots, built in code with ``mujoco.MjSpec`` from the facts in ``robots/unitree-g1-go2-facts.md``.

One constants-and-builder module per robot, imported by both ``swbc/`` and ``deploy/``:

* :mod:`swbc.robots.g1`: Unitree G1 humanoid, 29 DoF (the shooter);
* :mod:`swbc.robots.go2`: Unitree Go2 quadruped, 12 DoF (the keeper).

Each module has ``build(spec=None, *, params, pos, yaw) -> MjSpec`` and ``stand_qpos(pos, yaw)``, plus
per-joint constant tuples in its ``JOINTS`` order. Names of bodies, joints, geoms, sites and actuators
are unique across both robots, so both live in one scene without prefixes.
"""

from swbc.robots import g1, go2

#: The robot modules by their short name.
ROBOTS = {"g1": g1, "go2": go2}

__all__ = ["ROBOTS", "g1", "go2"]
