"""Errors of the simulator that reach the user as one clear line."""


class SimInputError(ValueError):
    """A bad world file, URDF, sensor profile, config value or action.

    The message names the file and the field (or the agent and the value).
    """
