"""The synthesize stage: a model and a geofence in, ``certificates.json`` out.

:class:`SynthesizeOptions` is the one definition of the stage's options (the
``sysid synthesize`` flags, the keys of a pipeline's ``[[geofence]]`` entry, the
keywords of :func:`sysid.certify`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sysid.certification.lyapunov import OBJECTIVES
from sysid.options import Options, number, option, optional


@dataclass(frozen=True)
class SynthesizeOptions(Options):
    """Options of the Lyapunov synthesis."""

    stage = "synthesize"
    objective: str = option("trace", "SDP objective", choices=OBJECTIVES)
    eps: float | None = option(None, "lower eigenvalue bound P >= eps I (automatic: 1e-6; logdet 1e-3)",
                               convert=optional(number(0.0, strict_min=True)), metavar="E")

    def synthesis_options(self):
        from sysid.certification.lyapunov import SynthesisOptions

        return SynthesisOptions(objective=self.objective, eps=self.eps)


def certify_model(model, fence, options: SynthesizeOptions | None = None, *, model_source="model"):
    """Certificates and family certificates of a loaded model for a loaded geofence (in memory)."""
    from sysid.certification.certificates import certify
    from sysid.certification.families import certify_families
    from sysid.errors import ModelFormatError

    options = (options or SynthesizeOptions()).validated()
    if model.continuous is None:
        raise ModelFormatError(model_source, "needs the continuous matrices (certificates are continuous-time)")
    if model.continuous.C.shape[0] != 3:
        raise ModelFormatError(model_source, f"expected 3 position outputs, got {model.continuous.C.shape[0]}")
    A, C = model.continuous.A, model.continuous.C
    so = options.synthesis_options()
    return certify(A, C, fence, so), certify_families(A, C, fence, so)


def run(model, geofence, out, options: SynthesizeOptions | None = None):
    """Certify ``model`` (model.json or its directory) for ``geofence`` (TOML) and write
    ``out/certificates.json``; returns ``(certificates, families)``.

    An infeasible synthesis or a failed check raises :class:`~sysid.errors.InfeasibleSynthesis`.
    """
    from sysid.certification.certificates import write_certificates
    from sysid.certification.geofence import load_geofence
    from sysid.identification.model import load_model
    from sysid.outputs import check_out, written

    options = (options or SynthesizeOptions()).validated()
    check_out(out, stage="synthesize", inputs=[str(model), str(geofence)])
    loaded = load_model(model)
    fence = load_geofence(geofence)
    certs, families = certify_model(loaded, fence, options, model_source=str(model))
    A, C = loaded.continuous.A, loaded.continuous.C
    write_certificates(Path(out) / "certificates.json", A, C, fence, options.synthesis_options(), certs, families)
    written(Path(out) / "certificates.json")  # sysid's own: the next run may replace it, a hand edit not
    return certs, families


def summary_lines(certs, families, out) -> list[str]:
    lines = []
    for cert in certs:
        ch = cert.checks
        lines.append(f"{cert.name:>12s} {cert.kind:8s} max eig(A'P+PA) {ch['lyapunov_max_eig']: .3e}  "
                     f"min eig(P-GG') {ch['cover_min_eig']: .3e}  min eig(P) {ch['P_min_eig']:.3e}  pass")
    for fam in families:
        ch = fam.checks
        lines.append(f"{'family':>12s} {fam.key:8s} max eig(A'P+PA) {ch['lyapunov_max_eig']: .3e}  "
                     f"min eig(P-GG') {ch['cover_min_eig']: .3e}  min eig(P) {ch['P_min_eig']:.3e}  pass")
    lines.append(f"wrote {Path(out) / 'certificates.json'}")
    return lines
