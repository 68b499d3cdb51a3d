"""Exception types of ksyn.

Two families: user mistakes (bad files, bad flags, bad values) which the CLI reports as one line and
exit code 2, and infrastructure faults (hardware, bus) which carry who/what/why for the operator.
"""

from __future__ import annotations


class KsynError(Exception):
    """Base of every error ksyn raises on purpose."""


class UserInputError(KsynError, ValueError):
    """A user's input is wrong: a file, a flag or a value. The CLI prints it and exits 2.

    `path`, `line` and `col` (1-based) locate the problem when it is in a file; `str()` then
    reads `file:line:col: message` as compilers print it.
    """

    def __init__(self, message: str, path: str | None = None, line: int | None = None,
                 col: int | None = None) -> None:
        self.message = message
        self.path = path
        self.line = line
        self.col = col
        super().__init__(self.__str__())

    def __str__(self) -> str:
        if self.path is None:
            return self.message
        where = str(self.path)
        if self.line is not None:
            where += f":{self.line}"
            if self.col is not None:
                where += f":{self.col}"
        return f"{where}: {self.message}"


class ReportedError(UserInputError):
    """A user mistake whose details the command has already printed; the CLI only exits 2 (and, with
    `--json`, ends stdout with the error line)."""


class ValidationErrors(UserInputError):
    """Several user-input errors found in one pass (e.g. every error of a task file)."""

    def __init__(self, errors: list[UserInputError]) -> None:
        self.errors = list(errors)
        super().__init__("\n".join(str(e) for e in self.errors))

    def __str__(self) -> str:
        return "\n".join(str(e) for e in self.errors)


class PluginError(KsynError):
    """A plugin is missing, failed to import, or does not provide what was asked for."""

    def __init__(self, message: str, plugin: str | None = None) -> None:
        self.plugin = plugin
        super().__init__(message)


class HardwareError(KsynError, ConnectionError):
    """A device did not answer, answered wrongly, or reported a fault."""


class DeviceNotConnectedError(HardwareError):
    """An operation needs `connect()` first."""


class BusError(KsynError):
    """The zenoh bus could not be opened, or a peer did not answer in time."""


class ModelFileError(UserInputError):
    """A model file is unreadable, for another hand, of the wrong shape, or not a ksyn model."""
