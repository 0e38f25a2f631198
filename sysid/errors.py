"""Exceptions of the offline side.

Every error caused by what the user handed us (a file, a flag, a geofence)
derives from :class:`InputError`, which the command line turns into one line on
stderr and exit code 2.  Anything else is an internal error (exit code 1).
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: names the offending file (or option) and the problem.

    Parameters
    ----------
    source : str
        The file, directory or option at fault.
    problem : str
        What is wrong with it, and where useful what was expected.
    """

    def __init__(self, source: str, problem: str):
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.source}: {problem}")


class LogFormatError(InputError):
    """A flight log cannot be read or does not hold what the pipeline needs."""


class DatasetError(InputError):
    """A dataset artifact is malformed or unusable for the requested stage."""


class IdentificationError(InputError):
    """The data cannot support the requested identification."""


class ModelFormatError(InputError):
    """A model.json is malformed or inconsistent."""


class GeofenceError(InputError):
    """A geofence file is malformed or describes an impossible geofence."""


class PipelineError(InputError):
    """A pipeline file is malformed or a stage failed."""


class InfeasibleSynthesis(RuntimeError):
    """The Lyapunov synthesis problem has no solution, or its result fails the check."""
