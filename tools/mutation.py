#!/usr/bin/env python3
"""Mutation testing of the engine, the metrics and the theory code with mutmut (not part of CI).

A mutant is a copy of one module with one small change (``<`` for ``<=``, ``-`` for ``+``, a
constant off by one, a line removed); a good test suite fails on it ("kills" it). For every module
listed in :data:`MODULES` this script

1. copies the tracked files of the checkout into ``WORKDIR/<module>/`` (the checkout itself is
   never modified: mutmut edits files in place),
2. runs ``mutmut run`` there on that one module with the tests that exercise it (a scoped
   selection, so that one mutant costs seconds, not the whole suite),
3. writes ``WORKDIR/<module>/survivors.txt`` (the diff of every surviving mutant) and prints a
   table of killed / survived / timed-out mutants per module; ``WORKDIR/summary.json`` keeps it.
   A mutant whose tests fail slowly ("suspicious") counts as killed; one whose tests run past
   10 times the unmutated run is a timeout (usually an endless loop), reported on its own.

The tests run with ``NUMBA_DISABLE_JIT=1``: mutmut 2 rewrites the source file of a numba-compiled
function like any other, and without the JIT every mutant takes effect at once (a compiled caller
in another module would otherwise keep a stale copy of an inlined callee, and a fresh compile per
mutant costs a minute). The few tests that depend on compiled-code behaviour (float overflow to
``inf`` instead of ``OverflowError``, the on-disk cache) are deselected in :data:`NO_JIT_DESELECT`.

Usage (mutmut is in the optional extra ``[mutation]``)::

    pip install -e '.[test,mutation]'
    python tools/mutation.py                      # every module (about an hour on 2 cores)
    python tools/mutation.py engine/stepsize.py   # one module
    python tools/mutation.py --list               # the modules and their test selections
    python tools/mutation.py --again engine/losses.py   # after new tests: retest the survivors

Why mutmut 2 and not mutmut 3: mutmut 3 leaves every decorated function unmutated (its
trampolines cannot wrap a decorator), and the engine's formulas are all ``@numba.njit``
functions. Results, and every surviving mutant explained, are in ``docs/development.md``.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: module (relative to ``sentencing_cli/``) -> the tests that exercise it (the module's own
#: doctests are always added).
MODULES: dict[str, list[str]] = {
    "engine/registry.py": ["tests/test_stepsize.py", "tests/test_models.py"],
    "engine/models.py": ["tests/test_models.py"],
    "engine/losses.py": ["tests/test_losses.py"],
    "engine/stepsize.py": ["tests/test_stepsize.py"],
    "engine/config.py": ["tests/test_config.py"],
    "engine/state.py": ["tests/test_state.py"],
    "engine/reference.py": ["tests/test_kernel.py"],
    "engine/algorithms.py": ["tests/test_algorithms.py"],
    "engine/references.py": [
        "tests/test_algorithms.py",
        "tests/test_normal_equations_exact.py",
        "tests/test_group_codes.py",
    ],
    "engine/estimator.py": ["tests/test_estimator.py"],
    "report/metrics.py": ["tests/test_metrics.py"],
    "simulate/diagnostics.py": ["tests/test_diagnostics.py"],
    "simulate/examples.py": ["tests/test_diagnostics.py", "tests/test_examples.py"],
}

#: Run only when named on the command line: the compiled loop and its entry point are exercised
#: by the whole of tests/test_kernel.py, about 20 s per mutant without the JIT (hours per module on
#: a shared 2-core machine).
OPTIONAL: dict[str, list[str]] = {
    # test_algorithms.py: the AdaGrad and RLS steps (_adagrad_step, _rls_step) live here too
    "engine/kernel.py": [
        "tests/test_kernel.py",
        "tests/test_stepsize.py",
        "tests/test_algorithms.py",
    ],
    # test_algorithms.py: replay()'s references path (_replay_reference) and the learners'
    # states; without it 100 of 187 mutants survived (docs/development.md); test_online_inputs.py:
    # the checks and messages before the kernel, its dispatch, the state after a divergence
    "engine/online.py": [
        "tests/test_kernel.py",
        "tests/test_stepsize.py",
        "tests/test_algorithms.py",
        "tests/test_online_inputs.py",
    ],
}

#: Tests that hold for compiled code only; deselected when the JIT is disabled.
NO_JIT_DESELECT: tuple[str, ...] = (
    # math.exp overflows to OverflowError in plain Python, to inf in compiled code
    "tests/test_losses.py::test_cross_entropy_is_stable_and_its_update_is_the_gradient",
    "tests/test_models.py::test_logistic_and_tanh_are_finite_at_extremes",
    "tests/test_kernel.py::test_proposed_gain_times_gradient_is_below_mu_and_r_never_decreases",
    # the compiled kernel's on-disk cache does not exist without the JIT
    "tests/test_kernel.py::test_compilation_is_cached_on_disk",
)

#: Modules mutated only inside some functions: the theory code of ``examples.py`` is its regret
#: and the run that computes it; its stream generators are checked by ``tests/test_examples.py``
#: against their formulas, not by mutation (a mutant there costs a minute of simulations).
SCOPES: dict[str, tuple[str, ...]] = {
    "simulate/examples.py": ("regret_terms", "run_algorithm", "run_example", "_checkpoints"),
}

#: mutmut's hook, written into each copy: skip the mutants of ``@numba...`` decorator lines
#: (without the JIT a decorator is not applied at all, so its mutants cannot be killed; with the
#: JIT a removed or broken decorator fails to compile and every kernel test fails) and those
#: outside the module's :data:`SCOPES`. ``LINES`` is filled in per module.
MUTMUT_CONFIG = """\
LINES = {lines!r}


