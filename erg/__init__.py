"""Flight-side Explicit Reference Governor runtime (depends on numpy only).

    bundle = erg.load_bundle("bundle.json")
    gov = erg.Governor(bundle)
    kf = erg.VelocityKF.from_bundle(bundle)
    v = gov.step(x, p_des, dt)
"""

from . import estimator, frames
from .bundle import Bundle, BundleError, load_bundle
from .estimator import VelocityKF
from .governor import Governor

__all__ = ["Bundle", "BundleError", "Governor", "VelocityKF", "estimator", "frames", "load_bundle"]
