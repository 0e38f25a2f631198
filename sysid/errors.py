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


class UnstableModelError(InputError):
    """A model whose simulation diverges over the data (a pole outside the unit circle)."""


class GeofenceError(InputError):
    """A geofence file is malformed or describes an impossible geofence."""


class PipelineError(InputError):
    """A pipeline file is malformed or a stage failed."""


class InfeasibleSynthesis(RuntimeError):
    """The Lyapunov synthesis problem has no solution, or its result fails the check."""


class MetricsFormatError(InputError):
    """A validation metrics.json is malformed."""


class OutputError(InputError):
    """``--out`` would overwrite or delete something the stage did not create."""


class CertificatesFormatError(InputError):
    """A certificates.json is malformed or does not match the model."""


class NotFittedError(ValueError, AttributeError):
    """A learned attribute (``A_``, ``model_``) read before ``fit`` (scikit-learn's convention:
    ``hasattr`` says False, and it is a ValueError like every other misuse)."""


class ScenarioUnsupported(ValueError):
    """The bundle lacks a family or the cells a scenario needs."""


class MissingInputError(DatasetError):
    """A dataset lacks a reference channel the identification was asked to use.

    Attributes
    ----------
    missing : tuple of str, the absent input names;  requested : tuple of str
    """

    def __init__(self, source, missing, requested, option: str = "inputs"):
        self.missing, self.requested = tuple(missing), tuple(requested)
        super().__init__(source, f"holds no reference {', '.join(missing)} ({option} = "
                         f"{','.join(requested)} needs a log that records it)")


class ScenarioError(InputError):
    """The bundle cannot be flown (unreadable, or no constraint of the scenario)."""


class ParameterError(InputError):
    """A stage parameter has a bad value; ``parameter`` is its Python name (the pipeline key)."""

    def __init__(self, parameter: str, problem: str):
        self.parameter = parameter
        self.template = problem  # may say ``{name}`` where the parameter is named again
        super().__init__(parameter, problem.replace("{name}", parameter))

    def named(self, name: str) -> str:
        """The message with the parameter called ``name`` (a flag, a pipeline key)."""
        return f"{name}: {self.template.replace('{name}', name)}"
