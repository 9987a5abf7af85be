"""The seed-1 exoskeleton (5 DOF) strapped to a human arm, at a table, carrying a 340 g bottle.

Joints, proximal to distal (seed 1, section II):

| joint | axis | actuated | range (deg) | sign |
|---|---|---|---|---|
| shoulder | vertical (z) | yes | -70 .. 70 | + = adduction (toward the midline) |
| elbow | lateral (-y) | yes | -3 .. 135 | + = flexion (hand up, table to mouth) |
| pronation | along the forearm | no | -80 .. 80 | |
| wrist_flexion | lateral | no | -60 .. 60 | |
| wrist_abduction | vertical | no | -20 .. 30 | |

The shoulder axis is vertical: pick-and-place is a horizontal abduction/adduction across the
table top, so gravity does not load it; elbow flexion lifts the forearm, the hand and the bottle
against gravity. With the forearm horizontal (elbow at 0) the forearm rests on the table: the elbow's
lower joint limit stands for the table top. Joint friction, stiffness and damping are Table 1's
(controllers.md section 2): ``frictionloss`` = static friction b0, ``damping`` = viscous slope,
``stiffness`` = stiffness slope. The actuators are ideal torque sources: the motor-joint-sensor
dynamics of section 3 are integrated outside MuJoCo (``backend.sim.actuators``), whose output
torque is the actuator's control.
"""

from __future__ import annotations

import math

from backend.controller.torque_map import FrictionModel
from backend.sim.anthropometry import arm_segments

MODEL_VERSION = "exo-1"
TIMESTEP = 0.001
BOTTLE_MASS = 0.340
TABLE_HEIGHT = 0.72
# exoskeleton link masses (kg), added to the arm segments they are strapped to
EXO_UPPER_MASS = 0.9
EXO_FORE_MASS = 0.4

#: share of the forearm and hand's weight carried by the exoskeleton's passive spring balancer
#: (as arm-weight-support devices do); its own forearm link is balanced fully; the bottle is not.
WEIGHT_SUPPORT = 0.5
G = 9.81

JOINT_RANGES_DEG = {
    "shoulder": (-70.0, 70.0),
    "elbow": (-3.0, 135.0),
    "pronation": (-80.0, 80.0),
    "wrist_flexion": (-60.0, 60.0),
    "wrist_abduction": (-20.0, 30.0),
}
ACTUATED = ("shoulder", "elbow")


def balancer_torque_nm(weight_kg: float, height_m: float, support: float = WEIGHT_SUPPORT) -> float:
    """Nm. Peak torque of the elbow's spring balancer (forearm level); it acts as C cos(q)."""
    seg = arm_segments(weight_kg, height_m)
    fa, hd = seg["forearm"], seg["hand"]
    return G * (
        EXO_FORE_MASS * fa.length / 2
        + support * (fa.mass * fa.com + hd.mass * (fa.length + hd.com))
    )


def holding_torque_nm(weight_kg: float, height_m: float, support: float = WEIGHT_SUPPORT) -> float:
    """Nm. The elbow torque a patient needs to hold forearm, hand and bottle level in the device
    (the load left after the balancer)."""
    seg = arm_segments(weight_kg, height_m)
    fa, hd = seg["forearm"], seg["hand"]
    load = G * (
        fa.mass * fa.com
        + EXO_FORE_MASS * fa.length / 2
        + (hd.mass + BOTTLE_MASS) * (fa.length + hd.com)
    )
    return load - balancer_torque_nm(weight_kg, height_m, support)


def _inertial(mass: float, pos: str, diag: tuple[float, float, float]) -> str:
    d = " ".join(f"{max(v, 1e-6):.6g}" for v in diag)
    return f'<inertial pos="{pos}" mass="{mass:.6g}" diaginertia="{d}"/>'


