"""The C runtime cross-compiles for the Cortex-M4F (STM32F405 of the Crazyflie, PX4 flight
controllers) in both precisions, with no writable data (.data and .bss empty), and the
single-precision step uses the FPU only: no double-precision arithmetic in erg_step.

The compiler is Debian's gcc-arm-none-eabi (.ci/run installs it).  Without it the test skips,
except under CI (CI=true), where it is required."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from helpers import erg_c

M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
CROSS = shutil.which("arm-none-eabi-gcc")
if CROSS is None and not os.environ.get("CI"):
    pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi; required under CI)",
                allow_module_level=True)


def tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} missing: install gcc-arm-none-eabi (binutils-arm-none-eabi)"
    return path


def sizes(obj) -> dict:
    out = subprocess.run([tool("arm-none-eabi-size"), str(obj)], check=True, capture_output=True,
                         text=True).stdout.splitlines()
    text, data, bss = (int(a) for a in out[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


@pytest.mark.parametrize("real", ["double", "float"])
def test_cross_compiles_for_cortex_m4f_without_writable_data(real):
    assert CROSS, "arm-none-eabi-gcc is required under CI"
    # compiled once per distinct erg.c / erg.h and compiler (erg_c.compile_c's cache; a compile that
    # fails, warnings included, caches nothing)
    obj = erg_c.compile_c([erg_c.RUNTIME / "erg.c"], [*erg_c.STRICT, "-Wdouble-promotion", "-O2", *M4F,
                                                     f"-DERG_REAL={real}"], output="object", cc=CROSS)
    s = sizes(obj)
    assert 2000 < s["text"] < 64 * 1024 and s["data"] == 0 and s["bss"] == 0, s
    if real == "float":
        dis = subprocess.run([tool("arm-none-eabi-objdump"), "-d", str(obj)], check=True, capture_output=True,
                             text=True).stdout
        body = dis.split("<erg_step>:", 1)[1].split("\n\n", 1)[0]
        soft_double = set(re.findall(r"__aeabi_d(add|sub|mul|div)", body))
        assert not soft_double, f"erg_step does double arithmetic in software: {soft_double}"
        assert "vmul.f32" in body and "vsqrt.f32" in body
