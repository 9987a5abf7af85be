"""The seed-2 end-effector robot: a 6-DOF arm with UR5 kinematics and an instrumented handle.

Kinematics: the UR5's standard Denavit-Hartenberg parameters (Universal Robots, "DH parameters for
calculations of kinematics and dynamics"):

| i | a (m) | d (m) | alpha (rad) |
|---|---|---|---|
| 1 | 0 | 0.089159 | pi/2 |
| 2 | -0.425 | 0 | 0 |
| 3 | -0.39225 | 0 | 0 |
| 4 | 0 | 0.10915 | pi/2 |
| 5 | 0 | 0.09465 | -pi/2 |
| 6 | 0 | 0.0823 | 0 |

Each link body sits at its DH frame i-1 with its joint about local z; the next frame is offset by
``Tz(d) Tx(a) Rx(alpha)``. Link masses are the UR5's published values, with gravity compensated
(``gravcomp``), as the real controller does. Joints are velocity-servoed (the admittance law,
controllers.md section 5, commands joint velocities). The handle hangs below the flange through a
6-axis force/torque sensor; the subject's forearm rests on it and the hand force is applied to the
handle body.
"""

from __future__ import annotations

import math

MODEL_VERSION = "ee-1"
TIMESTEP = 0.001
UR5_DH = (  # (a, d, alpha)
    (0.0, 0.089159, math.pi / 2),
    (-0.425, 0.0, 0.0),
    (-0.39225, 0.0, 0.0),
    (0.0, 0.10915, math.pi / 2),
    (0.0, 0.09465, -math.pi / 2),
    (0.0, 0.0823, 0.0),
)
UR5_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
HANDLE_MASS = 0.25
JOINTS = tuple(f"j{i}" for i in range(1, 7))
#: m. Position of the robot base in the task frame: the task circle's centre (0, 0.5, -0.05) m is
#: expressed in the base frame, as in the paper.
BASE_POS = (0.0, 0.0, 0.0)


def _quat_rx(alpha: float) -> str:
    return f"{math.cos(alpha / 2):.9f} {math.sin(alpha / 2):.9f} 0 0"


def end_effector_mjcf(kv: float = 300.0) -> str:
    """The MJCF text of the end-effector robot; ``kv`` (N m s/rad) is the velocity servo gain."""
    open_tags = []
    close_tags = []
    pos, quat = "0 0 0", "1 0 0 0"
    for i, ((a, d, alpha), m) in enumerate(zip(UR5_DH, UR5_MASSES, strict=True), start=1):
        inertia = max(m * 0.05**2, 1e-4)
        link_len = max(abs(a), abs(d), 0.05)
        open_tags.append(
            f'<body name="link{i}" pos="{pos}" quat="{quat}" gravcomp="1">'
            f'<joint name="j{i}" axis="0 0 1" range="-6.2832 6.2832" damping="0.5" armature="0.05"/>'
            f'<inertial pos="0 0 0" mass="{m}" diaginertia="{inertia:.5g} {inertia:.5g} {inertia:.5g}"/>'
            f'<geom type="capsule" fromto="0 0 0 {a:.5f} 0 {d:.5f}" size="0.04" rgba="0.6 0.65 0.7 1"/>'
            f'<geom type="cylinder" size="0.05 {0.06 if i < 4 else 0.045}" rgba="0.3 0.5 0.8 1"/>'
        )
        close_tags.append("</body>")
        pos, quat = f"{a:.6f} 0 {d:.6f}", _quat_rx(alpha)
        del link_len
    flange = (
        f'<body name="flange" pos="{pos}" quat="{quat}" gravcomp="1">'
        '<inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>'
        '<site name="ft_site" pos="0 0 0" size="0.01"/>'
        f'<body name="handle" pos="0 0 0.04" gravcomp="1">'
        f'<inertial pos="0 0 0.03" mass="{HANDLE_MASS}" diaginertia="2e-4 2e-4 1e-4"/>'
        '<geom type="cylinder" pos="0 0 0.03" size="0.02 0.03" rgba="0.9 0.5 0.2 1"/>'
        '<site name="hand_site" pos="0 0 0.03" size="0.012"/>'
        "</body></body>"
    )
    chain = "".join(open_tags) + flange + "".join(reversed(close_tags))
    actuators = "".join(
        f'<velocity name="{j}_vel" joint="{j}" kv="{kv}" ctrlrange="-3.14 3.14" '
        f'forcerange="-150 150"/>'
        for j in JOINTS
    )
    return f"""<mujoco model="reachassist_end_effector">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <body name="base" pos="{" ".join(map(str, BASE_POS))}">
      {chain}
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
  </sensor>
</mujoco>
"""
