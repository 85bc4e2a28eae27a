"""The CSV's text from the compiled formatter (cosim/master/native/csv.c) is
byte for byte the text of Python's ``%.12g``: on random doubles of every
magnitude and bit pattern, on the values where the two forms of %g and the
rounding change over, on the special values, and on a run's result file."""
import numpy as np
import pytest

from cosim.master.native import ENV
from cosim.master.native.csvtext import native_csv_rows, write_csv
from cosim.master.recorder import Recorder

from conftest import run

pytestmark = pytest.mark.skipif(native_csv_rows() is None,
                                reason="the compiled code cannot be built here")

SPECIAL = [0.0, -0.0, np.inf, -np.inf, np.nan, -np.nan,
           5e-324, -5e-324, 2.2250738585072014e-308, 2.225073858507201e-308,  # subnormals
           1.7976931348623157e308, -1.7976931348623157e308, 1e-300, 1e300,
           1e-5, 1e-4, 9.99999999999e-5, 9.999999999995e-5, 9.9999999999949e-5,  # %g's forms
           1e11, 1e12, 999999999999.0, 999999999999.4, 999999999999.5, 999999999999.6,
           123456789012.5, 123456789013.5, 1234567890125.0, 1234567890135.0,  # ties to even
           0.1, -1 / 3, 2 / 3, 1e22, 1e23, 2.0 ** 53, -(2.0 ** 63), 1e-17, 3e-17, 100.0]


def python_text(rows: np.ndarray) -> bytes:
    """The rows as the recorder's Python formatting writes them."""
    fmt = ",".join(["%.12g"] * rows.shape[1]) + "\n"
    return "".join([fmt % tuple(r) for r in rows.tolist()]).encode()


def native_text(rows: np.ndarray) -> bytes:
    """The rows as the compiled formatter writes them."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    out = np.empty(rows.size * 20 + 1, np.uint8)
    n = native_csv_rows()(rows.ctypes.data, rows.shape[0], rows.shape[1],
                          out.ctypes.data, len(out))
    assert n >= 0, n
    return out[:n].tobytes()


def random_doubles(rng: np.random.Generator, shape: tuple[int, int]) -> list[np.ndarray]:
    """Matrices of doubles the formatter must get right: random bit patterns
    (every exponent, NaNs of both signs, infinities), 13-digit decimals
    times any power of ten (near the rounding ties), values with few
    decimals, ties of the 13th digit and the doubles beside them, big
    integers, the powers of ten and the values that round up to them (where
    the exponent changes) and the doubles beside them, and the special
    values scattered at random."""
    bits = rng.integers(0, 2 ** 64, shape, dtype=np.uint64, endpoint=False).view(np.float64)
    with np.errstate(over="ignore"):
        decimals = rng.integers(-10 ** 13, 10 ** 13, shape) * 10.0 ** rng.integers(-330, 300, shape)
    short = np.round(rng.uniform(-1e4, 1e4, shape), int(rng.integers(0, 8)))
    ties = ((rng.integers(10 ** 12, 10 ** 13, shape) // 10 * 10 + 5)
            * 10.0 ** rng.integers(-20, 10, shape))
    beside_ties = np.nextafter(ties, rng.choice([-np.inf, np.inf], shape))
    ints = rng.integers(-2 ** 53, 2 ** 53, shape).astype(float)
    with np.errstate(over="ignore"):
        powers = (rng.choice([1.0, 9.9999999999949, 9.999999999995, 9.9999999999951], shape)
                  * 10.0 ** rng.integers(-323, 308, shape))
    beside_powers = np.nextafter(powers, rng.choice([-np.inf, np.inf], shape))
    special = rng.choice(np.array(SPECIAL), shape)
    return [bits, decimals, short, ties, beside_ties, ints, powers, beside_powers, special]


def test_the_special_values_and_the_changes_of_form_give_pythons_text():
    rows = np.array([SPECIAL, SPECIAL[::-1]])
    assert native_text(rows) == python_text(rows)
    assert native_text(rows[:1, :6]) == b"0,-0,inf,-inf,nan,nan\n"


def test_a_million_random_doubles_give_pythons_text(rng):
    for rows in [m for _ in range(3) for m in random_doubles(rng, (800, 49))]:
        assert native_text(rows) == python_text(rows)


def test_the_recorder_writes_the_same_file_with_and_without_the_compiled_formatter(
        rng, tmp_path, monkeypatch):
    """Chunks that fill, and a last part written at close(), of a matrix
    with every kind of value."""
    rows = np.concatenate(random_doubles(rng, (900, 5)))
    files = {}
    for native in (True, False):
        if not native:
            monkeypatch.setenv(ENV, "0")
        rec = Recorder(["a", "b", "c", "d"], ["m", None, "s", ""], tmp_path / str(native),
                       chunk=256)
        assert (rec._csv_text._format_rows is not None) == native
        for row in rows:
            rec.row[:] = row
            rec.commit()
        rec.close()
        files[native] = rec.csv_path.read_bytes()
    assert files[True] == files[False]
    assert files[True] == b"time,a,b,c,d\n" + python_text(rows)


def test_a_table_written_whole_is_the_recorders_text_of_its_rows(rng, tmp_path, monkeypatch):
    """write_csv (the monolithic reference's CSV) writes the bytes the
    recorder would, in chunks that do not divide the rows, with and without
    the compiled formatter."""
    rows = np.concatenate(random_doubles(rng, (300, 3)))
    files = []
    for native in ("1", "0"):
        monkeypatch.setenv(ENV, native)
        files.append(write_csv(tmp_path / f"{native}.csv", ["t", "x[1]", "y"], rows,
                               chunk=1000).read_bytes())
    assert files[0] == files[1] == b"t,x[1],y\n" + python_text(rows)


def test_a_runs_csv_is_the_python_text_of_its_npz(fmu_dir, tmp_path):
    """The CSV written as the compiled loop runs (chunks and flushes) is
    the header and Python's text of every row of the ``.npz``."""
    res = run(fmu_dir, stop=0.5, output_interval=2e-4, out_dir=tmp_path)
    assert res.stats["loop"] == "native"
    npz = np.load(tmp_path / "result.npz")
    text = (tmp_path / "result.csv").read_bytes()
    assert len(npz["data"]) == 2501
    assert text == (",".join(npz["names"]) + "\n").encode() + python_text(npz["data"])
