"""Certificates: Lyapunov matrices per constraint, their independent checks, and certificates.json.

Every P leaving :func:`certify` has been checked with numpy/scipy eigenvalues,
independently of the SDP solver that produced it:

- ``lyapunov_max_eig = max eig(A^T P + P A) <= tolerance``;
- ``cover_min_eig = min eig(P - G^T G) >= -tolerance`` with ``G = c_x^T`` for a
  wall (``c_x = C^T c / ||c||``) and ``G = C_xy`` for a cylinder.  For a cylinder
  this value is a lower bound of ``min_n min eig(P - C^T n n^T C)`` over the
  horizontal unit directions ``n`` (``C_xy^T C_xy >= C^T n n^T C``) and is
  ``>= 0`` exactly when every direction is covered;
- ``P_min_eig > 0`` (and a Cholesky factorisation succeeds);
- ``symmetry_error = max |P - P^T| <= tolerance``.

``tolerance = rtol * max(1, max eig(P))``.  A failing check raises
:class:`~sysid.errors.InfeasibleSynthesis`: it is an error, not a warning.

certificates.json (written atomically)::

    format            "sysid-certificates";  format_version 1
    model             {A (n,n), C (3,n), sha256}   the matrices certified (links to model.json)
    geofence          {walls: [{name, c, d}], cylinders: [{name, center, radius}], start}, in the paper
                      frame (NED); a geofence file that declared another frame (``frame = "enu"``) adds
                      frame {declared, target: "ned", matrix, rule, as_written}: the declaration and
                      the file as written, beside the converted constraints it was certified on
    options           {objective, eps, solver}
    certificates      [{name, kind: wall|cylinder, P (n,n), objective, checks}]  walls, then cylinders
    robust            (robust certificates only, :mod:`sysid.certification.robust`) the model set, ``w``, the
                      reference box, per constraint its original and tightened d / radius, decay and
                      disturbance level, the confidence and the claim; ``geofence`` is then the TIGHTENED one

Reading it re-checks every P against the stored A and C.
"""

from __future__ import annotations

import hashlib
import json
from sysid.errors import CertificatesFormatError  # noqa: F401  (defined in sysid.errors; raised here)
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.atomic import write_json
from sysid.certification.geofence import Cylinder, Geofence, Wall, parse_geofence
from sysid.certification.checks import DEFAULT_RTOL, check_certificate, check_failures, check_values, cover_for  # noqa: F401
from sysid.certification.lyapunov import SynthesisOptions, check_stable, synthesize

FORMAT = "sysid-certificates"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Certificate:
    """A checked Lyapunov matrix for one constraint.

    Attributes
    ----------
    name : str, constraint name
    kind : {"wall", "cylinder"}
    P : ndarray (n, n), symmetric positive definite, model state basis
    objective : str, objective that produced P
    checks : dict, check values (see module docstring)
    """

    name: str
    kind: str
    P: np.ndarray
    objective: str
    checks: dict

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "kind": self.kind,
            "P": self.P.tolist(),
            "objective": self.objective,
            "checks": dict(self.checks),
        }


@dataclass(frozen=True)
class CertificateSet:
    """Contents of a certificates.json.

    Attributes
    ----------
    A : ndarray (n, n), continuous state matrix the certificates were computed for
    C : ndarray (3, n), position output matrix
    geofence : Geofence
    options : SynthesisOptions
    certificates : tuple of Certificate, walls then cylinders
    """

    A: np.ndarray
    C: np.ndarray
    geofence: Geofence
    options: SynthesisOptions
    certificates: tuple[Certificate, ...]
    families: tuple = ()  # sysid.certification.families.FamilyCertificate, one per [[family]] of the geofence
    robust: dict | None = None  # sysid.certification.robust: the set, w, tightening per constraint, the claim


