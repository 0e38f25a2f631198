"""Exceptions of the offline side, and how their messages name an option.

Every error caused by what the user handed us (a file, an option, a geofence)
derives from :class:`InputError`, which the command line turns into one line on
stderr and exit code 2.  Anything else is an internal error (exit code 1).

A message names an option by its Python name, through :func:`opt`
(``f"pass {opt('pose_topic', 'TOPIC')}"``), never by a command-line flag: the
library is called from Python, from a pipeline file and from the command line,
and each caller names the option in its own words.  ``str(exc)`` says the Python
keyword (``pose_topic=TOPIC``, :func:`keyword`); the command line says its flag
(``--pose-topic TOPIC``, :func:`sysid.options.flags`) and ``sysid run`` the
pipeline key (``pose_topic = TOPIC``, :func:`pipeline_key`), each through
:meth:`InputError.rendered`.
"""

from __future__ import annotations

import re
from typing import Callable

_OPEN, _CLOSE, _VALUE = "\u27e6", "\u27e7", "\x1f"
_SWITCH = {True: "\x1eon", False: "\x1eoff"}
_MARK = re.compile(f"{_OPEN}([A-Za-z_][A-Za-z0-9_]*)(?:{_VALUE}(.*?))?{_CLOSE}", re.DOTALL)

Namer = Callable[[str, "str | bool | None"], str]
"""``namer(name, value)``: how a caller calls option ``name`` (given ``value``, when not None) in its words."""


def opt(name: str, value: str | bool | None = None) -> str:
    """A placeholder naming the option ``name`` (its Python name) in a message.

    ``value`` is what the message tells the user to give it: a text (``"TOPIC"``,
    ``"csv|ulog"``) or, for a switch, True or False.  The placeholder is rendered
    by :func:`render` (``str(exc)`` of an :class:`InputError` renders it as the
    Python keyword); it never reaches a user as it is.
    """
    if not name.isidentifier():
        raise ValueError(f"an option's Python name is an identifier, got {name!r}")
    if value is None:
        return f"{_OPEN}{name}{_CLOSE}"
    text = _SWITCH[value] if isinstance(value, bool) else str(value)
    return f"{_OPEN}{name}{_VALUE}{text}{_CLOSE}"


def keyword(name: str, value: str | bool | None = None) -> str:
    """Python's words: ``pose_topic``, ``pose_topic=TOPIC``, ``force=True``."""
    return name if value is None else f"{name}={value}"


def pipeline_key(name: str, value: str | bool | None = None) -> str:
    """A pipeline file's words (TOML): ``pose_topic``, ``pose_topic = TOPIC``, ``salvage = true``."""
    if value is None:
        return name
    return f"{name} = {str(value).lower() if isinstance(value, bool) else value}"


def render(text: str, namer: Namer = keyword) -> str:
    """``text`` with each :func:`opt` placeholder replaced by ``namer(name, value)``."""
    def one(m):
        raw = m.group(2)
        value = next((v for v, t in _SWITCH.items() if t == raw), raw)
        return namer(m.group(1), value)
    return _MARK.sub(one, text)


def options_in(text: str) -> set[str]:
    """The options ``text`` names through :func:`opt`."""
    return {m.group(1) for m in _MARK.finditer(text)}


class InputError(ValueError):
    """Bad input: names the offending file (or option) and the problem.

    Parameters
    ----------
    source : str
        The file, directory or option at fault (an option as :func:`opt` names it).
    problem : str
        What is wrong with it, and where useful what was expected; options in it
        are named through :func:`opt`.

    ``source``, ``problem`` and ``str(exc)`` name options by their Python keyword;
    :meth:`rendered` names them as another caller does (a flag, a pipeline key), and
    ``marked`` is the problem with its :func:`opt` placeholders, for a message built on it.
    """

    def __init__(self, source: str, problem: str):
        self._source, self.marked = str(source), str(problem)
        self.source = render(self._source)
        self.problem = render(self.marked)
        super().__init__(f"{self.source}: {self.problem}")

    def rendered(self, namer: Namer) -> str:
        """The message with each option it names called ``namer(name, value)``."""
        return render(f"{self._source}: {self.marked}", namer)


class LogFormatError(InputError):
    """A flight log cannot be read or does not hold what the pipeline needs."""


class DatasetError(InputError):
    """A dataset artifact is malformed or unusable for the requested stage."""


class IdentificationError(InputError):
    """The data cannot support the requested identification."""


class GramNotDefinite(IdentificationError):
    """A merged Hankel Gram matrix (``H H^T`` summed over logs) that is not safely positive
    definite: a merged fit then takes the QR merge of the same logs instead
    (:mod:`sysid.identification.merged`)."""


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
    """``out`` would overwrite or delete something the stage did not create."""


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

    def __init__(self, source, missing, requested):
        self.missing, self.requested = tuple(missing), tuple(requested)
        super().__init__(source, f"holds no reference {', '.join(missing)} ({opt('inputs', ','.join(requested))} "
                         "needs a log that records it)")


class ScenarioError(InputError):
    """The bundle cannot be flown (unreadable, or no constraint of the scenario)."""


class ParameterError(InputError):
    """A stage parameter has a bad value; ``parameter`` is its Python name (the pipeline key).

    ``problem`` may say ``{name}`` where the parameter is named again.  A name that is
    no identifier (a user's misspelt key, ``datasets[1]``) is shown as it is."""

    def __init__(self, parameter: str, problem: str):
        self.parameter = parameter
        shown = opt(parameter) if parameter.isidentifier() else parameter
        super().__init__(shown, problem.replace("{name}", shown))
