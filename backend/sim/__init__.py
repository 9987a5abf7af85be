"""MuJoCo devices, virtual patients, tasks, cohorts and the closed loop (issue 3).

The only package that imports mujoco.
"""
