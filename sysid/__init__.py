"""Offline side: flight logs -> identified model -> certificates -> controller bundle.

The front door (loaded on first use, so ``sysid --help`` stays fast)::

    sysid.ingest, sysid.identify, sysid.validate, sysid.certify, sysid.bundle, sysid.design   (sysid.api)
    sysid.N4SID, sysid.load_model, sysid.load_dataset, sysid.load_geofence
"""

__version__ = "0.1.0"

_EXPORTS = {
    "ingest": "sysid.api",
    "identify": "sysid.api",
    "validate": "sysid.api",
    "certify": "sysid.api",
    "bundle": "sysid.api",
    "design": "sysid.api",
    "N4SID": "sysid.identification.n4sid",
    "load_model": "sysid.identification.model",
    "load_geofence": "sysid.certification.geofence",
    "load_dataset": "sysid.data.dataset",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sysid' has no attribute {name!r}")
    import importlib

    if name == "load_dataset":
        value = importlib.import_module(module).Dataset.load
    else:
        value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