def pre_mutation(context):
    if context.current_source_line.lstrip().startswith("@numba."):
        context.skip = True
    if LINES is not None and context.mutation_id.line_number not in LINES:
        context.skip = True
"""


def scoped_lines(module: str, source: str) -> set[int] | None:
    """The 0-based line numbers (mutmut's convention) of the module's :data:`SCOPES` functions,
    or ``None`` when the whole module is mutated."""
    names = SCOPES.get(module)
    if names is None:
        return None
    lines: set[int] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef) and node.name in names:
            lines.update(range(node.lineno - 1, node.end_lineno or node.lineno))
    return lines


#: A pytest plugin, written into each copy: any failure (a collection error exits with 2) is
#: reported as exit status 1, the only status mutmut 2 counts as a kill.
EXIT_PLUGIN = """\
def pytest_sessionfinish(session, exitstatus):
    if exitstatus not in (0, 1):
        session.exitstatus = 1
"""

STATUSES = ("ok_killed", "bad_survived", "bad_timeout", "ok_suspicious", "untested", "skipped")


def tracked_files() -> list[str]:
    """The files of the checkout as git sees them (tracked plus new, not ignored)."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return [line for line in out.splitlines() if (ROOT / line).is_file()]


def copy_checkout(dest: Path, keep_cache: bool = False) -> None:
    """A fresh copy of the checkout's files in ``dest`` (removed first).

    With ``keep_cache``, mutmut's results from an earlier run in ``dest`` are kept: killed mutants
    stay killed, the others are tested again against the current tests.
    """
    cache = dest / ".mutmut-cache"
    saved = cache.read_bytes() if keep_cache and cache.exists() else None
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    if saved is not None:
        cache.write_bytes(saved)
    for rel in tracked_files():
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)


def runner_command(module: str) -> str:
    """The pytest command mutmut runs for each mutant of ``module``.

    mutmut 2 counts a mutant as killed only if the runner exits with status 1, and pytest exits
    with 2 when collection fails (a mutant that breaks an import): the plugin
    :data:`EXIT_PLUGIN`, written into each copy, turns every failure into status 1.
    """
    source = f"sentencing_cli/{module}"
    tests = [*{**MODULES, **OPTIONAL}[module], source]
    deselect = [f"--deselect={t}" for t in NO_JIT_DESELECT if t.split("::")[0] in tests]
    # -n 0: each mutant's tests in one process (the suite's `-n auto` would start a worker per
    # core for every mutant)
    parts = [sys.executable, "-m", "pytest", "-x", "-q", "-n", "0", "-p", "no:cacheprovider"]
    return " ".join([*parts, "-p", "mutmut_exit_status", *tests, *deselect])


