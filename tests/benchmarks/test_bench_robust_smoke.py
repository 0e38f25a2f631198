"""The robust study (benchmarks/robust_study.py, issue 24 item 4) runs end to end at a small size and
its report is consistent: counts add up per bin and bundle, depths match violations, and the robust
bundle keeps the original geofence on every model of the set it was certified for."""

from __future__ import annotations

import json

from benchmarks import robust_study


def test_robust_study_smoke(tmp_path):
    out = tmp_path / "robust.json"
    assert robust_study.main(["--trials", "2", "--flights", "3", "--steps", "6", "--hold", "6", "--trial-hold", "3",
                              "--no-other", "--arrival-hold", "2", "--quiet", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    ident = doc["identification"]
    assert doc["hold_s"] == 6 and doc["trial_hold_s"] == 3 and ident["steps_per_flight"] == 6 and ident["flights"] == 3
    assert ident["set"]["n_models"] == 3 and len(ident["w_m"]) == 3 and all(w >= 0 for w in ident["w_m"])
    assert "for every model in this set" in ident["claim"]
    assert ident["tightening_m"]["net"] > 0 and ident["tightening_m"]["pipe"] > 0
    trials = doc["per_trial"]
    assert len(trials) == doc["trials"] == 2
    assert trials[0]["perturbation"]["size"] == 0.0 and 0.0 < trials[1]["perturbation"]["size"] <= 0.25
    s = doc["summary"]
    assert sum(s[b]["trials"] for b in doc["bins"]) == s["all"]["trials"] == 2
    for b in doc["bins"] + ["all"]:
        for label in ("nominal", "robust"):
            r = s[b][label]
            assert 0 <= r["violations"] <= s[b]["trials"] and r["arrived"] <= s[b]["trials"]
            assert (r["worst_depth_m"] > 0) == (r["violations"] > 0)
    for label in ("nominal", "robust"):
        assert s["all"][label]["violations"] == sum(s[b][label]["violations"] for b in doc["bins"])
        for t in trials:
            f = t[label]
            assert f["violation"] == (f["min_distance_m"] < 0) == (f["violation_frames"] > 0)
            assert f["depth_m"] == max(0.0, -f["min_distance_m"]) and 0 <= f["held_frames"] <= f["frames"]
            assert f["frames"] == 2 * 3 * 120 + 1  # two requests held --trial-hold s each, at 120 Hz
            assert set(f["closest_m"]) == {"net", "pipe"}
    sets = doc["set_flights"]
    assert len(sets["members"]) == ident["set"]["n_models"] and sets["other"] is None
    assert sets["robust_violations_on_set"] == 0 and sets["robust_min_distance_on_set_m"] > 0
    assert all(not m["robust"]["violation"] for m in sets["members"])
    a = doc["arrival"]
    assert a["hold_s"] == 2 and set(a) >= {"nominal", "robust", "arrival_cost_s"}
    assert a["robust"]["min_distance_m"] > 0 and a["nominal"]["min_distance_m"] > 0
    assert (a["arrival_cost_s"] is None) == (a["nominal"]["arrival_s"] is None or a["robust"]["arrival_s"] is None)


def test_too_few_steps_or_no_hold_are_refused_in_one_line(tmp_path, capsys):
    for argv in (["--steps", "2"], ["--hold", "0"], ["--trial-hold", "0"]):
        assert robust_study.main([*argv, "--out", str(tmp_path / "x.json")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "at least 3 steps" in err[0], err
    assert not (tmp_path / "x.json").exists()
