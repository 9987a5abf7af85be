"""``mj_step`` for the 1 kHz loop without giving up the GIL.

The Python bindings release the GIL around every MuJoCo call. In the service, where API requests
and other sessions run Python in other threads, taking it back after each 10 µs step waits for
the switch interval (5 ms): measured here, a step cost 8.6 ms instead of 9.5 µs with two busy
Python threads beside it, so a real-time session fell seconds behind. Called through
``ctypes.PyDLL`` (which keeps the GIL) the step costs the same 9.5 µs alone and 23 µs with two
busy threads (a fair share), see bench/README.md.

The library is the one the bindings load (same file, same version). The models of this
repository are small and fixed, so MuJoCo's fatal errors (arena overflow) cannot happen in a
step; numerical instability only sets warnings, which the plants check as before.
"""

from __future__ import annotations

import ctypes
import functools
from collections.abc import Callable
from pathlib import Path

import mujoco


@functools.cache
def _library() -> ctypes.PyDLL:
    here = Path(mujoco.__file__).parent
    found = sorted(here.glob("libmujoco.so*")) or sorted(here.glob("libmujoco*.dylib"))
    if not found:  # pragma: no cover - a wheel without the shared library
        raise ImportError(f"libmujoco not found beside the mujoco bindings in {here}")
    lib = ctypes.PyDLL(str(found[0]))
    lib.mj_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.mj_step.restype = None
    return lib


def gil_holding_step(model: mujoco.MjModel, data: mujoco.MjData) -> Callable[[], None]:
    """A function that advances ``data`` by one ``mj_step`` without releasing the GIL."""
    return functools.partial(_library().mj_step, model._address, data._address)
