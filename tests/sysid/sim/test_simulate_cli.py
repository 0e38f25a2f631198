"""`sysid simulate`: every format, reproducible bit for bit, seeds matter, no clobbering.

The flights are 2 s of the hover scenario (``--duration``): every property here holds from the first
frame, and a 30 s hover costs 15 times the CPU for nothing more (issue 27 item 5)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from sysid.cli import main
from sysid.data.logs import registry

SUFFIX = {"mcap": ".mcap", "mcap-json": ".mcap", "bag1": ".bag", "bag2": "", "motive-csv": ".csv", "csv": ".csv",
          "ulog": ".ulg", "tum": ".txt", "qualisys-tsv": ".tsv", "vicon-csv": ".csv", "dataflash": ".bin",
          "cf-usd": "", "c3d": ".c3d"}
HOVER = ["--scenario", "hover", "--duration", "2"]
"""A short hover flight: what every command here flies."""


def digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    if path.with_name(path.stem + ".reference.csv").exists():
        files.append(path.with_name(path.stem + ".reference.csv"))
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def hover():
    """The hover flight simulated once per seed, by the function ``sysid simulate`` calls: {seed: Flight}."""
    from sysid.sim.scenarios import simulate_scenario

    return {seed: simulate_scenario("hover", seed=seed, duration=2.0) for seed in (5, 6)}


@pytest.mark.parametrize("fmt", sorted(registry.FORMATS))
def test_same_seed_same_bytes_other_seed_differs(tmp_path, fmt, hover, capsys):
    # "a" is simulated afresh by the command; "b" and "c" are the module's own simulations of seeds 5 and 6,
    # written by the same writer: the command's bytes equal another simulation's of its seed, and not the other's
    from sysid.data import writers

    out = {}
    for tag, seed in (("a", 5), ("b", 5), ("c", 6)):
        path = tmp_path / tag / f"flight{SUFFIX[fmt]}"
        path.parent.mkdir()
        if fmt == "bag2":
            path = tmp_path / tag / "flight"
        if tag == "a":
            assert main(["simulate", "--out", str(path), "--format", fmt, "--seed", str(seed), *HOVER]) == 0
        else:
            writers.write(fmt, hover[seed], path)
        out[tag] = (path, digest(path))
    assert out["a"][1] == out["b"][1]
    assert out["a"][1] != out["c"][1]
    raw = registry.module(fmt).read(out["a"][0])
    assert raw.pose.position.shape[1] == 3 and np.isfinite(raw.pose.position).all()


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    path = tmp_path / "mine.csv"
    path.write_text("precious")
    assert main(["simulate", "--out", str(path), *HOVER]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "--force" in err[0]
    assert path.read_text() == "precious"


def test_truth_file_holds_the_noise_free_state(tmp_path):
    log, truth = tmp_path / "f.csv", tmp_path / "truth.npz"
    assert main(["simulate", "--out", str(log), *HOVER, "--truth", str(truth)]) == 0
    with np.load(truth) as t:
        measured = registry.module("csv").read(log).pose.position
        err = measured - t["position"][: measured.shape[0]]
        assert 0.5e-3 < np.nanstd(err) < 2e-3  # 1 mm mocap noise by default


def test_duration_sets_the_flight_length_on_the_command_line_and_in_python(tmp_path, capsys):
    import sysid

    log = tmp_path / "short.csv"
    assert main(["simulate", "--out", str(log), "--scenario", "paper-steps", "--duration", "1.5"]) == 0
    assert "181 frames, 1.5 s" in capsys.readouterr().out  # 120 Hz mocap
    assert registry.module("csv").read(log).pose.position.shape == (181, 3)
    flight = sysid.simulate(tmp_path / "py.csv", scenario="paper-steps", duration=1.5)
    assert flight.n_samples == 181 and flight.meta["duration"] == 1.5
    assert (tmp_path / "py.csv").read_bytes() == log.read_bytes()  # the same flight, by either door
    for bad in ("0", "-1", "inf"):
        _refused(["--out", tmp_path / "bad.csv", "--duration", bad], capsys, tmp_path, "--duration")


def _refused(argv, capsys, root, *fragments):
    """``simulate argv`` exits 2 with one line holding every fragment, and no file under ``root`` changed."""
    def tree():
        return {str(p.relative_to(root)): os.readlink(p) if p.is_symlink() else p.read_bytes()
                for p in sorted(root.rglob("*")) if p.is_file() or p.is_symlink()}

    before = tree()
    assert main(["simulate", *HOVER, *map(str, argv)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(f in err[0] for f in fragments), err
    assert tree() == before


def test_an_existing_truth_file_is_not_overwritten(tmp_path, capsys):
    # issue 26: --truth overwrote an existing user file without --force
    mine = tmp_path / "mine.mcap"
    mine.write_bytes(b"a user's log")
    _refused(["--out", tmp_path / "new.csv", "--truth", mine], capsys, tmp_path, str(mine), "--force")
    assert not (tmp_path / "new.csv").exists()


def test_truth_equal_to_the_log_is_refused(tmp_path, capsys):
    # issue 26: `--truth same.mcap --out same.mcap` wrote an .npz and said "wrote same.mcap"
    same = tmp_path / "same.mcap"
    _refused(["--out", same, "--truth", same], capsys, tmp_path, str(same), "--truth is a path of the log")
    take = tmp_path / "take.csv"  # a Motive export is two files: the reference beside it is the log's too
    _refused(["--out", take, "--format", "motive-csv", "--truth", tmp_path / "take.reference.csv", "--force"],
             capsys, tmp_path, "--truth is a path of the log")
    bag = tmp_path / "bag"
    _refused(["--out", bag, "--format", "bag2", "--truth", bag / "truth.npz"], capsys, tmp_path, "--truth")
    assert list(tmp_path.iterdir()) == []


def test_a_motive_reference_beside_the_output_is_not_overwritten(tmp_path, capsys):
    side = tmp_path / "take.reference.csv"
    side.write_text("the user's reference\n")
    _refused(["--out", tmp_path / "take.csv", "--format", "motive-csv"], capsys, tmp_path, str(side), "--force")


def test_force_replaces_only_a_bag_sysid_wrote(tmp_path, capsys):
    # issue 26: `--format bag2 --out data --force` replaced a directory of user logs
    data = tmp_path / "data"
    data.mkdir()
    for i in range(3):
        (data / f"flight-{i}.mcap").write_bytes(b"user log %d" % i)
    _refused(["--out", data, "--format", "bag2", "--force"], capsys, tmp_path, str(data),
             "not a bag that sysid simulate wrote")
    bag = tmp_path / "bag"
    assert main(["simulate", "--out", str(bag), "--format", "bag2", *HOVER]) == 0
    assert main(["simulate", "--out", str(bag), "--format", "bag2", *HOVER, "--seed", "1",
                 "--force"]) == 0  # its own earlier output: recomputed
    capsys.readouterr()
    (bag / "notes.txt").write_text("mine")
    _refused(["--out", bag, "--format", "bag2", "--force"], capsys, tmp_path, "notes.txt, which sysid did not write")


def test_a_symbolic_link_is_never_written_through(tmp_path, capsys):
    mine = tmp_path / "mine.csv"
    mine.write_text("a user's file\n")
    for flag in ("--out", "--truth"):
        link = tmp_path / f"link{flag}.csv"
        link.symlink_to(mine)
        other = ["--truth", tmp_path / "t.npz"] if flag == "--out" else ["--out", tmp_path / "f.csv"]
        _refused([flag, link, *other, "--force"], capsys, tmp_path, str(link), "symbolic link")
        assert link.is_symlink()


# issue 26: `--force` means "recompute", never "overwrite what is not mine": a single-file output
# is overwritten only while the record beside it lists it as sysid's, byte for byte
USERS = {"mcap": "flight.mcap", "bag1": "flight.bag", "csv": "flight.csv", "ulog": "flight.ulg",
         "mcap-json": "flight.mcap", "motive-csv": "take.csv"}


@pytest.mark.parametrize("fmt", sorted(USERS))
def test_force_never_overwrites_a_log_sysid_did_not_write(tmp_path, fmt, capsys):
    log = tmp_path / USERS[fmt]
    log.write_bytes(b"a user's log, recorded on the day")
    _refused(["--out", log, "--format", fmt, "--force"], capsys, tmp_path, str(log), "not written by sysid",
             "--force recomputes only sysid's own output")


def test_force_recomputes_sysids_own_log_but_not_an_edit_or_a_copy_of_it(tmp_path, capsys):
    from sysid.ownership import RECORD

    log = tmp_path / "f.mcap"
    assert main(["simulate", "--out", str(log), *HOVER, "--seed", "1"]) == 0
    assert main(["simulate", "--out", str(log), *HOVER, "--seed", "2", "--force"]) == 0
    assert (tmp_path / RECORD).is_file()
    first = log.read_bytes()
    edited = bytearray(first)
    edited[-1] ^= 1  # one bit: same size, other content
    log.write_bytes(bytes(edited))
    _refused(["--out", log, "--force"], capsys, tmp_path, str(log), "edited since")
    elsewhere = tmp_path / "copy"
    elsewhere.mkdir()
    (elsewhere / "f.mcap").write_bytes(first)  # the same bytes, with no record of sysid writing them there
    _refused(["--out", elsewhere / "f.mcap", "--force"], capsys, tmp_path, "not written by sysid")


def test_force_never_overwrites_a_truth_file_or_a_side_reference_sysid_did_not_write(tmp_path, capsys):
    truth = tmp_path / "truth.npz"
    assert main(["simulate", "--out", str(tmp_path / "a.csv"), *HOVER, "--truth", str(truth)]) == 0
    assert main(["simulate", "--out", str(tmp_path / "a.csv"), *HOVER, "--truth", str(truth),
                 "--force"]) == 0  # both sysid's own
    capsys.readouterr()
    mine = tmp_path / "mine.npz"
    np.savez(mine, x=np.zeros(3))
    _refused(["--out", tmp_path / "a.csv", "--truth", mine, "--force"], capsys, tmp_path, str(mine),
             "not written by sysid")
    side = tmp_path / "take.reference.csv"
    assert main(["simulate", "--out", str(tmp_path / "take.csv"), "--format", "motive-csv",
                 *HOVER]) == 0
    capsys.readouterr()
    side.write_text(side.read_text() + "# checked by hand\n")
    _refused(["--out", tmp_path / "take.csv", "--format", "motive-csv", "--force"], capsys, tmp_path, str(side),
             "edited since")


def test_force_replaces_no_other_output_of_sysid_as_a_bag(tmp_path, capsys):
    run = tmp_path / "run"  # a directory sysid wrote, but not a bag: another stage's output is not recomputed here
    run.mkdir()
    assert main(["simulate", "--out", str(run / "f.csv"), *HOVER]) == 0
    capsys.readouterr()
    _refused(["--out", run, "--format", "bag2", "--force"], capsys, tmp_path, str(run), "metadata.yaml")
