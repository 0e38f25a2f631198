"""Flight-side Explicit Reference Governor runtime (depends on numpy only).

    bundle = erg.load_bundle("bundle.json")
    gov = erg.Governor(bundle)
    v = gov.step(x, p_des, dt)
"""

from .bundle import Bundle, BundleError, load_bundle
from .governor import Governor

__all__ = ["Bundle", "BundleError", "Governor", "load_bundle"]
