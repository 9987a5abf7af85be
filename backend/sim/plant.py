"""The simulated devices behind the loop's plant seams (``backend.sim.loop.Plant``, with
:class:`~backend.sim.exo_trials.ExoPlant` and :class:`~backend.sim.circle_laps.EEPlant`):
``measure()``, ``apply(command)``, ``advance(dt)``, ``gravity_torque()``. The loop does not know
whether it drives MuJoCo, a test's linear plant or, later, hardware.

- :class:`ExoskeletonPlant`: the 5-DOF exoskeleton on the patient's arm. ``apply`` takes the
  assistance torque references (Nm) of the shoulder and elbow, which each joint's LQGi torque servo
  realises through its motor-joint-sensor chain (controllers.md section 3). The virtual patient's
  own torque is applied at the task joint every physics step.
- :class:`EndEffectorPlant`: the UR5-like robot. ``apply`` takes the assistance force (N, 3-vector)
  which the admittance law (controllers.md section 5) sums with the measured hand force and turns
  into joint velocities. The subject's hand force acts on the handle.

Sensor noise comes from a seeded generator; faults from a :class:`FaultInjector`.
"""

from __future__ import annotations

import math
from typing import ClassVar, Protocol, cast

import mujoco
import numpy as np

from backend.controller.admittance import AdmittanceModel, joint_velocities
from backend.controller.lqgi import ELBOW_PLANT, SHOULDER_PLANT, LQGiGains, design_lqgi
from backend.sim.actuators import FaultInjector, NoiseSource, TorqueServo
from backend.sim.circle_laps import EEPlant
from backend.sim.exo_trials import ExoPatientCue, ExoPlant
from backend.sim.loop import Measurement
from backend.sim.models import end_effector as ee_model
from backend.sim.models import exoskeleton as exo_model
from backend.sim.patient import EndEffectorPatient, ExoPatient, VirtualPatient
from backend.sim.stepping import gil_holding_step


class HandForceModel(Protocol):
    """The subject at the end effector's handle (``EndEffectorPatient``, or a test's own)."""

    def force(
        self, t: float, p: tuple[float, float, float], v: tuple[float, float, float], dt: float
    ) -> tuple[float, float, float]: ...

    def set_mode(self, mode: str) -> None: ...


#: the command limit of the exoskeleton motors (command units of the section-3 plants)
EXO_U_MAX = 30.0
EXO_JOINTS = ("shoulder", "elbow")
JOINT_SPEED_LIMIT = 3.0  # rad/s, end effector
JOINT_ACCEL_LIMIT = 40.0  # rad/s^2, end effector
_SITE = mujoco.mjtObj.mjOBJ_SITE


def default_exo_gains() -> dict[str, LQGiGains]:
    return {"shoulder": design_lqgi(*SHOULDER_PLANT), "elbow": design_lqgi(*ELBOW_PLANT)}


