"""The shipped sample logs are exactly what the documented command writes."""

from __future__ import annotations

import hashlib
from pathlib import Path

from sysid.sim.sample_data import SAMPLES, write_samples

DATA = Path(__file__).resolve().parents[2] / "data"


def test_shipped_samples_are_reproducible_bit_for_bit(tmp_path):
    written = write_samples(tmp_path)
    assert len(written) == len(SAMPLES)
    for path in sorted(tmp_path.iterdir()):
        shipped = DATA / path.name
        assert shipped.is_file(), f"{shipped} missing: run `make data`"
        # compare digests: a byte-string diff of a megabyte log takes pytest minutes to render
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert hashlib.sha256(shipped.read_bytes()).hexdigest() == digest, (
            f"{shipped} differs from what `make data` writes")
