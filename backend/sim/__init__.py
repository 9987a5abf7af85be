"""MuJoCo devices, virtual patients, tasks, cohorts and the one closed loop.

The only package that imports mujoco. The loop and its seams: :mod:`backend.sim.loop`; the
tasks that plug into it: :mod:`backend.sim.exo_trials`, :mod:`backend.sim.circle_laps`. A
protocol is played by name through the device registry: ``backend.devices.play.run_protocol``.
"""

from backend.sim.loop import LoopHooks, StopFlag
from backend.sim.results import CircleLapResult, ExoTrialResult, TrialRecord
from backend.vocabulary.declare import ProtocolError

__all__ = [
    "CircleLapResult",
    "ExoTrialResult",
    "LoopHooks",
    "ProtocolError",
    "StopFlag",
    "TrialRecord",
]
