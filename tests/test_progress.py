"""The progress display covers the whole command: a row per phase, nothing outside a command."""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console

from sentencing_cli.data.generator import write_sample
from sentencing_cli.io.progress import command_progress, phase, progress


def _terminal() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, force_terminal=True, width=120), buf


def test_run_shows_every_phase_from_reading_to_the_report(tmp_path: Path) -> None:
    from sentencing_cli.pipeline.run import run

    cases = tmp_path / "c.csv"
    write_sample(cases, 300, seed=4)
    console, buf = _terminal()
    with command_progress(True, console=console):
        run(cases, tmp_path / "r", show_progress=True)
    shown = buf.getvalue()
    for row in ("checking", "replaying", "reading the predictions", "writing the report"):
        assert row in shown, row
    assert "300/300" in shown
    assert "6/6" in shown  # the report's steps, to the end


def test_simulations_show_their_runs(tmp_path: Path) -> None:
    from sentencing_cli.simulate.examples import ExampleSettings
    from sentencing_cli.simulate.runner import examples_job

    console, buf = _terminal()
    with command_progress(True, console=console):
        examples_job(100, [0, 1], ExampleSettings(), tmp_path / "e", ["feedback", "hinge"])
    shown = buf.getvalue()
    assert "simulating" in shown
    assert "4/4" in shown  # two examples times two seeds
    assert "drawing the figures" in shown


def test_nothing_is_drawn_without_a_terminal_or_outside_a_command() -> None:
    console = Console(file=io.StringIO(), force_terminal=False)
    with command_progress(True, console=console), phase("a step", total=2) as step:
        step.advance(2)
    assert console.file.getvalue() == ""
    with phase("alone", total=3) as alone:  # a library call: counted, not drawn
        alone.advance()
    assert alone.done == 1
    with progress(5, enabled=False) as bar:
        bar.advance(5)
    assert bar.done == 5


def test_a_long_path_does_not_squeeze_out_the_counts(tmp_path: Path) -> None:
    """The description gives way (cut in the middle, the file's name kept), not the counts."""
    deep = tmp_path / ("d" * 90) / "cases_2024.csv"
    console, buf = _terminal()
    with command_progress(True, console=console):
        with phase(f"checking {deep}", total=300) as step:
            step.advance(300)
        with progress(1234567, description="replaying") as bar:
            bar.advance(1234567)
    shown = buf.getvalue()
    assert "300/300" in shown
    assert "1234567/1234567" in shown
    assert "cases_2024.csv" in shown
    assert "…" in shown
