"""Smoke tests of the MJCF models and their conventions (load, reset, step 1 s, no NaN)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from backend.sim.anthropometry import arm_segments
from backend.sim.models.end_effector import UR5_DH, end_effector_mjcf
from backend.sim.models.exoskeleton import (
    BOTTLE_MASS,
    EXO_FORE_MASS,
    EXO_UPPER_MASS,
    exoskeleton_mjcf,
)


@pytest.mark.parametrize("build", [exoskeleton_mjcf, end_effector_mjcf])
def test_load_reset_step_one_second_no_nan(build) -> None:  # type: ignore[no-untyped-def]
    m = mujoco.MjModel.from_xml_string(build())
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    steps = round(1.0 / m.opt.timestep)
    mujoco.mj_step(m, d, nstep=steps)
    assert d.time == pytest.approx(1.0)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))


@pytest.mark.parametrize("build", [exoskeleton_mjcf, end_effector_mjcf])
def test_collision_detection_is_off_and_no_geom_could_collide(build) -> None:  # type: ignore[no-untyped-def]
    """Issue 34, point 4 (docs/simulator.md): contacts are off because no geom collides; a
    geom given a contype later must turn them on again, and this says so."""
    m = mujoco.MjModel.from_xml_string(build())
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    colliding = [
        mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        for g in range(m.ngeom)
        if m.geom_contype[g] or m.geom_conaffinity[g]
    ]
    assert colliding == [], f"these geoms collide: enable contacts in the model ({colliding})"


def test_exoskeleton_joints_and_sensors() -> None:
    m = mujoco.MjModel.from_xml_string(exoskeleton_mjcf())
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == ["shoulder", "elbow", "pronation", "wrist_flexion", "wrist_abduction"]
    assert m.nu == 2  # shoulder and elbow actuated, the other three passive
    assert {m.sensor(i).name for i in range(m.nsensor)} >= {
        "shoulder_angle",
        "elbow_angle",
        "shoulder_torque",
        "elbow_torque",
    }
    # Table 1 friction on the actuated joints
    assert m.dof_frictionloss[0] == pytest.approx(0.21)
    assert m.dof_frictionloss[1] == pytest.approx(0.27)


def test_segment_masses_scale_with_the_patient() -> None:
    m = mujoco.MjModel.from_xml_string(exoskeleton_mjcf(weight_kg=100.0, height_m=1.8))
    seg = arm_segments(100.0, 1.8)
    assert m.body("upper_arm").mass[0] == pytest.approx(2.8 + EXO_UPPER_MASS)  # 2.8 % of 100 kg
    assert m.body("forearm").mass[0] == pytest.approx(1.6 + EXO_FORE_MASS)
    assert m.body("hand").mass[0] == pytest.approx(0.6)
    assert m.body("bottle").mass[0] == pytest.approx(BOTTLE_MASS)
    assert seg["forearm"].length == pytest.approx(0.146 * 1.8)


def _hand_after_torque(joint: str, torque: float) -> np.ndarray:
    m = mujoco.MjModel.from_xml_string(exoskeleton_mjcf())
    m.opt.gravity[:] = 0.0  # look at the joint's own direction only
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    start = d.site("hand_site").xpos.copy()
    d.qfrc_applied[m.jnt_dofadr[m.joint(joint).id]] = torque
    mujoco.mj_step(m, d, nstep=200)
    return d.site("hand_site").xpos - start


def test_sign_conventions() -> None:
    # shoulder adduction (positive) moves the hand toward the midline (+y for the right arm)
    assert _hand_after_torque("shoulder", 1.0)[1] > 0.01
    # elbow flexion (positive) lifts the hand from the table toward the mouth
    lift = _hand_after_torque("elbow", 1.0)
    assert lift[2] > 0.01
    m = mujoco.MjModel.from_xml_string(exoskeleton_mjcf())
    d = mujoco.MjData(m)
    d.qpos[1] = math.radians(110)
    mujoco.mj_forward(m, d)
    assert d.site("hand_site").xpos[2] > d.site("mouth").xpos[2] - 0.15


def test_ur5_zero_pose_matches_dh() -> None:
    m = mujoco.MjModel.from_xml_string(end_effector_mjcf())
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    a2, a3 = UR5_DH[1][0], UR5_DH[2][0]
    d1, d4, d5, d6 = UR5_DH[0][1], UR5_DH[3][1], UR5_DH[4][1], UR5_DH[5][1]
    np.testing.assert_allclose(d.body("flange").xpos, (a2 + a3, -(d4 + d6), d1 - d5), atol=1e-9)
