"""Loading and verifying a controller bundle (numpy + standard library only).

See ``docs/bundle.md`` for the contract.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCHEMA_MAJOR = 1


class BundleError(ValueError):
    """A bundle is malformed, tampered with, or of an unknown major version."""


@dataclass(frozen=True)
class Wall:
    """Half-space ``c . p + d >= 0`` (admissible side)."""

    name: str
    c: np.ndarray  # (3,)
    d: float


@dataclass(frozen=True)
class Cylinder:
    """Vertical infinite cylinder, admissible outside: ``||p_xy - center|| >= radius``."""

    name: str
    center: np.ndarray  # (2,)
    radius: float


@dataclass(frozen=True)
class Certificate:
    """Lyapunov matrix of one constraint, with its independent check values."""

    name: str
    kind: str  # "wall" | "cylinder"
    P: np.ndarray  # (n, n)
    checks: dict


@dataclass(frozen=True)
class Bundle:
    """An immutable, verified controller bundle.

    Attributes
    ----------
    schema_version : str
    bundle_id : str, sha256 of the canonical content
    A, B, C, D : ndarray, continuous model (n,n), (n,3), (3,n), (3,3)
    dt : float, model sample period [s]
    Ad, Bd : ndarray, discrete model at ``dt``
    S : ndarray (n, 6), state map: x_model = S @ (x_meas - offset)
    offset : ndarray (6,)
    E : ndarray (n, 3), e0 : ndarray (n,), equilibrium x_bar(v) = E @ v + e0
    walls, cylinders : tuple of Wall / Cylinder
    certificates : tuple of Certificate, walls first then cylinders
    kappa, eta, zeta, delta : float, ERG parameters
    estimator : dict, velocity Kalman filter settings
    raw : dict, the parsed document (read-only by convention)
    """

    schema_version: str
    bundle_id: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    S: np.ndarray
    offset: np.ndarray
    E: np.ndarray
    e0: np.ndarray
    walls: tuple[Wall, ...]
    cylinders: tuple[Cylinder, ...]
    certificates: tuple[Certificate, ...]
    kappa: float
    eta: float
    zeta: float
    delta: float
    estimator: dict
    raw: dict

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])
