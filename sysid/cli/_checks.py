"""Input checks the commands make before a stage opens anything (:mod:`sysid.inputs`)."""

from __future__ import annotations

from sysid.errors import DatasetError, InputError
from sysid.inputs import check_input


def check_datasets(paths) -> None:
    """Refuse a dataset whose files are a FIFO, a device or a bad link, before anything reads them."""
    from sysid.identification.identify import dataset_paths

    for p in paths:
        check_input(p, DatasetError)
    for d in dataset_paths(paths):
        for name in ("dataset.json", "samples.parquet"):
            check_input(d / name, DatasetError)


def check_files(*paths, error: type[InputError] = InputError) -> None:
    """Refuse any of ``paths`` (None: not given) that is a FIFO, a device or a bad link."""
    for p in paths:
        if p is not None:
            check_input(p, error)
