"""The device registry and the declarations every layer shares (docs/architecture.md).

- :mod:`backend.vocabulary.kinds`: the ``StrEnum`` vocabularies (device, task, controller, status).
- :mod:`backend.vocabulary.declare`: how parameters, results and signals are declared.
- :mod:`backend.devices.registry`: one ``DeviceSpec`` per device kind.
- :mod:`backend.devices.exoskeleton`, :mod:`backend.devices.end_effector`: the two devices.
- :mod:`backend.devices.play`: play a protocol by name through the one closed loop.

This ``__init__`` imports nothing, so the database models may use the enums without loading
the simulator.
"""
