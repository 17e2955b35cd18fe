"""The one error type a user sees for bad input."""


class ConfigError(ValueError):
    """Bad user input. ``str(err)`` is a single line that names the field and the allowed values.

    The CLI turns it into that line on stderr and exit status 2, with no traceback.
    """

    def __init__(self, field: str, message: str):
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}")


class SimulationError(RuntimeError):
    """A run that produced something a user must not trust (collision, teleport, lost vehicle)."""
