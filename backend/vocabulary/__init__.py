"""The vocabulary every layer shares, below all of them: the closed sets of names (``kinds``:
devices, tasks, controllers, statuses) and how a device declares its parameters, results and
signals (``declare``). The standard library only: the simulator (compiled), the database's
models, the schemas and the device registry all import it, and it imports none of them."""
