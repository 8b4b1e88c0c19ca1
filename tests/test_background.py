"""The data path's threads and its spill: same items, same order, errors and interrupts intact.

``io/background.py`` runs the reading (and featurising) of a replay one thread ahead and the
writing one thread behind; ``data/spill.py`` keeps the checked batches of the first pass for the
second. Each must hand on exactly what a plain loop would, in the same order, raise what the
loop would raise, and leave nothing behind when the replay stops early.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from sentencing_cli.data.features import Featuriser, load_feature_spec
from sentencing_cli.data.paths import sample_dir
from sentencing_cli.data.spill import BatchSpill
from sentencing_cli.data.stream import read_cases
from sentencing_cli.engine.config import engine_configs
from sentencing_cli.errors import DataError
from sentencing_cli.io.background import Behind, ahead
from sentencing_cli.pipeline import replay as rp


# ------------------------------------------------------------------------------ ahead
@pytest.mark.parametrize("depth", [1, 2, 5])
def test_ahead_yields_every_item_in_order(depth: int) -> None:
    def slow_then_fast():
        for i in range(40):
            if i % 7 == 0:
                time.sleep(0.002)  # the producer falls behind now and then
            yield i

    assert list(ahead(slow_then_fast(), depth)) == list(range(40))


def test_ahead_runs_the_producer_in_another_thread() -> None:
    names = []

    def producer():
        for i in range(3):
            names.append(threading.current_thread().name)
            yield i

    assert list(ahead(producer())) == [0, 1, 2]
    assert set(names) == {"sentencing-ahead"}


def test_ahead_raises_the_producers_error_after_the_items_before_it() -> None:
    def producer():
        yield "a"
        yield "b"
        raise DataError("cases.csv:5:victims_minor: must be >= 0")

    got: list[str] = []

    def consume() -> None:
        for item in ahead(producer()):
            got.append(item)

    with pytest.raises(DataError, match=r"^cases.csv:5:victims_minor: must be >= 0$"):
        consume()
    assert got == ["a", "b"]


def test_ahead_stops_the_producer_when_the_consumer_stops() -> None:
    produced = []
    closed = threading.Event()

    def producer():
        try:
            for i in range(1000):
                produced.append(i)
                yield i
        finally:
            closed.set()

    it = ahead(producer(), depth=2)
    assert next(it) == 0
    it.close()  # as a `break` or an exception in the consumer does
    assert closed.is_set()  # the producer's own clean-up ran, and the thread is gone
    assert len(produced) <= 4  # one taken, two queued, one in hand
    assert not any(t.name == "sentencing-ahead" for t in threading.enumerate())


def test_ahead_refuses_a_depth_below_one() -> None:
    with pytest.raises(ValueError, match="depth must be >= 1"):
        next(ahead([1], depth=0))


# ------------------------------------------------------------------------------ Behind
def test_behind_consumes_every_item_in_order_in_another_thread() -> None:
    seen: list[tuple[int, str]] = []
    with Behind(lambda i: seen.append((i, threading.current_thread().name)), depth=1) as b:
        for i in range(25):
            b.put(i)
    assert [i for i, _ in seen] == list(range(25))
    assert {name for _, name in seen} == {"sentencing-behind"}


def test_behind_raises_the_consumers_error_at_put_or_at_close() -> None:
    def consume(i: int) -> None:
        if i == 2:
            raise OSError(28, "No space left on device")

    def feed(n: int, pause: float) -> None:
        with Behind(consume) as b:
            for i in range(n):
                b.put(i)
                time.sleep(pause)

    with pytest.raises(OSError, match="No space left"):
        feed(100, 0.001)  # raised by a later put
    with pytest.raises(OSError, match="No space left"):
        feed(3, 0.0)  # the error may come only when the block ends


def test_behind_drops_the_rest_when_the_block_fails() -> None:
    seen: list[int] = []
    gate = threading.Event()

    def consume(i: int) -> None:
        gate.wait(5)
        seen.append(i)

    def interrupted() -> None:
        with Behind(consume, depth=3) as b:
            for i in range(3):
                b.put(i)
            gate.set()
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted()
    assert seen == sorted(seen)
    assert len(seen) <= 3
    assert not any(t.name == "sentencing-behind" for t in threading.enumerate())


# ------------------------------------------------------------------------------ the spill
@pytest.mark.parametrize("memory_limit", [0, 10**5, 10**9])  # on disk, moved to disk, in memory
def test_the_spill_gives_back_the_checked_batches_exactly(
    memory_limit: int, tmp_path: Path
) -> None:
    src = sample_dir() / "cases.csv"
    first = list(read_cases(src, batch_size=700))
    with BatchSpill(tmp_path, memory_limit) as spill:
        kept = list(spill.keep(read_cases(src, batch_size=700)))
        again, twice = list(spill), list(spill)
        path = spill.path
        if memory_limit > 10**8:
            assert path is None
            assert list(tmp_path.iterdir()) == []
        else:
            assert path is not None
            assert path.parent == tmp_path
            assert path.name.startswith(".spill-")
    assert list(tmp_path.iterdir()) == []  # removed on close
    assert [t.num_rows for t in again] == [700] * 7 + [100]
    for a, b, c, d in zip(first, kept, again, twice, strict=True):
        assert a.equals(b)
        assert a.equals(c)
        assert a.equals(d)
        assert a.schema.equals(c.schema, check_metadata=True)
        assert [col.num_chunks for col in a.columns] == [col.num_chunks for col in c.columns]


def test_the_spill_keeps_chunked_and_empty_tables(tmp_path: Path) -> None:
    chunked = pa.concat_tables([pa.table({"x": [1, 2]}), pa.table({"x": [3]})])
    empty = pa.table({"x": pa.array([], pa.int64())})
    with BatchSpill(tmp_path, memory_limit=0) as spill:
        list(spill.keep([chunked, empty, chunked]))
        back = list(spill)
    assert [t.column("x").to_pylist() for t in back] == [[1, 2, 3], [], [1, 2, 3]]
    assert back[0].column("x").num_chunks == 2


def test_a_spill_in_many_files_gives_back_the_batches_exactly_and_again(tmp_path: Path) -> None:
    src = sample_dir() / "cases.csv"
    first = list(read_cases(src, batch_size=700))
    with BatchSpill(tmp_path, memory_limit=0, segment_bytes=3 * first[0].nbytes) as spill:
        list(spill.keep(read_cases(src, batch_size=700)))
        sizes = [t.nbytes for t in first]
        files, held = 0, None  # (a new file once the current one holds 3 tables' worth)
        for n in sizes:
            if held is None or held >= 3 * sizes[0]:
                files, held = files + 1, 0
            held += n
        assert len(spill.paths) == files > 1
        assert sorted(tmp_path.iterdir()) == sorted(spill.paths)
        again, twice = list(spill), list(spill)
    assert list(tmp_path.iterdir()) == []
    for a, c, d in zip(first, again, twice, strict=True):
        assert a.equals(c)
        assert a.equals(d)
        assert [col.num_chunks for col in a.columns] == [col.num_chunks for col in c.columns]


def _gone(path: Path, seconds: float = 30.0) -> bool:
    """Whether ``path`` disappears within ``seconds`` (removed by another thread)."""
    end = time.monotonic() + seconds
    while path.exists():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


@pytest.mark.parametrize("memory_limit", [0, 10**9])  # on disk, in memory
def test_a_spill_read_once_removes_each_file_after_its_last_table_before_close(
    memory_limit: int, tmp_path: Path
) -> None:
    tables = [pa.table({"x": list(range(i, i + 3))}) for i in range(0, 30, 3)]
    size = tables[0].nbytes
    with BatchSpill(tmp_path, memory_limit, read_once=True, segment_bytes=4 * size) as spill:
        list(spill.keep(tables))
        paths = list(spill.paths)
        assert len(paths) == (3 if memory_limit == 0 else 0)  # 4 + 4 + 2 tables
        reader = iter(spill)
        got = [next(reader) for _ in range(4)]  # the first file's tables
        if paths:
            assert paths[0].exists()  # its last table read, the file not yet closed
            got.append(next(reader))  # the first table of the second file: the first goes
            assert _gone(paths[0])
            assert paths[1].exists()
            assert paths[2].exists()
        got += list(reader)
        if paths:
            assert _gone(paths[1])
            assert _gone(paths[2])
        with pytest.raises(DataError, match="read once is read again"):
            list(spill)
    assert [t.equals(u) for t, u in zip(got, tables, strict=True)] == [True] * len(tables)
    assert list(tmp_path.iterdir()) == []
    assert spill._remover is None  # close waited for it


def test_a_spill_read_once_closed_at_once_leaves_nothing(tmp_path: Path) -> None:
    # close() right after the last batch: it waits for the background removal
    for _ in range(20):
        with BatchSpill(tmp_path, memory_limit=0, read_once=True) as spill:
            list(spill.keep([pa.table({"x": list(range(10_000))})] * 5))
            assert sum(t.num_rows for t in spill) == 50_000
        assert list(tmp_path.iterdir()) == []


def test_a_spill_read_once_that_cannot_be_removed_says_so_at_close(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(self: Path, missing_ok: bool = False) -> None:
        raise PermissionError(13, "Permission denied", str(self))

    spill = BatchSpill(tmp_path, memory_limit=0, read_once=True)
    list(spill.keep([pa.table({"x": [1, 2]})]))
    monkeypatch.setattr(Path, "unlink", refuse)
    assert [t.num_rows for t in spill] == [2]
    with pytest.raises(PermissionError, match="Permission denied"):
        spill.close()  # (not silently: a leftover spill would be committed with the outputs)
    monkeypatch.undo()
    spill.close()
    assert list(tmp_path.iterdir()) == []


def test_the_spill_refuses_to_be_read_before_it_is_whole(tmp_path: Path) -> None:
    with BatchSpill(tmp_path, memory_limit=0) as spill:
        kept = spill.keep([pa.table({"x": [1]}), pa.table({"x": [2]})])
        next(kept)
        with pytest.raises(DataError, match="read before it was written whole"):
            list(spill)


def test_a_failed_spill_write_names_the_folder(tmp_path: Path) -> None:
    import resource
    import subprocess
    import sys

    script = (
        "import resource, sys, pyarrow as pa\n"
        "from sentencing_cli.data.spill import BatchSpill\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))\n"
        "t = pa.table({'x': list(range(10_000))})\n"
        "with BatchSpill(sys.argv[1], memory_limit=0) as s:\n"
        "    try:\n"
        "        list(s.keep([t, t, t]))\n"
        "    except OSError as exc:\n"
        "        print(exc.errno, exc.filename)\n"
    )
    assert resource.RLIMIT_FSIZE  # (a POSIX limit; the test runs where the suite runs)
    res = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    import errno

    assert res.stdout.split() == [str(errno.EFBIG), str(tmp_path)], res.stderr
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------ the replay
def _plain_replay(cases: Path, batch_size: int) -> tuple[dict, dict]:
    """The replay with the references as a plain loop: fit, then replay (no threads, no spill)."""
    configs = engine_configs()
    from sentencing_cli.engine.config import reference_configs

    spec = load_feature_spec(None)
    refs = reference_configs(configs)
    fit_feat = Featuriser(spec)
    dim = fit_feat.dim
    states = rp.initial_states({**configs, **refs}, dim)
    fitted = rp.fit_hindsight(
        [fit_feat.transform(t) for t in read_cases(cases, spec, batch_size)], states
    )
    feat = Featuriser(spec)
    preds: dict[str, list[np.ndarray]] = {}

    def sink(batch: object, p: dict[str, np.ndarray]) -> None:
        for a, v in p.items():
            preds.setdefault(a, []).append(v.copy())

    final = rp.replay_batches(
        [feat.transform(t) for t in read_cases(cases, spec, batch_size)], fitted, sink=sink
    )
    return {a: np.concatenate(v) for a, v in preds.items()}, final


def test_the_threaded_replay_predicts_what_the_plain_loop_predicts(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    cases = sample_dir() / "cases.csv"
    expected, final = _plain_replay(cases, 300)
    out = tmp_path / "run"
    rp.replay_to_dir(cases, out, engine_configs(), batch_size=300)
    got = pq.read_table(out / "predictions.parquet").to_pydict()
    got |= pq.read_table(out / "references.parquet").to_pydict()
    assert set(expected) == {c[len("pred_") :] for c in got if c.startswith("pred_")} - {"oracle"}
    for a, values in expected.items():
        assert np.array_equal(np.asarray(got[f"pred_{a}"]), values), a  # bit for bit
    state = (out / "state_proposed.json").read_text()
    assert f'"n_seen": {final["proposed"].n_seen}' in state
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []  # no spill left


def test_an_error_in_the_first_pass_leaves_no_spill_and_no_output(tmp_path: Path) -> None:
    import csv

    src = tmp_path / "cases.csv"
    with (sample_dir() / "cases.csv").open(encoding="utf-8") as fh:
        rows = [r for _, r in zip(range(400), csv.DictReader(fh), strict=False)]
    rows[350]["victims_minor"] = "-4"
    with src.open("w", encoding="utf-8", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    with pytest.raises(DataError, match=r"cases.csv:352:victims_minor"):
        rp.replay_to_dir(src, tmp_path / "run", engine_configs(), batch_size=50)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cases.csv"]
    assert not [t for t in threading.enumerate() if t.name.startswith("sentencing-")]


def test_a_divergence_in_the_replay_stops_both_threads(tmp_path: Path) -> None:
    from sentencing_cli.errors import DivergenceError

    configs = engine_configs(("proposed",), model="linear", mu=1e9)
    with pytest.raises(DivergenceError, match="diverged at case"):
        rp.replay_to_dir(sample_dir() / "cases.csv", tmp_path / "run", configs, batch_size=200)
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name.startswith("sentencing-")]


def test_an_interrupt_while_fitting_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    original = Featuriser.transform

    def interrupting(self: Featuriser, table: pa.Table, *args: object, **kw: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:  # in the reading thread, during the hindsight fit's pass
            raise KeyboardInterrupt
        return original(self, table, *args, **kw)

    monkeypatch.setattr(Featuriser, "transform", interrupting)
    with pytest.raises(KeyboardInterrupt):
        rp.replay_to_dir(sample_dir() / "cases.csv", tmp_path / "run", engine_configs(),
                         batch_size=500)  # fmt: skip
    assert list(tmp_path.iterdir()) == []  # no output, no staging folder, no spill, no lock


def test_a_slow_writer_still_reads_the_phi_of_its_own_batch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The writer runs behind the replay and may read phi (the flag columns); the read-ahead's
    # ring of phi buffers must not refill a buffer the writer has yet to read.
    cases = sample_dir() / "cases.csv"
    spec = load_feature_spec(None)
    feat = Featuriser(spec)
    expected = [feat.transform(t).phi.copy() for t in read_cases(cases, spec, batch_size=200)]
    seen: list[np.ndarray] = []
    original = rp.PredictionWriter.write

    def slow(self: rp.PredictionWriter, batch: object, preds: dict) -> None:
        time.sleep(0.01)  # the writer lags as far behind as it may
        seen.append(np.array(batch.phi, copy=True))  # type: ignore[attr-defined]
        original(self, batch, preds)

    monkeypatch.setattr(rp.PredictionWriter, "write", slow)
    rp.replay_to_dir(cases, tmp_path / "run", engine_configs(), batch_size=200)
    assert len(seen) == len(expected) == 25
    for got, want in zip(seen, expected, strict=True):
        assert np.array_equal(got, want)


def test_a_slow_fit_still_sums_the_phi_of_its_own_batch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The hindsight pass featurises into a ring of phi buffers in a thread of its own while the
    # fit sums in another: the ring must not refill a buffer the fit has yet to read. (The fit's
    # featuriser writes the learned rows only: transform(learned_only=True).)
    from sentencing_cli.engine.references import NormalEquations

    cases = sample_dir() / "cases.csv"
    spec = load_feature_spec(None)
    feat = Featuriser(spec)
    batches = [feat.transform(t) for t in read_cases(cases, spec, batch_size=200)]
    expected = [b.phi[b.learn] for b in batches]
    seen: list[np.ndarray] = []
    original = NormalEquations.add

    def slow(self: NormalEquations, phi: np.ndarray, *args: object) -> None:
        time.sleep(0.01)  # the featuriser runs as far ahead as it may
        seen.append(np.array(phi, copy=True))
        original(self, phi, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(NormalEquations, "add", slow)
    rp.replay_to_dir(cases, tmp_path / "run", engine_configs(), batch_size=200)
    assert len(seen) == len(expected) == 25
    for got, want in zip(seen, expected, strict=True):
        assert np.array_equal(got, want)


@pytest.mark.parametrize("chunk", [3, 7, 64])
def test_the_fit_holds_no_row_of_the_callers_phi(
    chunk: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # After add() the caller may refill phi (the hindsight pass reuses its buffers): a fit fed
    # batches that are overwritten right after each add equals one fed private copies, bit for
    # bit, and the least-squares solution of the stacked learned rows (numpy's lstsq).
    from sentencing_cli.engine.references import NormalEquations

    monkeypatch.setattr(NormalEquations, "CHUNK", chunk)
    rng = np.random.default_rng(3)
    sizes = [5, 1, 12, 4, 9]
    batches = [(rng.normal(size=(k, 3)), rng.normal(size=k), rng.random(k) < 0.7) for k in sizes]
    batches[2][2][:] = True  # a batch learned whole (its rows would be views of phi)
    reused, private = NormalEquations(3), NormalEquations(3)
    buffer = np.empty((12, 3))
    for x, y, learn in batches:
        phi = buffer[: len(x)]
        phi[:] = x
        reused.add(phi, y, learn, 0.5)
        buffer[:] = np.nan  # refilled by the next batch
        private.add(x.copy(), y.copy(), learn.copy(), 0.5)
    theta = reused.solve()
    assert np.array_equal(theta, private.solve())
    rows = np.concatenate([x[m] for x, _, m in batches])
    targets = np.concatenate([y[m] - 0.5 for _, y, m in batches])
    assert np.allclose(theta, np.linalg.lstsq(rows, targets, rcond=None)[0], rtol=1e-10)


def test_a_failing_references_writer_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # references.parquet is written in a thread of its own: its error reaches the replay,
    # which stops every thread and leaves no output
    import errno

    calls = {"n": 0}
    original = rp.ReferenceWriter.write

    def failing(self: rp.ReferenceWriter, batch: object, preds: dict) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        original(self, batch, preds)

    monkeypatch.setattr(rp.ReferenceWriter, "write", failing)
    with pytest.raises(OSError, match="No space left"):
        rp.replay_to_dir(sample_dir() / "cases.csv", tmp_path / "run", engine_configs(),
                         batch_size=500)  # fmt: skip
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name.startswith("sentencing-")]


@pytest.mark.parametrize("writer", ["PredictionWriter", "ReferenceWriter"])
def test_a_full_disk_is_reported_not_the_failed_close_after_it(
    writer: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # What a full disk does to Arrow's writer: the row group that does not fit fails with
    # ENOSPC, and the file is closed under it, so finishing it at the end fails again with an
    # ArrowInvalid ("Operation on closed file"). The replay must report the first error, named
    # by its place in the final folder, not the second (it was a traceback: not an OSError).
    import errno

    from sentencing_cli.pipeline import rowgroups

    klass = getattr(rp, writer)
    original = rowgroups.RowGroupWriter._flush  # (every per-case writer's: they inherit it)
    closed: set[int] = set()

    def flush(self: rowgroups.RowGroupWriter, final: bool) -> None:
        if type(self) is not klass:  # (the other writer's disk has room)
            return original(self, final)
        if id(self) in closed:
            raise pa.ArrowInvalid("Operation on closed file")
        if self._n_pending >= rowgroups.PREDICTION_ROW_GROUP or final:
            closed.add(id(self))
            raise OSError(errno.ENOSPC, "No space left on device", str(self.path))
        original(self, final)

    monkeypatch.setattr(rowgroups.RowGroupWriter, "_flush", flush)
    monkeypatch.setattr(rowgroups, "PREDICTION_ROW_GROUP", 1000)  # (groups fill in the writer)
    out = tmp_path / "run"
    with pytest.raises(OSError, match="No space left") as info:
        rp.replay_to_dir(sample_dir() / "cases.csv", out, engine_configs(), batch_size=500)
    assert info.value.errno == errno.ENOSPC
    name = "predictions.parquet" if writer == "PredictionWriter" else "references.parquet"
    assert info.value.filename == str(out / name)  # the final folder's, not the staging one
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name.startswith("sentencing-")]


def test_a_check_left_early_stops_its_parsing_thread() -> None:
    # TableCheck parses the table one batch ahead in a thread: leaving the batches early (an
    # error further on, Ctrl-C) stops that thread too
    from sentencing_cli.data.validate import TableCheck

    check = TableCheck(sample_dir() / "cases.csv", load_feature_spec(None), 500)
    batches = check.batches()
    table, _problems = next(batches)
    assert table.num_rows == 500
    assert [t for t in threading.enumerate() if t.name == "sentencing-parse"]
    batches.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("sentencing-")]


def test_the_derived_columns_memo_keeps_each_tables_values_apart() -> None:
    # The checks (one thread) and the featuriser (another) compute the tiers, bounds and targets
    # of different batches at the same time: each must get its own table's values.
    import sys

    from sentencing_cli.data.features import case_targets, case_tier_codes

    tables = list(read_cases(sample_dir() / "cases.csv", batch_size=1000))[:2]
    tables = [tables[0].slice(0, 700), tables[1].slice(0, 900)]  # (two lengths: no mix-up hides)
    from sentencing_cli.data import features as fe

    want = [(fe._tier_codes(t), fe._targets(t)) for t in tables]
    bad: list[int] = []

    def hammer(i: int) -> None:
        t = tables[i]
        for _ in range(2000):
            tiers, y = case_tier_codes(t), case_targets(t)
            if not (np.array_equal(tiers, want[i][0]) and np.array_equal(y, want[i][1], True)):
                bad.append(i)

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        threads = [threading.Thread(target=hammer, args=(i,)) for i in (0, 1)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    finally:
        sys.setswitchinterval(old)
    assert bad == []


def test_the_memo_keeps_the_values_of_a_table_the_checks_have_passed() -> None:
    # The checks run a batch or two ahead of the featuriser: the memo must still hold the first
    # table's values when the featuriser asks for them (computed once per table and key), and a
    # value computed while another table's is being computed stays with its own table.
    from sentencing_cli.data import features as fe

    a, b, c = (pa.table({"x": [i]}) for i in range(3))
    calls: list[str] = []

    def compute(name: str) -> object:
        calls.append(name)
        return name

    assert fe._memo(a, "k", lambda: compute("a")) == "a"  # the checks, batch i
    assert fe._memo(b, "k", lambda: compute("b")) == "b"  # the checks, batch i + 1
    assert fe._memo(c, "k", lambda: (fe._memo(b, "j", lambda: compute("b-j")), compute("c"))[1])
    assert fe._memo(a, "k", lambda: compute("again")) == "a"  # the featuriser, batch i
    assert fe._memo(b, "j", lambda: compute("again")) == "b-j"
    assert calls == ["a", "b", "b-j", "c"]
