"""Deployment: the hashed controller bundle, in-process bundles, and the C99 export."""
