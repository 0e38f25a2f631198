"""Family certificates: one Lyapunov matrix for every constraint of a declared family.

A run-time update (:meth:`erg.Governor.update_geofence`) may add or move any wall or
cylinder of a family the bundle certifies, with no solver on board.  The level set
``{V <= Gamma}`` of ANY Lyapunov matrix P of the model lies inside a half-space
``n . p + d >= 0`` (``n`` a unit normal) when ``Gamma = max(n . p_bar + d, 0)^2 / (n_x^T P^-1 n_x)``,
``n_x = C^T n``; what a certificate adds is the scale ``P >= n_x n_x^T``.  One P serves
a whole family when it covers every member's normal:

- ``wall/horizontal`` (every wall with a horizontal unit normal ``n = (n_x, n_y, 0)``):
  ``P >= C^T n n^T C`` for all such n  <=>  ``P >= C_xy^T C_xy`` (``C_xy = C[:2]``),
  because ``max_n (n^T C_xy x)^2 = ||C_xy x||^2``;
- ``wall/any`` (every wall): ``P >= C^T C``, by the same argument in 3-D;
- ``cylinder`` (every vertical cylinder, admissible outside): the tangent half-space at
  the boundary point closest to the equilibrium has a horizontal normal, so the cover
  is again ``P >= C_xy^T C_xy``.

Each family's P is synthesised by :func:`sysid.certification.lyapunov.synthesize` with that cover
matrix and proof-checked by :func:`sysid.certification.certificates.check_certificate` (the
Lyapunov and cover eigenvalues), exactly like a per-constraint certificate.  They
are written to certificates.json (``families``) and to the bundle, where
:func:`erg.load_bundle` checks them again against the bundle's own A and C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import InfeasibleSynthesis
from sysid.certification.geofence import Family, Geofence
from sysid.certification.lyapunov import SynthesisOptions, synthesize


@dataclass(frozen=True)
class FamilyCertificate:
    """A checked Lyapunov matrix valid for every member of a family.

    Attributes
    ----------
    kind : {"wall", "cylinder"}
    normals : {"horizontal", "any"} or None (walls only)
    P : ndarray (n, n), symmetric positive definite, model state basis
    objective : str
    checks : dict, as :func:`sysid.certification.certificates.check_values` (cover with :func:`family_cover`)
    """

    kind: str
    normals: str | None
    P: np.ndarray
    objective: str
    checks: dict

    @property
    def key(self) -> str:
        return Family(self.kind, self.normals).key

    def to_dict(self) -> dict:
        doc = {"kind": self.kind, "P": self.P.tolist(), "objective": self.objective, "checks": dict(self.checks)}
        if self.kind == "wall":
            doc["normals"] = self.normals
        return doc


def family_cover(C, family: Family) -> np.ndarray:
    """Cover matrix G of a family: ``C[:2]`` (2, n) for horizontal normals and cylinders, ``C`` (3, n) for any normal."""
    C = np.asarray(C, dtype=float)
    if family.kind == "wall" and family.normals == "any":
        return C[:3].copy()
    return C[:2].copy()


def certify_families(A, C, geofence: Geofence, options: SynthesisOptions = SynthesisOptions(),
                     rtol: float | None = None) -> tuple[FamilyCertificate, ...]:
    """Synthesise and check one certificate per ``[[family]]`` of the geofence (in its order).

    Raises
    ------
    InfeasibleSynthesis
        A solve failed or a certificate failed its check.
    """
    from sysid.certification.checks import DEFAULT_RTOL, check_certificate

    rtol = DEFAULT_RTOL if rtol is None else rtol
    A = np.asarray(A, dtype=float)
    out = []
    for fam in geofence.families:
        G = family_cover(C, fam)
        P = synthesize(A, G, options)
        checks = check_certificate(A, P, G, f"family {fam.key}", rtol)
        out.append(FamilyCertificate(fam.kind, fam.normals, P.copy(), options.objective, checks))
    return tuple(out)


def read_family_entries(entries, A, C, geofence: Geofence, source, rtol: float | None = None):
    """Family certificates from their JSON entries, re-checked against ``A`` and ``C``.

    Raises
    ------
    sysid.certification.certificates.CertificatesFormatError
        Malformed entries, or entries that do not match the geofence's ``[[family]]`` list.
    InfeasibleSynthesis
        A stored certificate fails its check.
    """
    from sysid.certification.checks import DEFAULT_RTOL, check_certificate
    from sysid.errors import CertificatesFormatError

    rtol = DEFAULT_RTOL if rtol is None else rtol
    if not isinstance(entries, list):
        raise CertificatesFormatError(source, "'families' must be a list")
    declared = [f.key for f in geofence.families]
    if len(entries) != len(declared):
        raise CertificatesFormatError(source, f"{len(entries)} family certificates for {len(declared)} families")
    n = np.asarray(A).shape[0]
    out = []
    for entry, fam in zip(entries, geofence.families):
        if not isinstance(entry, dict) or entry.get("kind") != fam.kind or entry.get("normals") != fam.normals:
            raise CertificatesFormatError(source, f"family certificate {entry!r:.80} does not match family {fam.key}")
        try:
            P = np.array(entry["P"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise CertificatesFormatError(source, f"family {fam.key}: P is missing or not numeric") from None
        if P.shape != (n, n) or not np.all(np.isfinite(P)):
            raise CertificatesFormatError(source, f"family {fam.key}: P must be a finite ({n}, {n}) matrix")
        checks = check_certificate(A, P, family_cover(C, fam), f"family {fam.key}", rtol)
        out.append(FamilyCertificate(fam.kind, fam.normals, P, str(entry.get("objective", "")), checks))
    return tuple(out)


def bundle_sections(certificates, A, C) -> dict:
    """The bundle's ``families`` and ``cells`` sections of a :class:`sysid.certification.certificates.CertificateSet`.

    Empty (no key) when the geofence declares no family and no cell, so a bundle
    without run-time updates is unchanged.  Family certificates are re-checked
    against the bundle's model.
    """
    from sysid.certification.checks import check_certificate

    fence = certificates.geofence
    fams = getattr(certificates, "families", ())
    out = {}
    if fams:
        for f in fams:
            fam = Family(f.kind, f.normals)
            check_certificate(A, f.P, family_cover(C, fam), f"family {fam.key}")
        out["families"] = [f.to_dict() for f in fams]
    if fence.cells:
        if not fams:
            raise InfeasibleSynthesis("cells need family certificates for their walls (none in the certificates)")
        out["cells"] = {"cells": [c.to_dict() for c in fence.cells],
                        "overlaps": [o.to_dict() for o in fence.overlaps]}
    return out


def with_families(bundle, families=("wall/horizontal", "wall/any", "cylinder"), cells=(),
                  objective: str = "lyapunov"):
    """An in-process bundle (:class:`erg.bundle.Bundle`) with family certificates and optional cells.

    For tests, studies and scenarios (as :mod:`sysid.deploy.inprocess`): each family's P is
    synthesised with ``objective`` and checked like the file pipeline's.

    Parameters
    ----------
    bundle : erg.bundle.Bundle
    families : sequence of ``"wall/horizontal"``, ``"wall/any"``, ``"cylinder"``
    cells : sequence of :class:`sysid.certification.geofence.Cell` (their overlaps are computed here)
    objective : str, synthesis objective of the family certificates
    """
    import dataclasses

    from erg.bundle import Cell as ErgCell
    from erg.bundle import Family as ErgFamily
    from erg.bundle import Overlap as ErgOverlap
    from erg.bundle import Wall as ErgWall

    from sysid.certification.checks import check_certificate
    from sysid.certification.geofence import cell_overlaps

    A, C = np.asarray(bundle.A, dtype=float), np.asarray(bundle.C, dtype=float)
    fams = []
    for key in families:
        kind, _, normals = key.partition("/")
        fam = Family(kind, normals or None)
        G = family_cover(C, fam)
        P = synthesize(A, G, SynthesisOptions(objective=objective))
        checks = check_certificate(A, P, G, f"family {key}")
        fams.append(ErgFamily(kind, fam.normals, P, checks))
    cells = tuple(cells)
    erg_cells = tuple(ErgCell(c.name, tuple(ErgWall(w.name, np.asarray(w.c, float), float(w.d)) for w in c.walls))
                      for c in cells)
    overlaps = tuple(ErgOverlap(o.cells, np.asarray(o.portal, float), o.clearance) for o in cell_overlaps(cells))
    return dataclasses.replace(bundle, families=tuple(fams), cells=erg_cells, overlaps=overlaps)