def counts(cache: Path) -> tuple[dict[str, int], list[int]]:
    """Mutants per status and the ids of the survivors, from mutmut's cache."""
    con = sqlite3.connect(cache)
    try:
        rows = con.execute("SELECT id, status FROM Mutant").fetchall()
    finally:
        con.close()
    per = {s: 0 for s in STATUSES}
    for _, status in rows:
        per[status] = per.get(status, 0) + 1
    survivors = sorted(i for i, s in rows if s == "bad_survived")
    return per, survivors


def _env(dest: Path) -> dict[str, str]:
    env = {
        **os.environ,
        "NUMBA_DISABLE_JIT": "1",
        "PYTHONPATH": str(dest),  # the copy, not an editable install of the checkout
        "HYPOTHESIS_PROFILE": "ci",
    }
    env.pop("NUMBA_CACHE_DIR", None)
    return env


def run_module(
    module: str,
    workdir: Path,
    again: bool = False,
    run: bool = True,
    lines: range | None = None,
) -> dict[str, object]:
    """Run mutmut on one module in its own copy (``run=False``: only read earlier results).

    ``lines`` (1-based file lines) restricts the run to part of the module, e.g. to share one
    module between two processes, each with its own ``--workdir``.
    """
    dest = workdir / module.replace("/", "_").removesuffix(".py")
    env = _env(dest)
    elapsed = 0.0
    if run:
        elapsed = _run_mutmut(module, dest, env, again, lines)
    return _collect(module, dest, env, elapsed)


def _run_mutmut(
    module: str, dest: Path, env: dict[str, str], again: bool, part: range | None = None
) -> float:
    copy_checkout(dest, keep_cache=again)
    source = (dest / "sentencing_cli" / module).read_text(encoding="utf-8")
    lines = scoped_lines(module, source)
    if part is not None:
        wanted = {n - 1 for n in part}  # mutmut counts lines from 0
        lines = wanted if lines is None else lines & wanted
    hook = MUTMUT_CONFIG.format(lines=lines)
    (dest / "mutmut_config.py").write_text(hook, encoding="utf-8")
    (dest / "mutmut_exit_status.py").write_text(EXIT_PLUGIN, encoding="utf-8")
    cmd = [
        sys.executable,
        "-m",
        "mutmut",
        "run",
        "--paths-to-mutate",
        f"sentencing_cli/{module}",
        "--tests-dir",
        "tests",
        "--runner",
        runner_command(module),
        "--simple-output",
        "--no-progress",
        # generous: the machine is shared, and a slow run must not count as a kill
        "--test-time-multiplier",
        "3",
        "--test-time-base",
        "10",
    ]
    start = time.monotonic()
    with open(dest / "mutmut.log", "w", encoding="utf-8") as log:
        subprocess.run(cmd, cwd=dest, env=env, stdout=log, stderr=subprocess.STDOUT, check=False)
    return time.monotonic() - start


