"""What a device's recording draws, whichever device (the registry's ``view``)."""

from __future__ import annotations

from backend.viz.circle import CircleView
from backend.viz.exo import ExoView

DeviceView = ExoView | CircleView