class ExoskeletonPlant(ExoPlant):
    """The exoskeleton in MuJoCo with its torque servos, sensors and the patient inside.

    Parameters
    ----------
    patient : VirtualPatient
        Sets the arm's anthropometry and the human torque.
    task_joint : str
        ``"shoulder"`` (pick-and-place) or ``"elbow"`` (table-to-mouth): the joint moved.
    seed : int
        Seeds the sensor noise and the patient.
    actuator_gain : float
        Gain of the simulated actuators relative to the nominal models (robustness).
    torque_noise_nm, angle_noise_rad : float
        Sensor noise standard deviations.
    faults : FaultInjector, optional
        Channels: ``shoulder_angle``, ``elbow_angle``, ``shoulder_torque``, ``elbow_torque``.
    """

    model_version: ClassVar[str] = exo_model.MODEL_VERSION

    def __init__(
        self,
        patient: VirtualPatient,
        task_joint: str = "elbow",
        *,
        seed: int = 0,
        gains: dict[str, LQGiGains] | None = None,
        actuator_gain: float = 1.0,
        torque_noise_nm: float = 0.02,
        angle_noise_rad: float = 0.0005,
        faults: FaultInjector | None = None,
    ) -> None:
        if task_joint not in EXO_JOINTS:
            raise ValueError(f"task_joint must be shoulder or elbow, got {task_joint!r}")
        self.patient = patient
        self.model = mujoco.MjModel.from_xml_string(
            exo_model.exoskeleton_mjcf(patient.weight_kg, patient.height_m)
        )
        self.data = d = mujoco.MjData(self.model)
        self._step = gil_holding_step(self.model, self.data)
        # views of MjData's buffers, fixed for its lifetime (each attribute access makes a new
        # array); memoryviews, because indexing one costs half of ndarray.item() per element
        self._qpos: memoryview[float] = memoryview(d.qpos)
        self._qvel: memoryview[float] = memoryview(d.qvel)
        self._ctrl: memoryview[float] = memoryview(d.ctrl)
        self._bias: memoryview[float] = memoryview(d.qfrc_bias)
        self._applied: memoryview[float] = memoryview(d.qfrc_applied)
        self.dt = float(self.model.opt.timestep)
        m = self.model
        self._dof = tuple(int(m.jnt_dofadr[m.joint(j).id]) for j in EXO_JOINTS)
        self._qadr = tuple(int(m.jnt_qposadr[m.joint(j).id]) for j in EXO_JOINTS)
        self.ranges = tuple(
            (float(m.jnt_range[m.joint(j).id][0]), float(m.jnt_range[m.joint(j).id][1]))
            for j in EXO_JOINTS
        )
        self.task_index = EXO_JOINTS.index(task_joint)
        ss = np.random.SeedSequence(seed)
        noise_seed, patient_seed = ss.spawn(2)
        rng = np.random.default_rng(noise_seed)
        self._tau_noise = NoiseSource(rng, torque_noise_nm)
        self._angle_noise = NoiseSource(rng, angle_noise_rad)
        self.faults = faults if faults is not None else FaultInjector()
        g = gains if gains is not None else default_exo_gains()
        self.servos = tuple(TorqueServo(g[j], EXO_U_MAX, actuator_gain) for j in EXO_JOINTS)
        self.human = ExoPatient(patient, np.random.default_rng(patient_seed))
        self.balancer_nm = exo_model.balancer_torque_nm(patient.weight_kg, patient.height_m)
        self.reset()

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self._time = float(self.data.time)
        # the forearm rests on the table: start at the elbow's lower limit
        self.data.qpos[self._qadr[1]] = self.ranges[1][0]
        mujoco.mj_forward(self.model, self.data)
        for s in self.servos:
            s.reset()
        self._command = (0.0, 0.0)
        self._last = Measurement(0.0, 0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
        self.human_torque = 0.0
        self.applied = (0.0, 0.0)
        self.assistance_hint = 0.0  # the current assistance (Nm), for the patient's slacking
        self.tau0 = 3.5

    @property
    def t(self) -> float:
        return float(self.data.time)

    def angles(self) -> tuple[float, ...]:
        """All five joint angles (rad), true values (for display)."""
        return tuple(self.data.qpos.tolist())

    def true_state(self) -> tuple[float, float]:
        """The task joint's true angle (rad) and speed (rad/s)."""
        i = self.task_index
        return float(self.data.qpos[self._qadr[i]]), float(self.data.qvel[self._dof[i]])

    def measure(self) -> Measurement:
        t = self._time
        faults = self.faults
        last = self._last
        if faults and faults.dropped(t):
            return Measurement(t, last.stamp, last.position, last.velocity, last.effort)
        qpos = self._qpos
        qvel = self._qvel
        an = self._angle_noise
        tn = self._tau_noise
        qa, va = self._qadr, self._dof
        qs = qpos[qa[0]] + an()
        qe = qpos[qa[1]] + an()
        servos = self.servos
        ts = servos[0].torque + tn()
        te = servos[1].torque + tn()
        if faults:
            qs = faults.apply(t, "shoulder_angle", qs)
            qe = faults.apply(t, "elbow_angle", qe)
            ts = faults.apply(t, "shoulder_torque", ts)
            te = faults.apply(t, "elbow_torque", te)
        meas = Measurement(t, t, (qs, qe), (qvel[va[0]], qvel[va[1]]), (ts, te))
        self._last = meas
        return meas

    def apply(self, command: tuple[float, ...]) -> None:
        """Torque references (Nm) for (shoulder, elbow), already limited by the safety envelope.
        The task joint's is also the assistance the patient feels (their slacking follows it)."""
        self._command = (float(command[0]), float(command[1]))
        self.assistance_hint = command[self.task_index]

    def gravity_torque(self) -> tuple[float, ...]:
        """The bias torque (gravity and velocity terms, N·m) at the shoulder and elbow now."""
        bias, dof = self._bias, self._dof
        return (float(bias[dof[0]]), float(bias[dof[1]]))

    def applied_torque(self) -> tuple[float, ...]:
        """What each joint's servo delivered in the last physics step (N·m)."""
        return self.applied

    def patient_torque(self) -> float:
        """The virtual patient's own torque at the task joint in the last step (N·m)."""
        return self.human_torque

    def patient_cue(self) -> ExoPatientCue:
        return self.human

    def advance(self, dt: float) -> None:
        n = 1 if dt == self.dt else max(1, round(dt / self.dt))
        qpos, qvel, bias, applied, ctrl = (
            self._qpos,
            self._qvel,
            self._bias,
            self._applied,
            self._ctrl,
        )
        i = self.task_index
        other = 1 - i
        dof_i, dof_o = self._dof[i], self._dof[other]
        qa_i, qa_o = self._qadr[i], self._qadr[other]
        servo0, servo1 = self.servos
        human = self.human
        tone = self.patient.tone_nm_per_rad
        qa_e, dof_e = self._qadr[1], self._dof[1]
        balancer = self.balancer_nm
        step = self._step
        h_step = self.dt
        for k in range(n):
            meas_tau = self._last.effort
            y0 = servo0.step(self._command[0], meas_tau[0])
            y1 = servo1.step(self._command[1], meas_tau[1])
            ctrl[0] = y0
            ctrl[1] = y1
            self.applied = (y0, y1)
            support = balancer * math.cos(qpos[qa_e])
            # the patient's internal model: the load left after the balancer
            load = bias[dof_i] - (support if i == 1 else 0.0)
            self.human_torque = h = human.torque(
                self._time, qpos[qa_i], qvel[dof_i], load, self.assistance_hint, self.tau0
            )
            applied[dof_i] = h
            # the other joint: the patient's tone holds it near rest
            applied[dof_o] = -tone * qpos[qa_o] - 0.3 * qvel[dof_o]
            # the passive spring balancer of the forearm (not a motor: outside the envelope)
            applied[dof_e] += support
            step()
            self._time += h_step
            if k + 1 < n:
                self.measure()


class EndEffectorPlant(EEPlant):
    """The end-effector robot in MuJoCo, admittance-controlled, with the subject's hand on it.

    Parameters
    ----------
    patient : VirtualPatient
    center, radius : the task circle (m), for the subject's intention and the start pose
    seed : int
    control_period : float
        s. The admittance period (8 ms); ``advance`` runs this many 1 ms physics steps.
    force_noise_n : float
        Standard deviation of the force sensor's noise.
    faults : FaultInjector, optional
        Channels ``force_x``, ``force_y``, ``force_z``, ``pos_x``, ``pos_y``, ``pos_z``.
    """

    model_version: ClassVar[str] = ee_model.MODEL_VERSION

    def __init__(
        self,
        patient: VirtualPatient,
        center: tuple[float, float, float] = (0.0, 0.5, -0.05),
        radius: float = 0.12,
        *,
        seed: int = 0,
        control_period: float = 0.008,
        admittance: AdmittanceModel | None = None,
        force_noise_n: float = 0.1,
        faults: FaultInjector | None = None,
    ) -> None:
        self.patient = patient
        self.center = center
        self.radius = radius
        self.model = mujoco.MjModel.from_xml_string(ee_model.end_effector_mjcf())
        self.data = mujoco.MjData(self.model)
        self._ctrl: memoryview[float] = memoryview(self.data.ctrl)
        self._step = gil_holding_step(self.model, self.data)
        self.dt = float(self.model.opt.timestep)
        self.control_period = control_period
        self.admittance = admittance if admittance is not None else AdmittanceModel()
        m = self.model
        self._handle = m.body("handle").id
        self._site = m.site("hand_site").id
        self._ft_site = m.site("ft_site").id
        ss = np.random.SeedSequence(seed)
        noise_seed, patient_seed = ss.spawn(2)
        self._force_noise = NoiseSource(np.random.default_rng(noise_seed), force_noise_n)
        self.faults = faults if faults is not None else FaultInjector()
        self.human: HandForceModel = EndEffectorPatient(
            patient, np.random.default_rng(patient_seed), center, radius
        )
        # the Jacobian's rows written in place by mj_jacSite: linear (0-2) and angular (3-5)
        self._jac = np.zeros((6, m.nv))
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        d = self.data
        # views of MjData's buffers, fixed for its lifetime, looked up once (each attribute access
        # of MjData makes a new array): a control period reads them without a call to numpy
        self._ft = d.sensor("ft_force").data
        self._ft_rot = d.site_xmat[self._ft_site].reshape(3, 3)
        self._hand: memoryview[float] = memoryview(d.site_xpos[self._site])
        self._handle_quat = d.xquat[self._handle]
        self._handle_rot = d.xmat[self._handle].reshape(3, 3)
        self._handle_force: memoryview[float] = memoryview(d.xfrc_applied[self._handle])
        # buffers MuJoCo writes into, and the twist handed to eq. 9, made once
        self._vel = np.zeros(6)
        self._vel_view = cast("memoryview[float]", self._vel.data)
        self._quat_err = np.zeros(3)
        self._twist = np.zeros(6)
        self._twist_view = cast("memoryview[float]", self._twist.data)
        self.reset()

    def _solve_start_pose(self) -> None:
        m, d = self.model, self.data
        target = np.array([self.center[0] + self.radius, self.center[1], self.center[2]])
        d.qpos[:] = [math.pi / 2, -1.9, 1.9, -1.57, -1.57, 0.0]
        for _ in range(300):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err_p = target - d.site_xpos[self._site]
            zaxis = d.site_xmat[self._site].reshape(3, 3)[:, 2]
            err_r = np.cross(zaxis, np.array([0.0, 0.0, -1.0]))  # handle axis pointing down
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
            dq = joint_velocities(self._jac, np.concatenate([err_p, err_r]), damping=0.05)
            d.qpos[:] += dq
            if np.linalg.norm(err_p) < 1e-6 and np.linalg.norm(err_r) < 1e-6:
                break
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self._time = float(self.data.time)
        self._solve_start_pose()
        self.admittance.reset()
        self._quat_d = self.data.xquat[self._handle].copy()
        self._tare = self._raw_force()  # a force sensor is zeroed before use
        self._command: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._last = Measurement(0.0, 0.0, self.hand_position(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.human_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._qd_cmd: list[float] = [0.0] * self.model.nu

    @property
    def t(self) -> float:
        return float(self.data.time)

    def hand_position(self) -> tuple[float, float, float]:
        x = self._hand
        return (x[0], x[1], x[2])

    def joint_angles(self) -> tuple[float, ...]:
        return tuple(self.data.qpos.tolist())

    def _raw_force(self) -> tuple[float, float, float]:
        """The force sensor's reading in the world frame (N)."""
        r = (self._ft_rot @ self._ft).tolist()
        return (r[0], r[1], r[2])

    def measure(self) -> Measurement:
        d = self.data
        t = self._time
        faults = self.faults
        if faults and faults.dropped(t):
            last = self._last
            return Measurement(t, last.stamp, last.position, last.velocity, last.effort)
        # the sensor sees the handle's weight and the parent's force on it: human = tare - R f
        tare, raw = self._tare, self._raw_force()
        n = self._force_noise
        fh = (tare[0] - raw[0] + n(), tare[1] - raw[1] + n(), tare[2] - raw[2] + n())
        p = self.hand_position()
        mujoco.mj_objectVelocity(self.model, d, _SITE, self._site, self._vel, 0)
        vel = self._vel_view
        v = (vel[3], vel[4], vel[5])
        if faults:
            fh = (
                faults.apply(t, "force_x", fh[0]),
                faults.apply(t, "force_y", fh[1]),
                faults.apply(t, "force_z", fh[2]),
            )
            p = (
                faults.apply(t, "pos_x", p[0]),
                faults.apply(t, "pos_y", p[1]),
                faults.apply(t, "pos_z", p[2]),
            )
        meas = Measurement(t, t, p, v, fh)
        self._last = meas
        return meas

    def apply(self, command: tuple[float, ...]) -> None:
        """Assistance force (N, 3-vector), already limited by the safety envelope."""
        self._command = (float(command[0]), float(command[1]), float(command[2]))

    def gravity_torque(self) -> tuple[float, ...]:
        """The bias torque of the robot's joints (N·m; its own controller compensates it)."""
        return tuple(float(x) for x in self.data.qfrc_bias)

    def subject(self) -> HandForceModel:
        return self.human

    def advance(self, dt: float) -> None:
        m, d = self.model, self.data
        meas = self._last
        c = self._command
        fh = meas.effort
        f_ah = (c[0] + fh[0], c[1] + fh[1], c[2] + fh[2])  # eq. 5, seed 2
        xdot = self.admittance.step(f_ah, dt)  # eq. 6
        # orientation error as a rotation vector in the world frame (Euler-angle differences are
        # singular with the handle pointing down, where the robot works)
        res = self._quat_err
        mujoco.mju_subQuat(res, self._quat_d, self._handle_quat)
        e = (self._handle_rot @ res).tolist()
        zero = (0.0, 0.0, 0.0)
        omega = self.admittance.orientation_rate(zero, (e[0], e[1], e[2]), zero)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self._site)
        tw = self._twist_view
        tw[0], tw[1], tw[2] = xdot
        tw[3], tw[4], tw[5] = omega
        qd = joint_velocities(self._jac, self._twist, damping=0.02)  # eq. 9
        # the robot's joint speed and acceleration limits (as a UR5's speedj), on plain floats:
        # six comparisons cost less than one numpy call
        step = JOINT_ACCEL_LIMIT * dt
        prev = self._qd_cmd
        ctrl = self._ctrl
        out: list[float] = []
        for k, v in enumerate(qd.tolist()):
            p = prev[k]
            lo, hi = p - step, p + step
            v = lo if v < lo else v
            v = hi if v > hi else v
            v = -JOINT_SPEED_LIMIT if v < -JOINT_SPEED_LIMIT else v
            v = JOINT_SPEED_LIMIT if v > JOINT_SPEED_LIMIT else v
            ctrl[k] = v
            out.append(v)
        self._qd_cmd = out
        n = max(1, round(dt / self.dt))
        # the hand force is updated at the control rate (125 Hz, far above human bandwidth)
        v = meas.velocity
        f = self.human.force(self._time, self.hand_position(), (v[0], v[1], v[2]), dt)
        self.human_force = f
        xf = self._handle_force
        xf[0], xf[1], xf[2] = f
        h = self.dt
        for _ in range(n):
            self._step()
            self._time += h
