"""The Crazyflie-class lab-path study runs end to end at a small size (apart vs joined on 10 s of
each shipped flight) and reports consistent figures."""

from __future__ import annotations

import json

from benchmarks import cf_lab_path


def test_cf_lab_path_quick(tmp_path):
    out = tmp_path / "cf.json"
    assert cf_lab_path.main(["--quick", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    av = report["apart_vs_joined"]
    assert av["apart"]["segments"] == 2 and av["joined"]["segments"] == 1
    for name in ("apart", "joined"):
        fit = av[name]["fit"]
        assert set(fit) == {"x", "y", "z"} and all(-1000 < v <= 100 for v in fit.values())
        assert av[name]["identity"] == av["apart"]["identity"]  # the same unseen flight
    assert "lab_path" not in report
