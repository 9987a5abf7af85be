"""Domain exceptions of the controller library (they subclass the builtins they refine)."""


class ControllerParameterError(ValueError):
    """A controller parameter is outside its meaningful range (raised at construction)."""


class ControllerInputError(ValueError):
    """A measurement or score handed to a controller is not finite or not in its domain."""
