"""Pick each robot's S-WBC from ``EnvConfig.skills``."""

from __future__ import annotations

from configs.schema import EnvConfig
from swbc.core import SkillController
from swbc.hold import hold_keeper
from swbc.scene import SceneInfo


def make_skills(cfg: EnvConfig, scene: SceneInfo) -> tuple[SkillController, SkillController]:
    """Build (shooter, keeper) controllers as configured."""
    sk = cfg.skills
    if sk.shooter == "hold":
        from swbc.standing import StandingSWBC

        shooter: SkillController = StandingSWBC(scene.g1, cfg.timing.control_hz)
    elif sk.shooter == "reference":
        from swbc.shooting import ShootingSWBC

        shooter = ShootingSWBC(scene.g1, cfg, scene)
    else:
        from swbc.policy import PolicySWBC

        shooter = PolicySWBC.from_manifest(scene.g1, sk.shooter_policy, role="shooter",
                                           control_hz=cfg.timing.control_hz)
    if sk.keeper == "hold":
        keeper: SkillController = hold_keeper(scene.go2)
    elif sk.keeper == "reference":
        from swbc.saving import SavingSWBC

        keeper = SavingSWBC(scene.go2, cfg, scene)
    else:
        from swbc.policy import PolicySWBC

        keeper = PolicySWBC.from_manifest(scene.go2, sk.keeper_policy, role="keeper",
                                          control_hz=cfg.timing.control_hz)
    return shooter, keeper
