"""The one error family of the command line: ``main`` catches :class:`CliError` once and prints one line.

plant/ knows nothing of the command line, so its bad-input error (``ScenarioError``) is registered
as a virtual :class:`UserError` here rather than inheriting from it (``isinstance`` sees it; ``main``
matches with isinstance, since ``except`` does not consult virtual subclasses).
"""

from __future__ import annotations

from abc import ABCMeta


class CliError(Exception, metaclass=ABCMeta):
    """Reported as ``rotor-cosim COMMAND: error: <message>`` with ``exit_code``, no traceback."""

    exit_code = 2


class UserError(CliError):
    """A user's mistake (bad option, file, range): exit code 2."""


class RunFailed(CliError):
    """Valid input, but the work could not be done (bus, FMU or controller unavailable): exit code 1."""

    exit_code = 1


def _register_plant_errors() -> None:
    from plant.scenario import ScenarioError

    UserError.register(ScenarioError)


_register_plant_errors()


class RunError(RunFailed, RuntimeError):
    """A run could not start (bus, FMU or controller unavailable)."""
