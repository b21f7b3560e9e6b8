"""Tests of tracking.io: the DATA_FORMAT.md readers and writers.

Malformed files are written as raw text here (not through the writer under test), and
every error is checked for the file, row/line and column it must name.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from tracking.io import (
    DataFormatError,
    Sequence,
    read_dataset,
    read_metadata,
    read_sequence,
    sequence_from_columns,
    write_dataset,
    write_sequence,
)
from tracking.scene import FEATURE_COLUMNS

T = 20


def table(t: int = T, seed: int = 0) -> dict:
    """A valid in-memory sequence with a few lost values and unlabelled frames."""
    rng = np.random.default_rng(seed)
    cols = {"frame": np.arange(t)}
    for c in FEATURE_COLUMNS:
        cols[c] = rng.standard_normal(t) * 10.0 ** rng.integers(-6, 3)
    cols["hand_qw"][3] = np.nan
    cols["object_x"][5:8] = np.nan
    cols["object"] = np.array(["MUG"] * t)
    cols["task"] = np.array(["POUR"] * t)
    prims = np.array(["APPRH"] * (t // 2) + ["GRHDL"] * (t - t // 2))
    prims[4] = ""  # unlabelled frame
    cols["primitive"] = prims
    return cols


def csv_text(cols: dict) -> str:
    """Format a table as CSV by hand (independent of the writer)."""
    names = list(cols)
    lines = [",".join(names)]
    for i in range(len(cols[names[0]])):
        cells = []
        for n in names:
            v = cols[n][i]
            cells.append("" if isinstance(v, float) and np.isnan(v) else str(v))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_text(path, text: str):
    path.write_text(text, encoding="utf-8")
    return path


def set_cell(text: str, column: str, row: int, value: str) -> str:
    """Replace the cell of ``column`` in data row ``row`` (1-based)."""
    lines = text.splitlines()
    k = lines[0].split(",").index(column)
    cells = lines[row].split(",")
    cells[k] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def drop_column(text: str, column: str) -> str:
    lines = [ln.split(",") for ln in text.splitlines()]
    k = lines[0].index(column)
    return "\n".join(",".join(c[:k] + c[k + 1 :]) for c in lines) + "\n"


def assert_same(seq: Sequence, cols: dict):
    assert seq.length == len(cols["frame"])
    for c in FEATURE_COLUMNS:
        assert np.array_equal(seq.features[c], cols[c], equal_nan=True), c
    assert seq.object == [v or None for v in cols["object"].tolist()]
    assert seq.task == [v or None for v in cols["task"].tolist()]
    assert seq.primitive == [v or None for v in cols["primitive"].tolist()]


# --------------------------------------------------------------------- round trips


def test_csv_round_trip_is_exact(tmp_path):
    cols = table()
    path = write_sequence(tmp_path / "pour_01.csv", cols)
    seq = read_sequence(path)
    assert_same(seq, cols)
    assert seq.name == "pour_01" and seq.path == path and seq.fps == 30.0
    # rewriting what was read gives the same bytes
    again = write_sequence(tmp_path / "again.csv", seq)
    assert again.read_bytes() == path.read_bytes()


def test_npz_round_trip_is_exact(tmp_path):
    cols = table()
    path = write_sequence(tmp_path / "pour_01.npz", cols)
    with np.load(path, allow_pickle=False) as z:
        assert z["primitive"].dtype.kind == "U"
        assert z["hand_x"].dtype == np.float64
    assert_same(read_sequence(path), cols)


def test_reader_accepts_hand_written_csv(tmp_path):
    cols = table()
    text = csv_text(cols)
    text = set_cell(text, "hand_x", 2, "NaN")
    text = set_cell(text, "hand_y", 2, "nan")
    text = set_cell(text, "hand_z", 2, " 1.5 ")  # blanks around a number are fine
    seq = read_sequence(write_text(tmp_path / "s.csv", text))
    assert np.isnan(seq.features["hand_x"][1]) and np.isnan(seq.features["hand_y"][1])
    assert seq.features["hand_z"][1] == 1.5
    assert np.isnan(seq.features["hand_qw"][3])  # the empty cell
    assert seq.primitive[4] is None


def test_frame_column_and_label_columns_are_optional(tmp_path):
    cols = table()
    for c in ("frame", "task", "primitive"):
        del cols[c]
    seq = read_sequence(write_text(tmp_path / "s.csv", csv_text(cols)))
    assert seq.length == T and seq.task == [None] * T and seq.primitive == [None] * T
    assert seq.object_class == "MUG" and seq.sequence_task is None


def test_column_order_does_not_matter(tmp_path):
    cols = table()
    shuffled = {k: cols[k] for k in reversed(list(cols))}
    assert_same(read_sequence(write_text(tmp_path / "s.csv", csv_text(shuffled))), cols)


def test_as_array_stacks_columns_in_order():
    seq = sequence_from_columns(table())
    X = seq.as_array()
    assert X.shape == (T, len(FEATURE_COLUMNS))
    assert np.array_equal(X[:, 4], seq.features[FEATURE_COLUMNS[4]], equal_nan=True)
    assert seq.as_array(["object_z", "hand_x"]).shape == (T, 2)
    with pytest.raises(KeyError, match="object"):
        seq.as_array(["object"])


def test_quaternion_hemisphere_is_not_assumed(tmp_path):
    cols = table()
    cols["hand_qw"] = -np.abs(cols["hand_qw"])
    assert_same(read_sequence(write_sequence(tmp_path / "s.csv", cols)), cols)


def test_read_dataset_uses_yaml_fps_and_sorts_files(tmp_path):
    write_sequence(tmp_path / "b.csv", table(seed=1))
    write_sequence(tmp_path / "a.npz", table(seed=2))
    (tmp_path / "notes.txt").write_text("ignored")
    seqs = read_dataset(tmp_path)
    assert [s.name for s in seqs] == ["a", "b"] and all(s.fps == 30.0 for s in seqs)
    (tmp_path / "dataset.yaml").write_text("fps: 15\ndescription: test\n")
    assert [s.fps for s in read_dataset(tmp_path)] == [15.0, 15.0]
    assert read_sequence(tmp_path / "b.csv").fps == 15.0
    assert read_metadata(tmp_path)["description"] == "test"
    # a single file is a dataset of one
    assert [s.name for s in read_dataset(tmp_path / "b.csv")] == ["b"]


def test_write_dataset_writes_files_and_yaml(tmp_path):
    out = tmp_path / "new" / "ds"
    paths = write_dataset(out, {"x_01": table(seed=1), "x_02": table(seed=2)}, fps=25.0)
    assert [p.name for p in paths] == ["x_01.csv", "x_02.csv"]
    assert read_metadata(out)["fps"] == 25.0
    assert [s.fps for s in read_dataset(out)] == [25.0, 25.0]


def test_reading_32_files_of_300_rows(tmp_path):
    # the reading time is measured by benchmarks/bench_io.py, not asserted here
    tables = [table(300, seed=k) for k in range(32)]
    for k, cols in enumerate(tables):
        write_sequence(tmp_path / f"s_{k:02d}.csv", cols)
    seqs = read_dataset(tmp_path)
    assert [s.name for s in seqs] == [f"s_{k:02d}" for k in range(32)]
    for seq, cols in zip(seqs, tables, strict=True):
        for c in FEATURE_COLUMNS:
            np.testing.assert_array_equal(seq.features[c], cols[c])


# ------------------------------------------------------------------- malformed CSV

BAD_CELLS = [
    ("object_x", 3, "inf", "column 'object_x' row 3 (line 4): 'inf' is infinite"),
    ("object_y", 9, "-Infinity", "column 'object_y' row 9 (line 10): '-Infinity' is infinite"),
    ("frame", 5, "7", "column 'frame' row 5 (line 6): frame 7 where 4 was expected"),
    ("frame", 8, "7.0", "column 'frame' row 8 (line 9): '7.0' is not an integer"),
    ("frame", 1, "1", "column 'frame' row 1 (line 2): frame 1 where 0 was expected"),
    # str.isdigit accepts superscripts and other scripts' digits; int() does not
    ("frame", 4, "\u00b2", "column 'frame' row 4 (line 5): '\u00b2' is not an integer"),
    ("frame", 4, "\u0663", "column 'frame' row 4 (line 5): '\u0663' is not an integer"),
    ("frame", 4, "1" * 30, "column 'frame' row 4 (line 5): frame " + "1" * 30 + " where 3 was"),
    ("frame", 4, "-" + "9" * 30, "column 'frame' row 4 (line 5): frame -" + "9" * 30),
]


@pytest.mark.parametrize("column, row, value, message", BAD_CELLS)
def test_bad_cell_is_reported_with_file_row_and_column(tmp_path, column, row, value, message):
    path = write_text(tmp_path / "pour_01.csv", set_cell(csv_text(table()), column, row, value))
    with pytest.raises(DataFormatError) as info:
        read_sequence(path)
    text = str(info.value)
    assert text.startswith(str(path) + ": ") and message in text
    assert info.value.column == column and info.value.row == row and info.value.line == row + 1


def test_the_reader_knows_no_vocabulary(tmp_path):
    """Any columns, any label values: which are required and allowed is the model's
    business (tests/test_cli.py checks its messages)."""
    cols = {"frame": np.arange(T), "temperature": np.arange(T) * 1.0}
    cols["chore"] = np.array(["idle"] * 5 + ["water_plant"] * (T - 5))
    cols["motion"] = np.array(["rest"] * 5 + ["reach", ""] * ((T - 5) // 2) + ["tilt"])
    cols["task"] = np.array(["POURING"] * T)  # not one of the paper's tasks: fine here
    seq = read_sequence(write_text(tmp_path / "s.csv", csv_text(cols)))
    assert list(seq.features) == ["temperature"] and list(seq.labels) == ["chore", "motion", "task"]
    assert seq.label("chore") == cols["chore"].tolist()
    assert seq.label("motion") == [v or None for v in cols["motion"].tolist()]
    assert seq.task == ["POURING"] * T and seq.object == [None] * T
    assert seq.label("temperature") == [str(i) for i in range(T)]  # numbers read as labels
    assert seq.label("absent") == [None] * T


def test_a_column_with_a_non_number_is_a_label_column(tmp_path):
    text = set_cell(csv_text(table()), "hand_qw", 17, "abc")
    seq = read_sequence(write_text(tmp_path / "s.csv", text))
    assert "hand_qw" not in seq.features and seq.labels["hand_qw"][16] == "abc"
    # a column whose cells are all empty has nothing to say: NaN, or None as labels
    cols = table()
    cols["hand_qw"][:] = np.nan
    seq = read_sequence(write_text(tmp_path / "t.csv", csv_text(cols)))
    assert np.isnan(seq.features["hand_qw"]).all() and seq.label("hand_qw") == [None] * T


def test_extra_columns_are_kept(tmp_path):
    cols = table()
    cols["temperature"] = np.arange(T) * 1.0
    cols["note"] = np.array(["x"] * T)
    seq = read_sequence(write_text(tmp_path / "s.csv", csv_text(cols)))
    assert np.array_equal(seq.features["temperature"], cols["temperature"])
    assert seq.labels["note"] == ["x"] * T
    assert_same(seq, table())


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty file"),
        ("\n\n", "empty file"),
        (",".join(FEATURE_COLUMNS + ("object",)) + "\n", "no data rows"),
    ],
)
def test_empty_files_are_rejected(tmp_path, text, message):
    path = write_text(tmp_path / "s.csv", text)
    with pytest.raises(DataFormatError, match=f"s.csv: {message}"):
        read_sequence(path)


def test_ragged_row_names_its_line(tmp_path):
    lines = csv_text(table()).splitlines()
    lines[6] = lines[6].rsplit(",", 1)[0]
    with pytest.raises(DataFormatError, match=r"s\.csv: line 7: 29 cells where the header has 30"):
        read_sequence(write_text(tmp_path / "s.csv", "\n".join(lines) + "\n"))


def test_blank_line_inside_the_data_is_rejected(tmp_path):
    lines = csv_text(table()).splitlines()
    lines.insert(5, "")
    with pytest.raises(DataFormatError, match="line 6"):
        read_sequence(write_text(tmp_path / "s.csv", "\n".join(lines) + "\n"))


def test_duplicate_header_is_rejected(tmp_path):
    text = csv_text(table()).replace("hand_y", "hand_x", 1)
    with pytest.raises(DataFormatError, match="column 'hand_x' appears twice"):
        read_sequence(write_text(tmp_path / "s.csv", text))


def test_non_utf8_file_is_rejected(tmp_path):
    path = tmp_path / "s.csv"
    path.write_bytes(csv_text(table()).encode() + b"\xff\xfe,,\n")
    with pytest.raises(DataFormatError, match=r"s\.csv: not UTF-8"):
        read_sequence(path)


def test_utf8_bom_from_spreadsheets_is_accepted(tmp_path):
    path = tmp_path / "s.csv"
    path.write_bytes(b"\xef\xbb\xbf" + csv_text(table()).encode())
    assert_same(read_sequence(path), table())


@pytest.mark.parametrize(
    "name, message",
    [("s.txt", "unknown file type '.txt'"), ("missing.csv", "no such file")],
)
def test_bad_paths(tmp_path, name, message):
    with pytest.raises(DataFormatError, match=message):
        read_sequence(tmp_path / name)


def test_dataset_folder_errors(tmp_path):
    with pytest.raises(DataFormatError, match="no such file or folder"):
        read_dataset(tmp_path / "nope")
    with pytest.raises(DataFormatError, match="no sequence files"):
        read_dataset(tmp_path)
    write_sequence(tmp_path / "a.csv", table())
    write_sequence(tmp_path / "a.npz", table())
    with pytest.raises(DataFormatError, match="two files hold sequence 'a'"):
        read_dataset(tmp_path)


def test_dataset_reports_the_bad_file(tmp_path):
    write_sequence(tmp_path / "a.csv", table())
    write_text(tmp_path / "b.csv", set_cell(csv_text(table()), "hand_x", 4, "inf"))
    with pytest.raises(DataFormatError, match=r"b\.csv: column 'hand_x' row 4"):
        read_dataset(tmp_path)


@pytest.mark.parametrize(
    "yaml_text, message",
    [
        ("fps: -3\n", "fps must be a positive number, got -3"),
        ("fps: fast\n", "fps must be a positive number, got 'fast'"),
        ("- 30\n", "expected a mapping"),
        ("fps: [30\n", "invalid YAML"),
        ("fps: 1.0e-300\n", "fps must be a positive number of frames per second"),
        ("fps: 1.0e+300\n", "fps must be a positive number of frames per second"),
        ("fps: .nan\n", "fps must be a positive number"),
    ],
)
def test_bad_dataset_yaml(tmp_path, yaml_text, message):
    write_sequence(tmp_path / "a.csv", table())
    write_text(tmp_path / "dataset.yaml", yaml_text)
    with pytest.raises(DataFormatError, match="dataset.yaml") as info:
        read_dataset(tmp_path)
    assert message in str(info.value)


# ------------------------------------------------------------------- malformed NPZ


def npz(path, cols):
    np.savez(path, **cols)
    return path


def test_npz_columns_are_typed_by_their_dtype(tmp_path):
    cols = table()
    del cols["object_qz"]
    cols["hand_x"] = np.array(["a"] * T)
    seq = read_sequence(npz(tmp_path / "s.npz", cols))
    assert "object_qz" not in seq.features and seq.labels["hand_x"] == ["a"] * T


@pytest.mark.parametrize(
    "column, value, message",
    [
        ("object", np.array([b"MUG"] * T), "column 'object': expected a numeric or a unicode"),
        ("hand_y", np.zeros(T - 1), "column 'hand_y': has 19 values where 'frame' has 20"),
        ("hand_z", np.zeros((T, 2)), "column 'hand_z': expected a 1-D array"),
        ("frame", np.arange(T) * 1.0, "column 'frame': expected integer frame indices"),
        ("frame", np.arange(T)[::-1], "column 'frame' index 0: frame 19 where 0 was expected"),
    ],
)
def test_npz_bad_arrays(tmp_path, column, value, message):
    cols = table()
    cols[column] = value
    with pytest.raises(DataFormatError) as info:
        read_sequence(npz(tmp_path / "s.npz", cols))
    assert str(info.value).startswith(str(tmp_path / "s.npz")) and message in str(info.value)


def test_npz_infinite_value_and_unknown_label_name_their_index(tmp_path):
    cols = table()
    cols["object_z"][12] = -np.inf
    with pytest.raises(DataFormatError, match=r"column 'object_z' index 12: -?inf is infinite"):
        read_sequence(npz(tmp_path / "s.npz", cols))


def test_npz_pickled_objects_are_refused(tmp_path):
    cols = table()
    cols["object"] = np.array(["MUG"] * T, dtype=object)
    with pytest.raises(DataFormatError, match=r"array 'object' cannot be loaded safely"):
        read_sequence(npz(tmp_path / "s.npz", cols))


def _member_data_offset(path, name: str) -> tuple[int, int]:
    """Where the (compressed) data of archive member ``name`` starts, and its size."""
    import zipfile

    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(name)
    raw = path.read_bytes()
    at = info.header_offset
    name_len = int.from_bytes(raw[at + 26 : at + 28], "little")
    extra_len = int.from_bytes(raw[at + 28 : at + 30], "little")
    return at + 30 + name_len + extra_len, info.compress_size


def test_npz_corrupted_member_names_the_file(tmp_path):
    path = tmp_path / "s.npz"
    np.savez_compressed(path, **table())
    start, size = _member_data_offset(path, "hand_x.npy")
    good = path.read_bytes()
    for k in range(0, size, max(1, size // 20)):
        data = bytearray(good)
        data[start + k] ^= 0xFF
        path.write_bytes(bytes(data))
        with pytest.raises(DataFormatError) as info:
            read_sequence(path)
        assert str(info.value).startswith(str(path) + ": ")


def test_npy_renamed_npz_is_refused_by_name(tmp_path):
    path = tmp_path / "s.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.arange(10.0))
    with pytest.raises(DataFormatError, match=r"s\.npz: a single \.npy array, not an \.npz"):
        read_sequence(path)


def test_npz_arrays_are_checked_before_they_are_loaded(tmp_path):
    import io
    import zipfile

    path = tmp_path / "s.npz"
    np.savez(path, **table())
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        head, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
    )
    members["hand_x.npy"] = head.getvalue() + bytes(64)  # declares 8 TB
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    with pytest.raises(DataFormatError, match=r"column 'hand_x': .*10{12}"):
        read_sequence(path)


def test_npz_not_an_archive(tmp_path):
    path = write_text(tmp_path / "s.npz", "frame,hand_x\n0,1\n")
    with pytest.raises(DataFormatError, match=r"s\.npz: not a readable \.npz archive"):
        read_sequence(path)


def test_in_memory_tables_are_validated_like_files():
    cols = table()
    cols["hand_z"] = [0.0] * (T - 1) + [np.inf]
    with pytest.raises(DataFormatError, match="demo: column 'hand_z' index 19: inf is infinite"):
        sequence_from_columns(cols, name="demo")
    cols = table()
    cols["primitive"] = ["APPRH"] * (T - 1) + ["WAVE"]  # any name: the model checks them
    assert sequence_from_columns(cols).primitive[-1] == "WAVE"
    cols["primitive"] = ["APPRH"] * (T - 1) + [None]
    assert sequence_from_columns(cols).primitive[-1] is None


# ------------------------------------------------------------------------- writers


def test_existing_file_is_not_overwritten_unless_asked(tmp_path):
    path = write_sequence(tmp_path / "s.csv", table(seed=1))
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_sequence(path, table(seed=2))
    assert path.read_bytes() == before
    write_sequence(path, table(seed=2), overwrite=True)
    assert_same(read_sequence(path), table(seed=2))


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_written_files_get_the_users_permissions(tmp_path, suffix):
    old = os.umask(0o022)
    try:
        path = write_sequence(tmp_path / f"s{suffix}", table())
        assert path.stat().st_mode & 0o777 == 0o644
        os.chmod(path, 0o640)
        write_sequence(path, table(seed=1), overwrite=True)  # a replacement keeps its mode
        assert path.stat().st_mode & 0o777 == 0o640
        write_dataset(tmp_path / "ds", {"a": table()})
        assert (tmp_path / "ds" / "dataset.yaml").stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)


def test_invalid_data_never_replaces_a_good_file(tmp_path):
    path = write_sequence(tmp_path / "s.csv", table())
    before = path.read_bytes()
    bad = table()
    bad["hand_x"][2] = np.inf
    with pytest.raises(DataFormatError, match="column 'hand_x' index 2"):
        write_sequence(path, bad, overwrite=True)
    assert path.read_bytes() == before and leftovers(tmp_path) == []


def test_a_failure_while_writing_leaves_the_old_file(tmp_path, monkeypatch):
    path = write_sequence(tmp_path / "s.npz", table(seed=1))
    before = path.read_bytes()

    def broken(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        write_sequence(path, table(seed=2), overwrite=True)
    assert path.read_bytes() == before and leftovers(tmp_path) == []


def test_write_dataset_checks_everything_before_writing(tmp_path):
    bad = table()
    bad["object_x"][0] = np.inf
    with pytest.raises(DataFormatError, match="b_01: column 'object_x' index 0"):
        write_dataset(tmp_path, {"a_01": table(), "b_01": bad})
    assert list(tmp_path.iterdir()) == []
    write_sequence(tmp_path / "b_01.csv", table())
    with pytest.raises(FileExistsError, match="b_01.csv"):
        write_dataset(tmp_path, {"a_01": table(), "b_01": table()})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b_01.csv"]


def test_writer_rejects_unknown_suffix_and_missing_folder(tmp_path):
    with pytest.raises(DataFormatError, match="unknown file type '.xlsx'"):
        write_sequence(tmp_path / "s.xlsx", table())
    with pytest.raises(DataFormatError, match="does not exist"):
        write_sequence(tmp_path / "no" / "s.csv", table())
