"""The flight-stack glue of docs/flying.md compiles: the Crazyflie app (flight/crazyflie/app_erg)
and the PX4 module (flight/px4/erg_governor) against header stubs of the firmware APIs they use
(flight/*/stubs: the exact signatures, each naming the firmware version and file it mirrors; the
Crazyflie firmware is GPL-3.0 and is not vendored), with an exported bundle, and the stack each
gives the governor covers the compiler's bound of its calls.

Compiled: syntax and types (the Crazyflie app with the firmware's arm-none-eabi-gcc flags for the
STM32F405, -Werror; the PX4 module with g++ -fsyntax-only).  Not linked into a firmware image and
never flown.  Needs arm-none-eabi-gcc and g++: skipped without them unless CI is set."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from helpers import erg_c, erg_m4
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D
from sysid.certification.families import with_families
from sysid.deploy.inprocess import PAPER_WALL, certified_bundle

ROOT = Path(__file__).resolve().parents[2]
CF = ROOT / "flight" / "crazyflie"
PX4 = ROOT / "flight" / "px4"
CROSS = shutil.which("arm-none-eabi-gcc")
GXX = shutil.which("g++")
if (CROSS is None or GXX is None) and not os.environ.get("CI"):
    pytest.skip("arm-none-eabi-gcc or g++ not installed (apt-get install gcc-arm-none-eabi g++; required under CI)",
                allow_module_level=True)

CF_FLAGS = ("-std=gnu11", "-Os", "-Wall", "-Wextra", "-Werror", *erg_m4.M4F, "-fno-math-errno")
"""The Crazyflie firmware's C flags for the STM32F405 (its Makefile's ARCH_CFLAGS, -Os -Werror)."""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    b = with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=(PAPER_WALL,)),
                      families=("wall/horizontal", "cylinder"))
    return erg_m4.export(b, tmp_path_factory.mktemp("export"))


def _kbuild_flags() -> list[str]:
    text = (CF / "app_erg" / "src" / "Kbuild").read_text()
    return [f for line in re.findall(r"^ccflags-y \+= (.*)$", text, re.M) for f in line.split()]


def test_the_crazyflie_app_compiles_for_the_stm32f405_and_its_stack_holds_the_governor(exported):
    assert CROSS, "arm-none-eabi-gcc is required under CI"
    flags = _kbuild_flags()
    assert "-DERG_REAL=float" in flags
    usage = {}
    for src in (CF / "app_erg" / "src" / "erg_app.c", exported / "erg.c"):  # -Werror: both must compile clean
        obj = erg_c.compile_c([src], [*CF_FLAGS, *flags, f"-I{CF / 'stubs'}", f"-I{exported}", "-fstack-usage"],
                              output="object", cc=CROSS)
        usage[src.stem] = obj.with_suffix(".su")
    app_frame = int(re.search(r":appMain\t(\d+)\tstatic", usage["erg_app"].read_text()).group(1))
    words = int(re.search(r"^CONFIG_APP_STACKSIZE=(\d+)$", (CF / "app_erg" / "app-config").read_text(), re.M).group(1))
    real = next(f.split("=")[1] for f in flags if f.startswith("-DERG_REAL="))
    calls = erg_m4.static_stack(exported, real, opt="-Os", std="-std=gnu11",
                                flags=[f for f in flags if not f.startswith("-DERG_REAL=")])
    need = app_frame + max(calls[e]["bytes"] for e in ("erg_step", "erg_init_full", "erg_update_geofence"))
    assert need + 512 <= 4 * words, (need, words)  # 512 B: the libraries' leaf frames and an interrupt's


def test_the_px4_module_compiles_and_its_task_stack_holds_the_governor(exported):
    assert GXX, "g++ is required under CI"
    hpp = (PX4 / "erg_governor" / "ErgGovernor.hpp").read_text()
    cmake = (PX4 / "erg_governor" / "CMakeLists.txt").read_text()
    assert "-DERG_REAL=float" in cmake and "erg.c" in cmake
    subprocess.run([GXX, "-std=gnu++17", "-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-DERG_REAL=float",
                    '-DMODULE_NAME="erg_governor"', f"-I{PX4 / 'stubs'}", f"-I{exported}",
                    str(PX4 / "erg_governor" / "ErgGovernor.cpp")], check=True, capture_output=True, text=True,
                   timeout=600)
    stack = math.prod(int(a) for a in re.findall(r"\d+", re.search(r"STACK_SIZE = ([0-9 *]+);", hpp).group(1)))
    calls = erg_m4.static_stack(exported, "float")
    assert max(calls[e]["bytes"] for e in ("erg_step", "erg_init_full")) + 2048 <= stack


@pytest.mark.parametrize("stubs,mirrors", [(CF / "stubs", "bitcraze/crazyflie-firmware 2026.08-2-g2a18fc29"),
                                           (PX4 / "stubs", "PX4/PX4-Autopilot")])
def test_every_stub_says_it_is_one_and_what_it_mirrors(stubs, mirrors):
    files = sorted(p for p in stubs.rglob("*") if p.is_file())
    assert files
    for p in files:
        text = p.read_text()
        head = re.sub(r"\s+\*?\s*", " ", text[:text.index("*/")])  # the leading comment, one line
        assert head.startswith("/* STUB for compiling flight/") and mirrors in head, p
        assert "not the firmware's file" in head or "not PX4's file" in head, p