def certify(A, C, geofence: Geofence, options: SynthesisOptions = SynthesisOptions(),
            rtol: float = DEFAULT_RTOL) -> tuple[Certificate, ...]:
    """Synthesize and check one certificate per constraint (walls, then cylinders).

    Constraints with the same cover matrix (all cylinders; walls with the same
    unit normal) share one solve.

    Parameters
    ----------
    A : ndarray (n, n), continuous state matrix [1/s], Hurwitz
    C : ndarray (3, n), position output matrix
    geofence : Geofence
    options : SynthesisOptions

    Raises
    ------
    InfeasibleSynthesis
        A solve failed or a certificate failed its check.
    """
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    check_stable(A)
    cache: dict[bytes, np.ndarray] = {}
    out = []
    for con in geofence.constraints:
        G = cover_for(C, con)
        key = np.round(G.T @ G, 12).tobytes()  # P depends on G only through G^T G
        if key not in cache:
            cache[key] = synthesize(A, G, options)
        P = cache[key]
        checks = check_certificate(A, P, G, con.name, rtol)
        kind = "wall" if isinstance(con, Wall) else "cylinder"
        out.append(Certificate(con.name, kind, P.copy(), options.objective, checks))
    return tuple(out)


def model_digest(A, C) -> str:
    """sha256 of the canonical JSON of ``{"A": A, "C": C}`` (links certificates to a model)."""
    doc = {"A": np.asarray(A, dtype=float).tolist(), "C": np.asarray(C, dtype=float).tolist()}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def certificates_document(A, C, geofence: Geofence, options: SynthesisOptions,
                          certificates, families=(), robust: dict | None = None) -> dict:
    """The JSON document of certificates.json (``families``: :mod:`sysid.certification.families`, key absent when
    none; ``robust``: :mod:`sysid.certification.robust`, the geofence then being the tightened one)."""
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model": {"A": np.asarray(A, float).tolist(), "C": np.asarray(C, float).tolist(),
                  "sha256": model_digest(A, C)},
        "geofence": geofence.to_dict(),
        "options": {"objective": options.objective, "eps": options.eps_value, "solver": options.solver},
        "certificates": [c.to_dict() for c in certificates],
    }
    if families:
        doc["families"] = [f.to_dict() for f in families]
    if robust is not None:
        doc["robust"] = robust
    return doc


def write_certificates(path, A, C, geofence: Geofence, options: SynthesisOptions, certificates,
                       families=(), robust: dict | None = None) -> Path:
    """Write certificates.json atomically; returns the path."""
    doc = certificates_document(A, C, geofence, options, certificates, families, robust)
    return write_json(path, doc, indent=1, allow_nan=False)


def read_certificates(path, rtol: float = DEFAULT_RTOL) -> CertificateSet:
    """Read certificates.json and re-check every certificate against its stored A.

    Raises
    ------
    CertificatesFormatError
        Unreadable or malformed file.
    InfeasibleSynthesis
        A stored certificate fails its check.
    """
    path = Path(path)
    from sysid.jsonio import read_json

    doc = read_json(path, CertificatesFormatError, "certificates.json")
    if not isinstance(doc, dict):
        raise CertificatesFormatError(path, "top level must be a JSON object")
    try:
        if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
            raise CertificatesFormatError(
                path, f"not a {FORMAT} v{FORMAT_VERSION} file "
                      f"(format={doc.get('format')!r}, format_version={doc.get('format_version')!r})")
        A = _matrix(doc["model"]["A"], path, "model.A")
        C = _matrix(doc["model"]["C"], path, "model.C")
        n = A.shape[0]
        if A.shape != (n, n) or C.shape != (3, n):
            raise CertificatesFormatError(path, f"model shapes A {A.shape}, C {C.shape} are inconsistent")
        fence = parse_geofence(doc["geofence"], source=str(path))
        opt = doc["options"]
        options = SynthesisOptions(objective=opt["objective"], eps=float(opt["eps"]), solver=opt["solver"])
        entries = doc["certificates"]
        if len(entries) != len(fence.constraints):
            raise CertificatesFormatError(
                path, f"{len(entries)} certificates for {len(fence.constraints)} constraints")
        certs = []
        for entry, con in zip(entries, fence.constraints):
            kind = "wall" if isinstance(con, Wall) else "cylinder"
            if entry["name"] != con.name or entry["kind"] != kind:
                raise CertificatesFormatError(
                    path, f"certificate '{entry['name']}' ({entry['kind']}) does not match "
                          f"constraint '{con.name}' ({kind})")
            P = _matrix(entry["P"], path, f"certificate '{con.name}' P")
            if P.shape != (n, n):
                raise CertificatesFormatError(path, f"certificate '{con.name}' P has shape {P.shape}, expected {(n, n)}")
            checks = check_certificate(A, P, cover_for(C, con), con.name, rtol)
            certs.append(Certificate(con.name, kind, P, entry["objective"], checks))
        from sysid.certification.families import read_family_entries

        families = read_family_entries(doc.get("families", []), A, C, fence, path, rtol)
        robust = doc.get("robust")
        if robust is not None:
            from sysid.certification.robust import section_problem

            why = section_problem(robust, fence)
            if why:
                raise CertificatesFormatError(path, f"robust: {why}")
    except (KeyError, TypeError, AttributeError) as exc:
        raise CertificatesFormatError(path, f"malformed certificates: missing or bad key {exc}") from None
    return CertificateSet(A=A, C=C, geofence=fence, options=options, certificates=tuple(certs),
                          families=families, robust=robust)


