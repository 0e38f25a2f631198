"""Flight-side Explicit Reference Governor runtime (depends on numpy only)."""

from .bundle import Bundle, BundleError, load_bundle
from .governor import Governor
