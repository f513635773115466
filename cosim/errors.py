"""User-facing errors: one line, exit code 2, never a traceback."""


class CosimError(Exception):
    """An error the user can fix: bad experiment file, missing FMU, unknown variable.

    The message is one line and names the file, the field (and line where known) and what
    was expected. The CLI prints it as ``cosim: error: <message>`` and exits with code 2.
    """

    exit_code = 2

    def __init__(self, message: str = "", *args) -> None:
        # one line whatever the message quotes (a multi-line --set value, a key with a newline)
        super().__init__(str(message).replace("\r", "\\r").replace("\n", "\\n"), *args)


class ConfigError(CosimError):
    """The experiment file (or a ``--set`` override) is invalid."""


class FMUError(CosimError):
    """An FMU cannot be loaded, lacks a variable, or failed during the run."""


class SimulationError(CosimError):
    """The co-simulation stopped: an FMU call failed or produced a non-finite value.

    Not the user's input at fault, so the exit code is 1; the trace and report stay.
    """

    exit_code = 1