def _matrix(value, path, what) -> np.ndarray:
    try:
        M = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise CertificatesFormatError(path, f"{what} is not a numeric matrix") from None
    if M.ndim != 2 or not np.all(np.isfinite(M)):
        raise CertificatesFormatError(path, f"{what} must be a finite 2-D matrix")
    return M


def wall_gamma(P, C, wall: Wall, x_bar, offset=None) -> float:
    """Level-set bound of a wall, eq. (9) with the normalised normal.

    ``Gamma = (c_x^T x_bar + d_hat')^2 / (c_x^T P^-1 c_x)`` with
    ``c_x = C^T c_hat`` and ``d_hat' = d_hat + c_hat . offset`` (position
    ``p = C x + offset``).  The level set ``{V <= Gamma}`` is the largest one
    inside the wall's half-space.  Returns 0 when ``x_bar`` is not admissible.

    Parameters
    ----------
    P : ndarray (n, n); C : ndarray (3, n); x_bar : ndarray (n,) [model state]
    offset : ndarray (3,) or None, position offset [m]
    """
    c_hat = wall.c_hat
    d = wall.d_hat + (0.0 if offset is None else float(c_hat @ np.asarray(offset, float)))
    cx = np.asarray(C, float).T @ c_hat
    s = float(cx @ np.asarray(x_bar, float) + d)
    if s <= 0:
        return 0.0
    return s * s / float(cx @ np.linalg.solve(P, cx))


def cylinder_gamma(P, C, cylinder: Cylinder, x_bar, offset=None) -> float:
    """Level-set bound of a vertical cylinder at the boundary point closest to the equilibrium.

    With ``p_bar = C x_bar + offset`` and ``n`` the horizontal outward unit
    normal from the axis towards ``p_bar``, the tangent half-space
    ``n . (p - p_tilde) >= 0`` at ``p_tilde = center + r n`` excludes the
    (convex) disk, and ``Gamma = (n . (p_bar - p_tilde))^2 / (n_x^T P^-1 n_x)``
    with ``n_x = C^T n`` is the largest level inside it (PAPER_NOTES, eqs. 11-12
    corrected).  Returns 0 when ``p_bar`` is inside the cylinder or on its axis.

    Parameters
    ----------
    P : ndarray (n, n); C : ndarray (3, n); x_bar : ndarray (n,) [model state]
    offset : ndarray (3,) or None, position offset [m]
    """
    p_bar = np.asarray(C, float) @ np.asarray(x_bar, float)
    if offset is not None:
        p_bar = p_bar + np.asarray(offset, float)
    rel = p_bar[:2] - np.asarray(cylinder.center, float)
    dist = float(np.hypot(rel[0], rel[1]))
    if dist <= cylinder.radius:
        return 0.0
    n = np.array([rel[0] / dist, rel[1] / dist, 0.0])
    nx = np.asarray(C, float).T @ n
    s = dist - cylinder.radius
    return s * s / float(nx @ np.linalg.solve(P, nx))
