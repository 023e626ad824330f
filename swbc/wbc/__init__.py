"""Whole-body control for the G1: task-space inverse dynamics as a QP over joint accelerations and contact
forces (:mod:`swbc.wbc.qp`), on quantities read from MuJoCo's model (:mod:`swbc.wbc.robot`)."""
