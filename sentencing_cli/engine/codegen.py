"""The machine code the engine runs: one x86-64 level for numba and for BLAS, on every machine.

numba compiles each kernel for the CPU it runs on: LLVM's model of the host (``znver4``,
``icelake-server``, ...) and every feature the host has. The kernels' loops over the features
(``phi' theta``, ``|phi|^2``) are compiled with ``reassoc`` (``docs/performance.md``), so LLVM
may split each sum into as many partial sums as its vectors hold, and the vector width it picks
depends on the CPU model: 256 bits for Intel's AVX-512 server models, Zen 3 and plain
``x86-64-v3``; 512 bits for AMD Zen 4 (``znver4``). A different split rounds differently: on a
Zen 4 machine the bundled sample's predictions of both algorithms moved by one or two units in
the last place from the 30th case on, and the committed ``reports/sample/`` and the 200,000-case
regression baselines no longer reproduced. A researcher replaying the same table on two machines
should get the same bytes.

So, before numba is first imported, :func:`pin_numba_target` asks numba for LLVM's
``x86-64-v3`` CPU (AVX2, FMA, BMI2: Intel Haswell, AMD Zen 1 and every later x86-64 CPU) with no
extra features, through numba's own settings ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES``.
It does nothing when:

* the user set either variable (their choice is kept);
* numba is already imported (its settings are read at import; the host's code is used);
* the machine is not x86-64, or not Linux (its features are read from ``/proc/cpuinfo``), or
  lacks one of the level's features (``x86-64-v3`` code would not run there).

In those cases the engine compiles for the host as numba does by default, and results may differ
from this platform's in the last bits. The price, measured on the Zen 4 machine: the compiled
replay of 400,000 cases with 37 features takes 33.9 ms of CPU instead of 32.3 ms (medians of 7,
three alternating runs each: 4-5% slower kernels, under 1% of a replay from a file;
``benchmarks/RESULTS.md``).

The same holds for BLAS. The hindsight fit's ``phi'(y - o)`` and its least-squares solve, and
some of the report's statistics, run in numpy's OpenBLAS, which picks its kernels for the CPU
when it loads: AVX-512 kernels (``SkylakeX``, ``Cooperlake``) on Intel's server models and on
Zen 4, 256-bit ones (``Haswell``, ``Zen``) on Zen 1-3 and AVX2 machines. They round
differently: on an AVX2 AMD EPYC the bundled sample's ``pred_hindsight_ols`` differed from the
AVX-512 machines' in 4,910 of 5,000 cases (by up to ``2e-12``), and two digits of
``reports/sample/metrics.json`` with it. So :func:`pin_blas_core` sets ``OPENBLAS_CORETYPE`` to
``Haswell`` under the same conditions, with numpy in place of numba. A numpy built on another
BLAS (MKL, Accelerate) ignores it.

OpenBLAS's worker threads spin for about ``2**28`` cycles (a tenth of a second) after every call
before they sleep, which costs a core's time, not bits: the report's bias pass makes two small
matrix products per batch of 65,536 cases, and at ten million cases the second thread's spin
cost 5-8 CPU seconds beside the league's second read and the figure workers, which it slowed.
So :func:`quiet_blas_threads` sets ``OPENBLAS_THREAD_TIMEOUT`` to its least, ``4`` (``2**4``
cycles: a worker sleeps as soon as it is idle, and is woken for the next call), unless the
user set it or numpy is already imported. The number of threads, and so every product's bits,
stay as they were (a product's rounding depends on how many threads share it, not on whether
they slept).

Only the standard library is imported here: :mod:`sentencing_cli`'s ``__init__`` calls
:func:`pin_numba_target`, :func:`pin_blas_core` and :func:`quiet_blas_threads`, and
``sentencing --help`` must stay light.

>>> x86_64_v3_flags("flags : fpu sse4_2 avx avx2 bmi1 bmi2 f16c fma abm movbe xsave")
False
>>> sorted(V3_FLAGS - set("avx avx2 bmi1 bmi2 f16c fma abm movbe xsave".split()))
['cx16', 'lahf_lm', 'popcnt', 'sse4_1', 'sse4_2', 'ssse3']
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import MutableMapping
from pathlib import Path

__all__ = [
    "BLAS_CORE",
    "BLAS_THREAD_TIMEOUT",
    "CPU_NAME",
    "V3_FLAGS",
    "machine_code",
    "machine_code_note",
    "pin_blas_core",
    "pin_numba_target",
    "quiet_blas_threads",
    "x86_64_v3_flags",
]

#: LLVM's name of the x86-64 microarchitecture level the engine is compiled for.
CPU_NAME = "x86-64-v3"

#: OpenBLAS's name of the kernels it runs on every such CPU (AVX2 and FMA, 256 bits).
BLAS_CORE = "Haswell"

#: ``OPENBLAS_THREAD_TIMEOUT`` of :func:`quiet_blas_threads`: idle workers spin ``2**4`` cycles.
BLAS_THREAD_TIMEOUT = "4"

#: ``/proc/cpuinfo`` flags of the x86-64-v2 and -v3 levels (``abm``: LZCNT, ``lahf_lm``: LAHF in
#: 64-bit mode); a CPU with all of them runs ``x86-64-v3`` code.
V3_FLAGS = frozenset(
    {"cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3"}  # x86-64-v2
    | {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"}  # v3
)


def x86_64_v3_flags(cpuinfo: str) -> bool:
    """Whether every CPU listed in ``cpuinfo`` (the text of ``/proc/cpuinfo``) has
    :data:`V3_FLAGS` (False if it lists none).

    >>> line = "flags\\t: " + " ".join(sorted(V3_FLAGS)) + " avx512f"
    >>> x86_64_v3_flags(line + "\\n\\n" + line), x86_64_v3_flags(line.replace(" fma", ""))
    (True, False)
    >>> x86_64_v3_flags("processor : 0\\n")
    False
    """
    found = False
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "flags":
            if not V3_FLAGS.issubset(value.split()):
                return False
            found = True
    return found


def _runs_v3(cpuinfo: Path) -> bool:
    # Linux x86-64, and every CPU in cpuinfo has every x86-64-v3 feature
    if platform.machine().lower() not in ("x86_64", "amd64") or not sys.platform.startswith(
        "linux"
    ):
        return False
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return x86_64_v3_flags(text)


def pin_numba_target(
    environ: MutableMapping[str, str] | None = None, cpuinfo: Path = Path("/proc/cpuinfo")
) -> str | None:
    """Set ``NUMBA_CPU_NAME`` to :data:`CPU_NAME` and ``NUMBA_CPU_FEATURES`` to empty in
    ``environ`` (``os.environ``: numba reads both when it is imported, and the figure and sweep
    workers inherit them) where that is safe and nobody chose otherwise; return the CPU name
    set, or None (see the module's docstring for when).

    >>> env = {"NUMBA_CPU_NAME": "generic"}
    >>> pin_numba_target(env), env
    (None, {'NUMBA_CPU_NAME': 'generic'})
    """
    env = os.environ if environ is None else environ
    if "NUMBA_CPU_NAME" in env or "NUMBA_CPU_FEATURES" in env:
        return None
    if "numba" in sys.modules:  # too late: numba read its settings when it was imported
        return None
    if not _runs_v3(cpuinfo):
        return None
    env["NUMBA_CPU_NAME"] = CPU_NAME
    env["NUMBA_CPU_FEATURES"] = ""  # LLVM's features of that CPU, not the host's
    return CPU_NAME


def pin_blas_core(
    environ: MutableMapping[str, str] | None = None, cpuinfo: Path = Path("/proc/cpuinfo")
) -> str | None:
    """Set ``OPENBLAS_CORETYPE`` to :data:`BLAS_CORE` in ``environ`` (``os.environ``: OpenBLAS
    reads it when numpy or scipy loads it, and the figure and sweep workers inherit it) where
    that is safe and nobody chose otherwise; return the core set, or None.

    The same conditions as :func:`pin_numba_target`, with numpy in place of numba: nothing is
    set if the user set ``OPENBLAS_CORETYPE``, if numpy is already imported (its OpenBLAS has
    picked its kernels), or if the machine cannot run ``x86-64-v3`` code (Haswell's kernels
    need AVX2 and FMA).

    >>> env = {"OPENBLAS_CORETYPE": "SkylakeX"}
    >>> pin_blas_core(env), env
    (None, {'OPENBLAS_CORETYPE': 'SkylakeX'})
    """
    env = os.environ if environ is None else environ
    if "OPENBLAS_CORETYPE" in env:
        return None
    if "numpy" in sys.modules:  # too late: numpy's OpenBLAS chose its kernels when it loaded
        return None
    if not _runs_v3(cpuinfo):
        return None
    env["OPENBLAS_CORETYPE"] = BLAS_CORE
    return BLAS_CORE


def quiet_blas_threads(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Set ``OPENBLAS_THREAD_TIMEOUT`` to :data:`BLAS_THREAD_TIMEOUT` in ``environ``
    (``os.environ``: OpenBLAS reads it when numpy or scipy loads it; the figure and sweep workers
    inherit it), so that OpenBLAS's idle worker threads sleep instead of spinning (see the module
    docstring); return the value set, or None: nothing is set if the user set it or numpy is
    already imported (its OpenBLAS has started its threads). On every platform: a numpy built on
    another BLAS ignores it.

    >>> env = {"OPENBLAS_THREAD_TIMEOUT": "20"}
    >>> quiet_blas_threads(env), env
    (None, {'OPENBLAS_THREAD_TIMEOUT': '20'})
    """
    env = os.environ if environ is None else environ
    if "OPENBLAS_THREAD_TIMEOUT" in env or "numpy" in sys.modules:
        return None
    env["OPENBLAS_THREAD_TIMEOUT"] = BLAS_THREAD_TIMEOUT
    return BLAS_THREAD_TIMEOUT


def machine_code() -> dict[str, str]:
    """The machine code this process's engine runs, as numba and numpy's OpenBLAS report it:
    ``numba``, the CPU numba compiles for (``x86-64-v3`` when pinned, else the host's model, e.g.
    ``host znver4``), and ``blas``, the kernels numpy's OpenBLAS runs (``haswell``, ``skylakex``,
    ...; ``-`` for another BLAS). Imports numba, numpy and threadpoolctl: for a sweep's workers
    (``pipeline/executors.py``), whose results are the same bits as this process's only when
    these are the same.
    """
    import numpy  # noqa: F401  (its OpenBLAS is loaded with it)
    from numba.core import config

    cpu = config.CPU_NAME or ""
    features = config.CPU_FEATURES
    if not cpu:
        import llvmlite.binding as llvm

        cpu = f"host {llvm.get_host_cpu_name()}"
    elif features:
        cpu = f"{cpu} {features}"
    from threadpoolctl import threadpool_info

    found = [i for i in threadpool_info() if i.get("internal_api") == "openblas"]
    # numpy's own (a wheel's numpy.libs/...openblas...), else the one it links to
    mine = [i for i in found if "numpy" in str(i.get("filepath", ""))] or found
    blas = str(mine[0].get("architecture", "-")).lower() if mine else "-"
    return {"numba": cpu, "blas": blas}


def machine_code_note(here: dict[str, str], workers: dict[str, dict[str, str]]) -> str | None:
    """A note for the workers (address -> :func:`machine_code`) that run other machine code than
    ``here`` (this process): their cells may differ from a local sweep in the last bits. None
    when every worker runs this process's.

    >>> here = {"numba": "x86-64-v3", "blas": "haswell"}
    >>> machine_code_note(here, {"tcp://a": here, "tcp://b": here}) is None
    True
    >>> print(machine_code_note(here, {"tcp://a": here, "tcp://b": {**here, "blas": "skylakex"}}))
    1 of 2 Dask workers run other machine code than this process (tcp://b: numba x86-64-v3, \
OpenBLAS skylakex; here: numba x86-64-v3, OpenBLAS haswell): their cells may differ from a local \
sweep in the last digits; start the workers with NUMBA_CPU_NAME=x86-64-v3 NUMBA_CPU_FEATURES= \
OPENBLAS_CORETYPE=Haswell (docs/sweep.md)
    """
    other = {a: m for a, m in sorted(workers.items()) if m != here}
    if not other:
        return None

    def say(m: dict[str, str]) -> str:
        return f"numba {m.get('numba', '?')}, OpenBLAS {m.get('blas', '?')}"

    first, code = next(iter(other.items()))
    more = f" and {len(other) - 1} more" if len(other) > 1 else ""
    return (
        f"{len(other)} of {len(workers)} Dask workers run other machine code than this process"
        f" ({first}: {say(code)}{more}; here: {say(here)}): their cells may differ from a local"
        f" sweep in the last digits; start the workers with NUMBA_CPU_NAME={CPU_NAME}"
        f" NUMBA_CPU_FEATURES= OPENBLAS_CORETYPE={BLAS_CORE} (docs/sweep.md)"
    )