def exoskeleton_mjcf(weight_kg: float = 75.0, height_m: float = 1.75) -> str:
    """The MJCF text of the exoskeleton on an arm of a person of this weight and height."""
    seg = arm_segments(weight_kg, height_m)
    ua, fa, hd = seg["upper_arm"], seg["forearm"], seg["hand"]
    fs, fe = FrictionModel.shoulder(), FrictionModel.elbow()
    r = {k: tuple(math.radians(v) for v in lim) for k, lim in JOINT_RANGES_DEG.items()}
    shoulder_z = TABLE_HEIGHT + ua.length
    m_upper = ua.mass + EXO_UPPER_MASS
    m_fore = fa.mass + EXO_FORE_MASS
    bottle_r, bottle_h = 0.033, 0.20
    b_ixx = BOTTLE_MASS * (3 * bottle_r**2 + bottle_h**2) / 12
    b_izz = BOTTLE_MASS * bottle_r**2 / 2
    return f"""<mujoco model="reachassist_exoskeleton">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" rgba="0.85 0.7 0.6 1"/>
    <joint armature="0.002"/>
  </default>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 -1 2.5" dir="0 0.4 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.9 0.9 0.9 1"/>
    <geom name="table" type="box" pos="0.35 -0.05 {TABLE_HEIGHT / 2:.4f}"
          size="0.40 0.45 {TABLE_HEIGHT / 2:.4f}" rgba="0.6 0.45 0.3 1"/>
    <site name="mouth" pos="0.08 0.18 {shoulder_z + 0.02:.4f}" size="0.015" rgba="1 0 0 1"/>
    <body name="upper_arm" pos="0 0 {shoulder_z:.4f}">
      <joint name="shoulder" type="hinge" axis="0 0 1" range="{r["shoulder"][0]:.5f} {r["shoulder"][1]:.5f}"
             frictionloss="{fs.b0}" damping="{fs.b2:.6g}" stiffness="{fs.ks:.6g}"/>
      {_inertial(m_upper, f"0 0 {-ua.com:.4f}", (ua.inertia_transverse, ua.inertia_transverse, ua.inertia_long))}
      <geom name="upper_arm" type="capsule" fromto="0 0 0 0 0 {-ua.length:.4f}" size="0.045"/>
      <geom name="exo_upper" type="box" pos="0 -0.06 {-ua.length / 2:.4f}" size="0.015 0.01 {ua.length / 2:.4f}" rgba="0.3 0.3 0.35 1"/>
      <site name="shoulder_site" pos="0 0 0" size="0.02"/>
      <body name="forearm" pos="0 0 {-ua.length:.4f}">
        <joint name="elbow" type="hinge" axis="0 -1 0" range="{r["elbow"][0]:.5f} {r["elbow"][1]:.5f}"
               frictionloss="{fe.b0}" damping="{fe.b2:.6g}" stiffness="{fe.ks:.6g}"/>
        {_inertial(m_fore, f"{fa.com:.4f} 0 0", (fa.inertia_long, fa.inertia_transverse, fa.inertia_transverse))}
        <geom name="forearm" type="capsule" fromto="0 0 0 {fa.length:.4f} 0 0" size="0.035"/>
        <geom name="exo_fore" type="box" pos="{fa.length / 2:.4f} -0.05 0" size="{fa.length / 2:.4f} 0.01 0.015" rgba="0.3 0.3 0.35 1"/>
        <site name="elbow_site" pos="0 0 0" size="0.02"/>
        <body name="wrist" pos="{fa.length:.4f} 0 0">
          <joint name="pronation" type="hinge" axis="1 0 0" range="{r["pronation"][0]:.5f} {r["pronation"][1]:.5f}"
                 damping="0.3" stiffness="1.5" frictionloss="0.02"/>
          <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
          <body name="wrist_flex">
            <joint name="wrist_flexion" type="hinge" axis="0 -1 0" range="{r["wrist_flexion"][0]:.5f} {r["wrist_flexion"][1]:.5f}"
                   damping="0.2" stiffness="8.0" frictionloss="0.02"/>
            <inertial pos="0 0 0" mass="0.02" diaginertia="1e-6 1e-6 1e-6"/>
            <body name="hand">
              <joint name="wrist_abduction" type="hinge" axis="0 0 1" range="{r["wrist_abduction"][0]:.5f} {r["wrist_abduction"][1]:.5f}"
                     damping="0.2" stiffness="8.0" frictionloss="0.02"/>
              {_inertial(hd.mass, f"{hd.com:.4f} 0 0", (hd.inertia_long, hd.inertia_transverse, hd.inertia_transverse))}
              <geom name="hand" type="box" pos="{hd.length / 2:.4f} 0 0" size="{hd.length / 2:.4f} 0.04 0.015"/>
              <site name="hand_site" pos="{hd.com:.4f} 0 0" size="0.015"/>
              <body name="bottle" pos="{hd.com:.4f} 0 0.02">
                <inertial pos="0 0 {bottle_h / 2:.4f}" mass="{BOTTLE_MASS}" diaginertia="{b_ixx:.6g} {b_ixx:.6g} {b_izz:.6g}"/>
                <geom name="bottle" type="cylinder" pos="0 0 {bottle_h / 2:.4f}" size="{bottle_r} {bottle_h / 2:.4f}" rgba="0.2 0.5 0.9 0.8"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1" ctrlrange="-12 12"/>
    <motor name="elbow_motor" joint="elbow" gear="1" ctrlrange="-12 12"/>
  </actuator>
  <sensor>
    <jointpos name="shoulder_angle" joint="shoulder"/>
    <jointpos name="elbow_angle" joint="elbow"/>
    <jointvel name="shoulder_speed" joint="shoulder"/>
    <jointvel name="elbow_speed" joint="elbow"/>
    <actuatorfrc name="shoulder_torque" actuator="shoulder_motor"/>
    <actuatorfrc name="elbow_torque" actuator="elbow_motor"/>
  </sensor>
</mujoco>
"""
