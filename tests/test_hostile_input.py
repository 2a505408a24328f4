"""Hostile input: random mutations of a valid data set end in acceptance or in a clean
one-line refusal (a DataError naming the file), never in another exception, and an
accepted data set never asks for arrays out of proportion to its files."""

import contextlib
import io
import shutil
import warnings

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granular_hammer.cli import main
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import (
    EXPERIMENTS_FILE,
    IMPACTS_FILE,
    MAX_IMPACT,
    MAX_SIMULATED_BLOWS,
    DataError,
    DataWarning,
    load_dataset,
    write_dataset,
)
from granular_hammer.data.synthetic import simulate_dataset

CELLS = ["", "abc", "nan", "NaN", "inf", "-inf", "1e308", "1e400", "-5", "0", "-0", "1e9",
         "1000000000", "100001", "3.5", "0x10", " 7 ", "\x00", '"', "é", "１", "1,5", "--1",
         "1e-320", "fig1b", "\t"]


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    table = replica_experiments()
    table = table[table["experiment_id"].isin(["fig1b", "fig2b_d16", "fig4_dD40"])]
    dataset = simulate_dataset(table.reset_index(drop=True), 6.0, 15.0, n_impacts=8,
                               noise_m=3e-4, seed=0)
    return write_dataset(dataset, tmp_path_factory.mktemp("valid") / "data")


def _lines(path):
    return path.read_bytes().split(b"\n")


mutation = st.one_of(
    st.tuples(st.just("cell"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 40), st.integers(0, 9), st.sampled_from(CELLS)),
    st.tuples(st.just("duplicate_row"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 40)),
    st.tuples(st.just("drop_row"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 40)),
    st.tuples(st.just("rename_column"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 9), st.sampled_from(["", "x", "impact", "experiment_id", "depth"])),
    st.tuples(st.just("drop_column"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 9)),
    st.tuples(st.just("duplicate_column"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 9)),
    st.tuples(st.just("truncate"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.floats(0.0, 1.0)),
    st.tuples(st.just("bytes"), st.sampled_from([EXPERIMENTS_FILE, IMPACTS_FILE]),
              st.integers(0, 2000), st.binary(min_size=1, max_size=8)),
)


def _apply(folder, change):
    kind, name = change[0], change[1]
    path = folder / name
    lines = _lines(path)
    header, rows = lines[0], [r for r in lines[1:] if r]
    if kind == "truncate":
        data = path.read_bytes()
        path.write_bytes(data[:int(change[2] * len(data))])
        return
    if kind == "bytes":
        data = path.read_bytes()
        at = change[2] % (len(data) + 1)
        path.write_bytes(data[:at] + change[3] + data[at:])
        return
    if kind in ("cell", "duplicate_row", "drop_row") and rows:
        k = change[2] % len(rows)
        if kind == "cell":
            fields = rows[k].split(b",")
            fields[change[3] % len(fields)] = change[4].encode()
            rows[k] = b",".join(fields)
        elif kind == "duplicate_row":
            rows.insert(k, rows[k])
        else:
            del rows[k]
    elif kind in ("rename_column", "drop_column", "duplicate_column"):
        names = header.split(b",")
        j = change[2] % len(names)
        table = [r.split(b",") for r in rows]
        if kind == "rename_column":
            names[j] = change[3].encode()
        elif kind == "drop_column":
            del names[j]
            for r in table:
                if j < len(r):
                    del r[j]
        else:
            names.append(names[j])
            for r in table:
                r.append(r[j] if j < len(r) else b"")
        header, rows = b",".join(names), [b",".join(r) for r in table]
    path.write_bytes(b"\n".join([header, *rows]) + b"\n")


def _check(folder):
    """Acceptance (with arrays in proportion) or a DataError that names a file of
    the folder; the command line gives exit code 2 and one line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        try:
            dataset = load_dataset(folder)
        except DataError as err:
            assert err.file.startswith(str(folder)), err
            message = str(err)
            assert "\n" not in message and not message.endswith(")") or "(" in message
            accepted = False
        else:
            accepted = True
            n_exp, n = len(dataset.experiment_ids), int(dataset.impacts["impact"].max())
            assert n <= MAX_IMPACT and n_exp * n <= MAX_SIMULATED_BLOWS
            depth, _ = dataset.padded()
            assert depth.shape == (n_exp, n)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["validate", str(folder)])
    lines = [line for line in err.getvalue().splitlines() if line.startswith("error:")]
    assert code == (0 if accepted else 2)
    assert len(lines) == (0 if accepted else 1), err.getvalue()


def _property(valid, tmp_path_factory, changes):
    folder = tmp_path_factory.mktemp("mutant") / "data"
    shutil.copytree(valid, folder)
    for change in changes:
        _apply(folder, change)
    _check(folder)
    shutil.rmtree(folder.parent)


@settings(max_examples=200, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(changes=st.lists(mutation, min_size=1, max_size=3))
def test_random_mutations_are_accepted_or_refused_cleanly(valid, tmp_path_factory, changes):
    _property(valid, tmp_path_factory, changes)


@pytest.mark.slow
@settings(max_examples=2000, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(changes=st.lists(mutation, min_size=1, max_size=5))
def test_many_random_mutations(valid, tmp_path_factory, changes):
    _property(valid, tmp_path_factory, changes)


@pytest.mark.parametrize("case, expected", [
    ("empty_experiments", "experiments.csv: file is empty (0 bytes)"),
    ("impact_1e9", "row 2, column impact: impact number 1000000000 is beyond the largest"),
    ("folder", "experiments.csv: is a folder, not a CSV file"),
    ("binary", "impacts.csv: not UTF-8 text"),
    ("blank_lines", "experiments.csv: no header line and no data"),
])
def test_named_hostile_cases_are_refused_in_one_line(valid, tmp_path, capsys, case, expected):
    folder = tmp_path / "data"
    shutil.copytree(valid, folder)
    if case == "empty_experiments":
        (folder / EXPERIMENTS_FILE).write_bytes(b"")
    elif case == "impact_1e9":
        lines = (folder / IMPACTS_FILE).read_text().splitlines()
        fields = lines[1].split(",")
        fields[1] = "1000000000"
        lines[1] = ",".join(fields)
        (folder / IMPACTS_FILE).write_text("\n".join(lines) + "\n")
    elif case == "folder":
        (folder / EXPERIMENTS_FILE).unlink()
        (folder / EXPERIMENTS_FILE).mkdir()
    elif case == "binary":
        (folder / IMPACTS_FILE).write_bytes(bytes(range(256)) * 8)
    elif case == "blank_lines":
        (folder / EXPERIMENTS_FILE).write_text("\n\n\n")
    out = tmp_path / "out"
    assert main(["infer", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err
    assert not err[0].endswith(")") or "(" in err[0]
    assert not out.exists()
