"""MuJoCo devices, virtual patients, tasks, cohorts and the one closed loop.

The only package that imports mujoco. Entry point: :func:`run_protocol`.
"""

from backend.sim.runner import (
    LapRecord,
    LoopHooks,
    ProtocolError,
    ProtocolResult,
    StopFlag,
    TrialRecord,
    run_protocol,
)

__all__ = [
    "LapRecord",
    "LoopHooks",
    "ProtocolError",
    "ProtocolResult",
    "StopFlag",
    "TrialRecord",
    "run_protocol",
]
