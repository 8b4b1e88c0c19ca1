"""One machine code for every x86-64-v3 CPU (engine/codegen.py): when numba's target and
OpenBLAS's kernels are pinned, and when they are left alone.

The bytes themselves are checked by ``tests/test_regression_200k.py`` and by CI's
``reports/sample/`` comparison, which failed on an AMD Zen 4 machine before the pin.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sentencing_cli.engine import codegen
from sentencing_cli.engine.codegen import (
    BLAS_CORE,
    BLAS_THREAD_TIMEOUT,
    CPU_NAME,
    V3_FLAGS,
    pin_blas_core,
    pin_numba_target,
    quiet_blas_threads,
    x86_64_v3_flags,
)

# A Zen 4 /proc/cpuinfo's flags (abridged by hand from the machine the last bits moved on)
ZEN4 = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse"
    " sse2 ht syscall nx mmxext fxsr_opt pdpe1gb rdtscp lm rep_good nopl cpuid extd_apicid"
    " tsc_known_freq pni pclmulqdq ssse3 fma cx16 pcid sse4_1 sse4_2 x2apic movbe popcnt aes xsave"
    " avx f16c rdrand hypervisor lahf_lm cmp_legacy cr8_legacy abm sse4a misalignsse"
    " 3dnowprefetch osvw topoext perfctr_core invpcid_single ssbd ibrs ibpb stibp vmmcall"
    " fsgsbase bmi1 avx2 smep bmi2 erms invpcid avx512f avx512dq rdseed adx smap avx512ifma"
    " clflushopt clwb avx512cd sha_ni avx512bw avx512vl xsaveopt xsavec xgetbv1 xsaves"
)
# An Intel Sandy Bridge: AVX but no AVX2, FMA, BMI: x86-64-v2 only
SANDY_BRIDGE = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse"
    " sse2 ss ht syscall nx rdtscp lm constant_tsc rep_good nopl pni pclmulqdq ssse3 cx16 sse4_1"
    " sse4_2 x2apic popcnt aes xsave avx hypervisor lahf_lm xsaveopt"
)


def cpuinfo(tmp_path: Path, flags: str, cpus: int = 2) -> Path:
    path = tmp_path / "cpuinfo"
    block = "processor\t: {i}\nvendor_id\t: X\nflags\t\t: {flags}\n"
    path.write_text("\n".join(block.format(i=i, flags=flags) for i in range(cpus)))
    return path


@pytest.fixture
def linux_x86(monkeypatch: pytest.MonkeyPatch) -> None:
    """As on a Linux x86-64 machine where numba has not been imported yet."""
    monkeypatch.setattr(codegen.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(codegen.sys, "platform", "linux")
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    monkeypatch.delitem(sys.modules, "numpy", raising=False)


def test_the_level_is_x86_64_v3() -> None:
    # the x86-64 psABI's levels, v2 and v3, in /proc/cpuinfo's spelling
    levels = {
        "cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3",
        "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave",
    }  # fmt: skip
    assert levels == V3_FLAGS
    assert x86_64_v3_flags(f"flags : {ZEN4}")
    assert not x86_64_v3_flags(f"flags : {SANDY_BRIDGE}")
    assert not x86_64_v3_flags("")


@pytest.mark.usefixtures("linux_x86")
def test_pinned_on_a_v3_machine(tmp_path: Path) -> None:
    env: dict[str, str] = {"PATH": "/bin"}
    assert pin_numba_target(env, cpuinfo(tmp_path, ZEN4)) == CPU_NAME == "x86-64-v3"
    assert env == {"PATH": "/bin", "NUMBA_CPU_NAME": "x86-64-v3", "NUMBA_CPU_FEATURES": ""}


@pytest.mark.usefixtures("linux_x86")
@pytest.mark.parametrize("user", [{"NUMBA_CPU_NAME": "znver4"}, {"NUMBA_CPU_FEATURES": "+avx2"}])
def test_the_users_own_numba_target_is_kept(tmp_path: Path, user: dict[str, str]) -> None:
    env = dict(user)
    assert pin_numba_target(env, cpuinfo(tmp_path, ZEN4)) is None
    assert env == user


@pytest.mark.usefixtures("linux_x86")
def test_left_alone_where_v3_code_would_not_run(tmp_path: Path) -> None:
    env: dict[str, str] = {}
    assert pin_numba_target(env, cpuinfo(tmp_path, SANDY_BRIDGE)) is None
    # one core without AVX2 is enough to leave it alone (a process may move between cores)
    mixed = tmp_path / "mixed"
    mixed.write_text(f"flags : {ZEN4}\n\nflags : {SANDY_BRIDGE}\n")
    assert pin_numba_target(env, mixed) is None
    assert pin_numba_target(env, tmp_path / "missing") is None
    assert env == {}


def test_left_alone_off_linux_x86_and_after_numba(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = cpuinfo(tmp_path, ZEN4)
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    monkeypatch.setattr(codegen.sys, "platform", "linux")
    monkeypatch.setattr(codegen.platform, "machine", lambda: "aarch64")
    env: dict[str, str] = {}
    assert pin_numba_target(env, path) is None
    monkeypatch.setattr(codegen.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(codegen.sys, "platform", "darwin")
    assert pin_numba_target(env, path) is None
    monkeypatch.setattr(codegen.sys, "platform", "linux")
    monkeypatch.setitem(sys.modules, "numba", object())  # type: ignore[arg-type]
    assert pin_numba_target(env, path) is None
    assert env == {}


def _skip_unless_v3() -> None:
    """Skip a test of this machine's own pins where there are none to check."""
    here = Path("/proc/cpuinfo")
    if not (sys.platform.startswith("linux") and here.exists()):
        pytest.skip("reads /proc/cpuinfo")
    if not x86_64_v3_flags(here.read_text(errors="replace")):
        pytest.skip("this machine cannot run x86-64-v3 code")


