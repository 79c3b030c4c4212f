"""tools/other_kernels.py: CI's second ``reproduce --check`` under another kernel family."""

import importlib.util
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("other_kernels", ROOT / "tools" / "other_kernels.py")
ok = importlib.util.module_from_spec(spec)
spec.loader.exec_module(ok)

X86 = platform.machine().lower() in ("x86_64", "amd64")


def test_forced_environment_names_only_numpys_dispatch_targets():
    env = ok.forced_environment("sandybridge", ["X86_V3", "X86_V4", "AVX512_ICL", "AVX512_SPR"])
    assert env == {"OPENBLAS_CORETYPE": "Sandybridge",
                   "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}
    # an older numpy names single features: only those it dispatches are named (no warning)
    env = ok.forced_environment("sandybridge", ["SSE41", "AVX", "F16C", "FMA3", "AVX2", "AVX512F", "AVX512_SKX"])
    assert env["NPY_DISABLE_CPU_FEATURES"].split() == ["AVX", "F16C", "FMA3", "AVX2", "AVX512F", "AVX512_SKX"]
    assert "NPY_DISABLE_CPU_FEATURES" not in ok.forced_environment("sandybridge-blas", ["X86_V3"])


def test_check_forced_refuses_kernels_that_did_not_take():
    ok.check_forced("sandybridge", {"openblas": {"numpy": "Sandybridge", "scipy": "Sandybridge"}, "numpy_enabled": []})
    with pytest.raises(ok.KernelsUnavailable, match="OpenBLAS runs .*Haswell"):
        ok.check_forced("sandybridge", {"openblas": {"numpy": "Haswell"}, "numpy_enabled": []})
    with pytest.raises(ok.KernelsUnavailable, match="still dispatches X86_V3"):
        ok.check_forced("sandybridge", {"openblas": {"numpy": "Sandybridge"}, "numpy_enabled": ["X86_V3"]})
    with pytest.raises(ok.KernelsUnavailable, match="no known core"):
        ok.check_forced("sandybridge", {"openblas": {}, "numpy_enabled": []})


@pytest.mark.skipif(not X86, reason="OpenBLAS core types and numpy's x86 targets")
def test_probe_sees_the_forced_kernels_in_a_child():
    dispatch = ok.numpy_dispatch_targets()
    seen = ok.probe(ok.forced_environment("sandybridge", dispatch))
    ok.check_forced("sandybridge", seen)  # numpy's and scipy's OpenBLAS both on Sandybridge
    assert set(seen["openblas"]) == {"numpy", "scipy"}


def test_the_runner_starts_kernels_with_the_forced_variables(monkeypatch):
    from supercav.runner import reproduce as rp
    monkeypatch.setattr(rp, "cpu_pinning_environment", rp.cpu_pinning_environment)  # restored after
    forced = {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": "X86_V3"}
    assert ok.force_kernels(forced) is rp
    env = rp.kernel_environment(ROOT, {"OPENBLAS_CORETYPE": "Prescott", "PATH": os.environ.get("PATH", "")})
    assert env["OPENBLAS_CORETYPE"] == "Sandybridge" and env["NPY_DISABLE_CPU_FEATURES"] == "X86_V3"
    assert env["OPENBLAS_NUM_THREADS"] == "1"  # the rest of the kernels' environment is the runner's


def test_an_unknown_family_is_refused():
    run = subprocess.run([sys.executable, str(ROOT / "tools" / "other_kernels.py"), "--kernels", "pentium"],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "invalid choice" in run.stderr


@pytest.mark.skipif(not X86, reason="numpy's x86 targets")
def test_the_runners_pinning_disables_every_avx512_target_of_this_numpy():
    from supercav.runner import reproduce as rp
    pinned = set(rp.cpu_pinning_environment("x86_64", {"avx", "avx2", "fma"})["NPY_DISABLE_CPU_FEATURES"].split())
    avx512 = {t for t in ok.numpy_dispatch_targets() if t.startswith("AVX512") or t == "X86_V4"}
    assert avx512 and avx512 <= pinned
