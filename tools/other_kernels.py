"""Run ``python -m supercav reproduce`` with the kernels' floating-point code forced to another
kernel family than the one the runner pins (CI's second check, docs/reproducibility.md)::

    python tools/other_kernels.py --kernels sandybridge -- --check [--only NN] [--out OUT]

The batch runner starts every notebook kernel with OpenBLAS pinned to its Haswell kernels and
numpy's AVX-512 paths disabled (``supercav.runner.reproduce.cpu_pinning_environment``), and drops
the caller's ``OPENBLAS_CORETYPE`` and ``NPY_DISABLE_CPU_FEATURES``; so these variables cannot be
given to it from the shell. This tool replaces that pinning by a kernel family of
:data:`KERNEL_FAMILIES` for one run, checks in a child interpreter that OpenBLAS (numpy's and
scipy's copies) and numpy's dispatch really run the forced kernels on this CPU, prints them, and
hands the remaining arguments to ``reproduce``. Its exit code is ``reproduce``'s (``--check``: 0
identical, 1 differ), or 2 when the family cannot run here (one line naming it).

A result that passes ``reproduce --check`` both under the pinned kernels and under
``sandybridge`` (AVX without FMA in OpenBLAS, numpy's SSE4.2 baseline) does not depend on which
of these vector kernels computed it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Mapping, Sequence

ROOT = Path(__file__).resolve().parents[1]

#: numpy's x86-64 dispatch targets (numpy >= 2.4 groups them as X86_V3 = AVX2 + FMA3, X86_V4 =
#: AVX-512 SKX, ...; older releases name single features). Disabling all of them leaves numpy's
#: baseline (SSE4.2); names this numpy does not dispatch are left out (numpy warns on them).
_NUMPY_DISPATCH_TARGETS = ("X86_V3", "X86_V4", "AVX512_ICL", "AVX512_SPR",  # numpy >= 2.4
                           "AVX", "F16C", "FMA3", "AVX2", "AVX512F", "AVX512CD", "AVX512_KNL",
                           "AVX512_KNM", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL")

#: Kernel families: OpenBLAS core type, whether numpy runs its baseline only, the CPU flags needed.
KERNEL_FAMILIES: dict[str, dict] = {
    "sandybridge": {"openblas": "Sandybridge", "numpy_baseline": True, "needs": ("avx",)},
    "sandybridge-blas": {"openblas": "Sandybridge", "numpy_baseline": False, "needs": ("avx",)},
    "haswell-numpy-baseline": {"openblas": "Haswell", "numpy_baseline": True, "needs": ("avx2", "fma")},
    "haswell": {"openblas": "Haswell", "numpy_baseline": False, "needs": ("avx2", "fma")},
}

#: Printed by the child: the OpenBLAS core each library loaded and numpy's enabled dispatch targets.
_PROBE = r"""
import ctypes, glob, json, os
import numpy, scipy, scipy.linalg
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
cores = {}
for pkg in (numpy, scipy):
    for path in sorted(glob.glob(os.path.join(os.path.dirname(pkg.__file__), os.pardir,
                                              pkg.__name__ + ".libs", "*openblas*"))):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                     "openblas_get_corename64_", "openblas_get_corename"):
            if hasattr(lib, name):
                getattr(lib, name).restype = ctypes.c_char_p
                cores[pkg.__name__] = getattr(lib, name)().decode()
                break
print(json.dumps({"openblas": cores, "dispatch": list(__cpu_dispatch__),
                  "numpy_enabled": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]}))
"""


class KernelsUnavailable(Exception):
    """The kernel family cannot run on this machine (its message is the one-line reason)."""


def numpy_dispatch_targets(python: str = sys.executable) -> list[str]:
    """numpy's dispatch targets as the interpreter ``python`` reports them."""
    out = subprocess.run([python, "-c", "from numpy._core._multiarray_umath import "
                          "__cpu_dispatch__ as d; print(' '.join(d))"],
                         capture_output=True, text=True, check=True)
    return out.stdout.split()


def forced_environment(family: str, dispatch: Sequence[str]) -> dict[str, str]:
    """Variables that force the kernel family ``family`` (a key of :data:`KERNEL_FAMILIES`);
    ``dispatch``: numpy's dispatch targets (only those are named, so numpy does not warn)."""
    spec = KERNEL_FAMILIES[family]
    env = {"OPENBLAS_CORETYPE": spec["openblas"]}
    if spec["numpy_baseline"]:
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(f for f in _NUMPY_DISPATCH_TARGETS if f in dispatch)
    return env


def probe(env: Mapping[str, str], python: str = sys.executable) -> dict:
    """The kernels a child interpreter with the extra variables ``env`` runs (see ``_PROBE``)."""
    import os
    child = {k: v for k, v in os.environ.items()
             if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")}
    out = subprocess.run([python, "-c", _PROBE], env={**child, **env}, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def check_forced(family: str, seen: Mapping) -> None:
    """Raise :class:`KernelsUnavailable` unless ``seen`` (from :func:`probe`) runs ``family``."""
    spec = KERNEL_FAMILIES[family]
    wrong = {lib: core for lib, core in seen["openblas"].items() if core != spec["openblas"]}
    if not seen["openblas"] or wrong:
        raise KernelsUnavailable(f"--kernels {family}: OpenBLAS runs {wrong or 'no known core'}, "
                                 f"expected {spec['openblas']}")
    if spec["numpy_baseline"] and seen["numpy_enabled"]:
        raise KernelsUnavailable(f"--kernels {family}: numpy still dispatches "
                                 f"{' '.join(seen['numpy_enabled'])}, expected its baseline only")


def _cpu_flags() -> set[str]:
    try:
        lines = Path("/proc/cpuinfo").read_text(encoding="ascii", errors="replace").splitlines()
    except OSError:
        return set()
    return next((set(ln.partition(":")[2].split()) for ln in lines if ln.startswith("flags")), set())


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python tools/other_kernels.py",
        description="reproduce (its options after --) with the kernels forced to another family")
    parser.add_argument("--kernels", required=True, choices=sorted(KERNEL_FAMILIES))
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="-- then reproduce's options")
    args = parser.parse_args(argv)
    rest = args.rest[1:] if args.rest[:1] == ["--"] else args.rest
    needs = set(KERNEL_FAMILIES[args.kernels]["needs"])
    flags = _cpu_flags()
    if flags and not needs <= flags:
        print(f"error: --kernels {args.kernels} needs the CPU flags {' '.join(sorted(needs))}; "
              f"this CPU lacks {' '.join(sorted(needs - flags))}", file=sys.stderr)
        return 2
    env = forced_environment(args.kernels, numpy_dispatch_targets())
    try:
        seen = probe(env)
        check_forced(args.kernels, seen)
    except KernelsUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"kernels forced to {args.kernels}: " + " ".join(f"{k}={v}" for k, v in env.items())
          + f"; OpenBLAS core {', '.join(f'{lib} {c}' for lib, c in seen['openblas'].items())}; "
          f"numpy dispatch {' '.join(seen['numpy_enabled']) or 'baseline only'}", flush=True)

    rp = force_kernels(env)
    return rp.main(rest, prog="python tools/other_kernels.py -- ")


def force_kernels(env: Mapping[str, str]):
    """The runner's module (:mod:`supercav.runner.reproduce` of this checkout) with the kernels'
    CPU pinning replaced by ``env`` (the one place it sets them; it drops the caller's)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from supercav.runner import reproduce as rp
    rp.cpu_pinning_environment = lambda *a, **k: dict(env)
    return rp


if __name__ == "__main__":
    sys.exit(main())