def test_a_fresh_interpreter_compiles_for_the_pinned_cpu() -> None:
    _skip_unless_v3()
    code = (
        "import json, os, sentencing_cli\n"
        "from sentencing_cli.engine.kernel import replay_kernel\n"
        "from numba.core import config\n"
        "print(json.dumps([config.CPU_NAME, config.CPU_FEATURES]))\n"
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CPU")}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert json.loads(done.stdout) == ["x86-64-v3", ""]


@pytest.mark.usefixtures("linux_x86")
def test_blas_pinned_on_a_v3_machine(tmp_path: Path) -> None:
    env: dict[str, str] = {"PATH": "/bin"}
    assert pin_blas_core(env, cpuinfo(tmp_path, ZEN4)) == BLAS_CORE == "Haswell"
    assert env == {"PATH": "/bin", "OPENBLAS_CORETYPE": "Haswell"}


@pytest.mark.usefixtures("linux_x86")
def test_blas_left_alone_for_the_user_and_where_haswell_would_not_run(tmp_path: Path) -> None:
    env = {"OPENBLAS_CORETYPE": "SkylakeX"}
    assert pin_blas_core(env, cpuinfo(tmp_path, ZEN4)) is None
    assert env == {"OPENBLAS_CORETYPE": "SkylakeX"}
    env = {}
    assert pin_blas_core(env, cpuinfo(tmp_path, SANDY_BRIDGE)) is None
    assert pin_blas_core(env, tmp_path / "missing") is None
    assert env == {}


def test_blas_left_alone_off_linux_x86_and_after_numpy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = cpuinfo(tmp_path, ZEN4)
    monkeypatch.setattr(codegen.sys, "platform", "linux")
    monkeypatch.setattr(codegen.platform, "machine", lambda: "aarch64")
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    env: dict[str, str] = {}
    assert pin_blas_core(env, path) is None
    monkeypatch.setattr(codegen.platform, "machine", lambda: "x86_64")
    monkeypatch.setitem(sys.modules, "numpy", object())  # type: ignore[arg-type]
    assert pin_blas_core(env, path) is None  # numpy's OpenBLAS already chose
    assert env == {}


def test_a_fresh_interpreters_openblas_runs_the_pinned_kernels() -> None:
    _skip_unless_v3()
    # numpy's and scipy's OpenBLAS both (scipy's is the one numba's np.dot calls), each as
    # OpenBLAS itself reports it (openblas_get_corename, through threadpoolctl)
    code = (
        "import json, os, sentencing_cli, numpy, scipy.linalg\n"
        "from threadpoolctl import threadpool_info\n"
        "libs = [i for i in threadpool_info() if i['internal_api'] == 'openblas']\n"
        "arch = sorted({i['prefix']: i['architecture'].lower() for i in libs}.items())\n"
        "print(json.dumps([os.environ.get('OPENBLAS_CORETYPE'), arch]))\n"
    )

    def run(**extra: str) -> list:
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        done = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            check=True,
            env={**env, **extra},
        )
        return json.loads(done.stdout)

    setting, arch = run()
    if not arch:
        pytest.skip("numpy is not built on OpenBLAS here")
    assert setting == "Haswell"
    assert {a for _, a in arch} == {"haswell"}
    # OpenBLAS does follow the variable here (a user's own choice is kept, and obeyed)
    setting, arch = run(OPENBLAS_CORETYPE="Sandybridge")
    assert setting == "Sandybridge"
    assert {a for _, a in arch} == {"sandybridge"}


def test_blas_threads_quieted_unless_the_user_chose_or_numpy_is_loaded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    env: dict[str, str] = {"PATH": "/bin"}
    assert quiet_blas_threads(env) == BLAS_THREAD_TIMEOUT == "4"
    assert env == {"PATH": "/bin", "OPENBLAS_THREAD_TIMEOUT": "4"}
    env = {"OPENBLAS_THREAD_TIMEOUT": "28"}
    assert quiet_blas_threads(env) is None
    assert env == {"OPENBLAS_THREAD_TIMEOUT": "28"}
    monkeypatch.setitem(sys.modules, "numpy", object())  # type: ignore[arg-type]
    env = {}
    assert quiet_blas_threads(env) is None  # its OpenBLAS read the setting when it loaded
    assert env == {}


def test_a_fresh_interpreter_quiets_blas_threads_before_numpy_loads() -> None:
    code = (
        "import json, os, sys, sentencing_cli\n"
        "print(json.dumps([os.environ.get('OPENBLAS_THREAD_TIMEOUT'), 'numpy' in sys.modules]))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert json.loads(done.stdout) == ["4", False]
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env={**env, "OPENBLAS_THREAD_TIMEOUT": "12"})  # fmt: skip
    assert json.loads(done.stdout) == ["12", False]
