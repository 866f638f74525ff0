"""Build the loops every eigensolve runs ahead of time (``make install`` runs ``python -m owks_cli.core.aot``).

:mod:`owks_cli.core.compiled` explains why: a one-mesh command then starts its solve without numba. The build uses
numba's ``pycc`` (and the machine's C compiler); the extension lands in this package's folder, built for this CPU, and
replaces an earlier one in one rename. Where it cannot be built, every loop runs on numba's JIT as before.
"""

from __future__ import annotations

import importlib
import os
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

from owks_cli.core.compiled import AOT_MODULE, Kernel

#: The modules whose :class:`~owks_cli.core.compiled.Kernel` loops are built.
MODULES = ("owks_cli.core.spectral.triangular", "owks_cli.core.spectral.eigen_fast")


def kernels() -> list[Kernel]:
    """Every :class:`~owks_cli.core.compiled.Kernel` of :data:`MODULES`."""
    found = []
    for name in MODULES:
        found += [v for v in vars(importlib.import_module(name)).values() if isinstance(v, Kernel)]
    return found


def build(folder: Path = Path(__file__).resolve().parent) -> Path:
    """Compile every kernel's signatures into the extension in ``folder``; returns its path."""
    from numba.core.errors import NumbaPendingDeprecationWarning
    from numba.pycc import CC

    name = AOT_MODULE.rsplit(".", 1)[1]
    target = folder / f"{name}{sysconfig.get_config_var('EXT_SUFFIX')}"
    with tempfile.TemporaryDirectory(dir=folder, prefix=".aot-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.target_cpu = "host"
        cc.verbose = False
        for k in kernels():
            for i in range(len(k.signatures)):
                cc.export(k.export_name(i), k.numba_signature(i))(k.py_func)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
            cc.compile()
        os.replace(Path(tmp) / target.name, target)
    return target


def main() -> int:
    try:
        path = build()
    except Exception as exc:  # noqa: BLE001 - a compiler's or pycc's failure of any kind: the JIT serves instead
        first = str(exc).splitlines()[0][:200] if str(exc) else ""
        print(f"owks: no ahead-of-time loops ({type(exc).__name__}: {first}); numba compiles them on first use",
              file=sys.stderr)
        return 1
    print(f"owks: ahead-of-time loops built: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