def confirm_survivors(module: str, dest: Path, env: dict[str, str]) -> int:
    """Test every reported survivor again, alone: ``mutmut apply``, the same pytest command,
    restore. A survivor whose tests fail this time is recorded as killed; returns how many.

    mutmut 2's batch run reported some mutants as survivors that fail their tests when applied
    on their own (seen on a loaded machine, cause not found); this pass makes the count honest.
    """
    cache = dest / ".mutmut-cache"
    _, survivors = counts(cache)
    (dest / "mutmut_exit_status.py").write_text(EXIT_PLUGIN, encoding="utf-8")  # the runner's
    source = dest / "sentencing_cli" / module
    backup = source.with_name(source.name + ".bak")
    if backup.exists():  # a run stopped while a mutant was applied: put the original back
        backup.replace(source)
    original = source.read_bytes()
    reclassified = []
    try:
        for mid in survivors:
            subprocess.run(
                [sys.executable, "-m", "mutmut", "apply", str(mid)],
                cwd=dest, env=env, capture_output=True, check=True,
            )  # fmt: skip
            result = subprocess.run(
                runner_command(module), shell=True, cwd=dest, env=env,
                capture_output=True, check=False,
            )  # fmt: skip
            source.write_bytes(original)
            if result.returncode != 0:
                reclassified.append(mid)
    finally:
        source.write_bytes(original)
    if reclassified:
        con = sqlite3.connect(cache)
        try:
            con.executemany(
                "UPDATE Mutant SET status = 'ok_killed' WHERE id = ?", [(m,) for m in reclassified]
            )
            con.commit()
        finally:
            con.close()
    return len(reclassified)


def _collect(module: str, dest: Path, env: dict[str, str], elapsed: float) -> dict[str, object]:
    confirmed_kills = confirm_survivors(module, dest, env)
    per, survivors = counts(dest / ".mutmut-cache")
    with open(dest / "survivors.txt", "w", encoding="utf-8") as out:
        for mid in survivors:
            diff = subprocess.run(
                [sys.executable, "-m", "mutmut", "show", str(mid)],
                cwd=dest,
                env=env,
                capture_output=True,
                text=True,
                check=False,
            ).stdout
            out.write(f"# mutant {mid}\n{diff}\n")
    total = sum(per.values()) - per["skipped"]  # decorators and out-of-scope lines: not counted
    # "suspicious": the tests failed, but slowly (the machine is shared): a kill
    killed = per["ok_killed"] + per["ok_suspicious"]
    return {
        "module": module,
        "mutants": total,
        "killed": killed,
        "survived": per["bad_survived"],
        "timeout": per["bad_timeout"],
        "untested": per["untested"],
        "skipped": per["skipped"],
        "killed_on_confirmation": confirmed_kills,
        "kill_rate": killed / total if total else float("nan"),
        "seconds": round(elapsed) if elapsed else None,
        "survivors_file": str(dest / "survivors.txt"),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("modules", nargs="*", help="modules under sentencing_cli/ (default: all)")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/sentencing-mutation"))
    parser.add_argument("--list", action="store_true", help="print the modules and their tests")
    parser.add_argument(
        "--again",
        action="store_true",
        help="keep earlier results in WORKDIR: test only the mutants not yet killed",
    )
    parser.add_argument(
        "--report", action="store_true", help="run nothing: summarise the results in WORKDIR"
    )
    parser.add_argument(
        "--lines", help="FROM-TO: mutate only these lines (1-based) of the module(s)"
    )
    args = parser.parse_args(argv)
    if args.list:
        for module in {**MODULES, **OPTIONAL}:
            print(f"{module}: {runner_command(module)}")
        return 0
    known = {**MODULES, **OPTIONAL}
    unknown = [m for m in args.modules if m not in known]
    if unknown:
        parser.error(f"unknown module(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    args.workdir.mkdir(parents=True, exist_ok=True)
    summary_path = args.workdir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    print("| module | mutants | killed | survived | timeout | kill rate | seconds |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for module in args.modules or list(MODULES):
        part = None
        if args.lines:
            lo, hi = (int(v) for v in args.lines.split("-"))
            part = range(lo, hi + 1)
        row = run_module(module, args.workdir, args.again, run=not args.report, lines=part)
        if args.report and module in summary:
            row["seconds"] = summary[module].get("seconds")
        summary[module] = row
        summary_path.write_text(json.dumps(summary, indent=2) + "\n")
        print(
            f"| {module} | {row['mutants']} | {row['killed']} | {row['survived']} "
            f"| {row['timeout']} | {row['kill_rate']:.1%} | {row['seconds']} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
