"""A bounded fuzz suite of the file readers: model files, sequence files, the CLI's readers.

Each test mutates a valid input (flipped, cut or inserted bytes; replaced cells, lines
and JSON values; hostile array declarations) and feeds it to a public reader:
``dbn.load_model``, ``tracking.io.read_sequence`` / ``read_dataset`` and the command
line's data and option readers.  Whatever the mutation, the reader either accepts the
input or raises its typed error: ``dbn.errors.DBNError`` (model files),
``tracking.io.DataFormatError`` (sequence files: ``tracking`` imports nothing from
``dbn``), or the CLI's ``BadInput`` / a usage error with exit 2.  Every example runs
under an alarm, so a reader that hangs fails the test instead of stalling CI.

The example counts keep the whole module to a few seconds per test (the suite runs
in CI on every push); spec mutations through ``dbn.load`` and the hhmm spec reader are
in ``tests/test_fuzz_spec.py``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import signal
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dbn
from tracking.io import DataFormatError, read_dataset, read_sequence, write_sequence
from tracking.scene import FEATURE_COLUMNS

#: seconds one example may take before it counts as a hang
HANG = 5.0

FUZZ = settings(
    max_examples=60,
    deadline=None,  # the alarm below bounds each example; timing noise must not fail CI
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,  # the same examples on every run: CI failures reproduce
)


@contextlib.contextmanager
def no_hang(seconds: float = HANG):
    """Fail (TimeoutError) if the block runs longer than ``seconds``."""

    def fire(signum, frame):
        raise TimeoutError(f"no answer within {seconds} s: the reader hangs")

    old = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def accepts_or_refuses(read, allowed: tuple[type[BaseException], ...]):
    """Run ``read()``; only ``allowed`` errors may escape, and nothing may hang."""
    with no_hang(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unknown columns, degenerate EM: warnings are fine
        try:
            return read()
        except allowed:
            return None


# ------------------------------------------------------------------ mutations


@st.composite
def byte_mutations(draw, data: bytes) -> bytes:
    """``data`` with a few bytes flipped, cut, inserted or overwritten."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "cut", "insert", "overwrite", "truncate"]))
        at = draw(st.integers(0, max(0, len(out) - 1)))
        if kind == "flip" and out:
            out[at] ^= draw(st.integers(1, 255))
        elif kind == "cut":
            del out[at : at + draw(st.integers(1, 64))]
        elif kind == "insert":
            out[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "overwrite":
            chunk = draw(st.binary(min_size=1, max_size=8))
            out[at : at + len(chunk)] = chunk
        else:
            del out[at:]
    return bytes(out)


JSON_LEAVES = (
    st.none()
    | st.booleans()
    | st.integers(-1000, 1000)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8)
)
JSON = st.recursive(
    JSON_LEAVES,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(node, prefix=()):
    """Every (path, value) of a JSON tree."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _replace(node, path, value):
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(node, dict):
        return {k: (_replace(v, rest, value) if k == head else v) for k, v in node.items()}
    return [(_replace(v, rest, value) if i == head else v) for i, v in enumerate(node)]


# ------------------------------------------------------------------ model files


def _small_model_file(folder: Path) -> Path:
    """A saved 2-node network with a 6 x 6 table (stored as an array) and a tiny DBN."""
    rng = np.random.default_rng(0)
    states = [f"s{i}" for i in range(6)]
    spec = {
        "kind": "bayesian_network",
        "nodes": {
            "X": {"type": "discrete", "states": states, "cpd": {"table": [1 / 6] * 6}},
            "Y": {
                "type": "discrete",
                "states": states,
                "parents": ["X"],
                "cpd": {"table": rng.dirichlet(np.ones(6), size=6).tolist()},
            },
        },
    }
    path = folder / "model.npz"
    dbn.load(spec).save(path)
    return path


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    return _small_model_file(tmp_path_factory.mktemp("fuzz_model"))


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _zip(members: dict[str, bytes], compression=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=compression) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, allow_pickle=False)
    return buf.getvalue()


def _declaring(dtype: str, shape: tuple, payload: bytes) -> bytes:
    """A ``.npy`` member whose header declares ``dtype`` and ``shape`` over ``payload``."""
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        head, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return head.getvalue() + payload


def _header(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as data:
        return json.loads(bytes(data["__header__"]).decode())


def _load(path: Path):
    return accepts_or_refuses(lambda: dbn.load_model(path), (dbn.errors.DBNError,))


@FUZZ
@given(data=st.data())
def test_model_file_bytes(model_file, tmp_path, data):
    raw = model_file.read_bytes()
    bad = tmp_path / "bad.npz"
    bad.write_bytes(data.draw(byte_mutations(raw)))
    _load(bad)


@FUZZ
@given(data=st.data())
def test_model_file_header_json(model_file, tmp_path, data):
    header = _header(model_file)
    paths = [p for p, _ in _paths(header)]
    for _ in range(data.draw(st.integers(1, 3))):
        header = _replace(header, data.draw(st.sampled_from(paths)), data.draw(JSON))
        paths = [p for p, _ in _paths(header)]
    members = _members(model_file)
    text = json.dumps(header).encode()
    members["__header__.npy"] = _npy(np.frombuffer(text, dtype=np.uint8))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(_zip(members))
    _load(bad)


DTYPES = st.sampled_from(["<f8", ">f4", "<i8", "|u1", "|b1", "<c16", "<U3", "|S2", "|O", "<M8[s]"])
SHAPES = st.lists(st.integers(0, 2**40), max_size=3).map(tuple) | st.lists(
    st.integers(0, 8), max_size=3
).map(tuple)


@FUZZ
@given(dtype=DTYPES, shape=SHAPES, payload=st.binary(max_size=400))
def test_model_file_array_declarations(model_file, tmp_path, dtype, shape, payload):
    """The header's array replaced by any dtype and shape, holding any bytes."""
    members = _members(model_file)
    (key,) = [k for k in members if k != "__header__.npy"]
    members[key] = _declaring(dtype, shape, payload)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(_zip(members))
    _load(bad)


# ------------------------------------------------------------------ sequence files


def _table(t: int = 12) -> dict:
    rng = np.random.default_rng(1)
    cols = {"frame": np.arange(t)}
    for c in FEATURE_COLUMNS:
        cols[c] = rng.standard_normal(t)
    cols["object"] = np.array(["MUG"] * t)
    cols["task"] = np.array(["POUR"] * t)
    cols["primitive"] = np.array(["APPRH"] * (t // 2) + ["GRHDL"] * (t - t // 2))
    return cols


@pytest.fixture(scope="module")
def sequence_files(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("fuzz_seq")
    return {
        "csv": write_sequence(folder / "s.csv", _table()),
        "npz": write_sequence(folder / "s.npz", _table()),
    }


CELLS = st.sampled_from(
    ["", " ", "nan", "NaN", "inf", "-inf", "1e308", "1e-320", "-0", "0x10", "1_000", "\u00b2",
     "\u0663", "\u00bd", "1" * 30, "-" + "9" * 400, "MUG", "BOX", "POUR", "LIFT", "?", '"',
     "a,b", "\x00", "\ufeff", "\u2028", "1e", "+", "--1", "3.0", "True"]
) | st.text(max_size=6)  # fmt: skip


def _read(path: Path):
    return accepts_or_refuses(lambda: read_sequence(path), (DataFormatError,))


@FUZZ
@given(data=st.data())
def test_csv_cells_and_lines(sequence_files, tmp_path, data):
    with open(sequence_files["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["cell", "cell", "drop_line", "dup_line", "header"]))
        r = data.draw(st.integers(0, len(rows) - 1))
        if kind == "cell" and rows[r]:
            rows[r][data.draw(st.integers(0, len(rows[r]) - 1))] = data.draw(CELLS)
        elif kind == "drop_line" and len(rows) > 1:
            del rows[r]
        elif kind == "dup_line":
            rows.insert(r, list(rows[r]))
        elif kind == "header" and rows[0]:
            rows[0][data.draw(st.integers(0, len(rows[0]) - 1))] = data.draw(CELLS)
    buf = io.StringIO()
    csv.writer(buf, lineterminator=data.draw(st.sampled_from(["\n", "\r\n", "\r"]))).writerows(rows)
    bad = tmp_path / "s.csv"
    bad.write_bytes(buf.getvalue().encode("utf-8", errors="surrogatepass"))
    _read(bad)


@settings(FUZZ, max_examples=120)
@given(suffix=st.sampled_from(["csv", "npz"]), data=st.data())
def test_sequence_file_bytes(sequence_files, tmp_path, suffix, data):
    bad = tmp_path / f"s.{suffix}"
    bad.write_bytes(data.draw(byte_mutations(sequence_files[suffix].read_bytes())))
    _read(bad)


@FUZZ
@given(
    column=st.sampled_from(["frame", "hand_x", "object", "task", "primitive", "extra"]),
    dtype=DTYPES,
    shape=SHAPES,
    payload=st.binary(max_size=200),
)
def test_npz_array_declarations(sequence_files, tmp_path, column, dtype, shape, payload):
    members = _members(sequence_files["npz"])
    members[f"{column}.npy"] = _declaring(dtype, shape, payload)
    bad = tmp_path / "s.npz"
    # stored and deflated members both
    bad.write_bytes(_zip(members, zipfile.ZIP_DEFLATED if len(payload) % 2 else zipfile.ZIP_STORED))
    _read(bad)


@FUZZ
@given(text=st.text(max_size=60) | st.sampled_from(
    ["fps: 1.0e-300\n", "fps: .inf\n", "fps: 1e+300\n", "fps: !!python/none x\n",
     "&a [*a]\n", "fps: 30\nfps: 31\n", "a: &x [1]\nb: *x\n"]
))  # fmt: skip
def test_dataset_yaml(sequence_files, tmp_path, text):
    folder = tmp_path / "ds"
    folder.mkdir(exist_ok=True)
    (folder / "s.csv").write_bytes(sequence_files["csv"].read_bytes())
    (folder / "dataset.yaml").write_text(text, encoding="utf-8", errors="surrogatepass")
    accepts_or_refuses(lambda: read_dataset(folder), (DataFormatError,))


# ------------------------------------------------------------------ the CLI's readers


@pytest.fixture(scope="module")
def recognizer():
    from models.activity.recognizer import Recognizer

    return Recognizer()  # the built-in spec; the readers need its columns, not training


@FUZZ
@given(data=st.data())
def test_cli_data_checks(recognizer, sequence_files, tmp_path, data):
    """What ``hhmm train`` runs before EM: read the folder, check it against the model."""
    from models.cli import common as cli

    with open(sequence_files["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    for _ in range(data.draw(st.integers(1, 3))):
        r = data.draw(st.integers(1, len(rows) - 1))
        rows[r][data.draw(st.integers(0, len(rows[r]) - 1))] = data.draw(CELLS)
    folder = tmp_path / "data"
    folder.mkdir(exist_ok=True)
    with open(folder / "s.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)

    def check():
        seqs = cli._read_data(folder)
        cli._check_against_model(seqs, recognizer, labels=True)
        cli._check_standardisable(seqs, recognizer, str(folder))

    accepts_or_refuses(check, (cli.BadInput, DataFormatError, dbn.errors.DBNError))


OPTION_VALUES = st.sampled_from(
    ["0", "-1", "1", "1e-300", "1e300", "nan", "inf", "-inf", "\u00b2", "\u0663", "1" * 5000,
     "", " 2 ", "0x1", "2.5", "-0", "+3", "1_0"]
) | st.text(max_size=5)  # fmt: skip


@FUZZ
@given(
    option=st.sampled_from(
        [("stream", "--model", "m.npz", "f.csv", "--speed"), ("stream", "--model", "m.npz",
         "f.csv", "--every"), ("train", "--data", "d", "--out", "m.npz", "--jobs"),
         ("train", "--data", "d", "--out", "m.npz", "--tol"), ("train", "--data", "d", "--out",
         "m.npz", "--max-iter"), ("simulate", "--out", "s", "--reps"), ("simulate", "--out",
         "s", "--seed"), ("demo", "--jobs")]
    ),
    value=OPTION_VALUES,
)  # fmt: skip
def test_cli_numeric_options(option, value):
    """Every numeric option parses to a sane value or is a usage error (exit 2)."""
    from models.cli import build_parser

    with no_hang(), contextlib.redirect_stderr(io.StringIO()):
        try:
            args = build_parser().parse_args([*option, value])
        except SystemExit as exc:
            assert exc.code == 2
            return
    parsed = getattr(args, option[-1].lstrip("-").replace("-", "_"))
    assert np.isfinite(parsed)
    if option[-1] == "--speed":
        assert 0.01 <= parsed <= 1000
