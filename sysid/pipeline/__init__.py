"""Make-style pipelines: declarative TOML files, stages re-run only when stale.

Dependency tracking is delegated to doit (content hashes of file dependencies,
``config_changed`` for parameters and the package version); this package only
declares the stages.  See :mod:`sysid.pipeline.spec` for the file format.
"""
