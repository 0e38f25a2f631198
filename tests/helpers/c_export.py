"""Building an exported C directory (``sysid export-c``) as its documented build line does, through the
on-disk compile cache of :mod:`helpers.erg_c`."""

from __future__ import annotations

import shutil
from pathlib import Path

from helpers.erg_c import compile_c


def build_export(out: Path, main_c: Path, flags, cc) -> Path:
    """``cc FLAGS OUT/*.c main.c -IOUT -lm`` as the compiler driver runs it: each translation unit
    compiled with ``FLAGS -IOUT`` (``-c``), then linked with ``-lm``.

    Through the on-disk compile cache (``helpers.erg_c.compile_c``: keyed by the compiler, the flags
    and the bytes of every source and of the headers beside it and in each ``-I`` directory).  The
    runtime's sources include only ``erg.h``: they are compiled from a copy beside it alone, so their
    object is reused across runs while ``bundle.h`` (whose id hashes the run's paths) is new each run;
    ``main.c`` is compiled with ``bundle.h``.
    """
    runtime = main_c.parent / f"runtime-{cc.rsplit('/', 1)[-1]}"
    runtime.mkdir(exist_ok=True)
    for f in [*out.glob("*.c"), out / "erg.h"]:
        shutil.copyfile(f, runtime / f.name)
    objects = [compile_c([runtime / c.name], [*flags, f"-I{runtime}"], output="object", cc=cc)
               for c in sorted(out.glob("*.c"))]
    objects.append(compile_c([main_c], [*flags, f"-I{out}"], output="object", cc=cc))
    return compile_c(objects, (), output="program", cc=cc)
