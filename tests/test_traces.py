"""Trace files (the identification issue, item 1): a strict reader whose every malformed
file is one ValueError naming the file, the row and the column; a writer that round-trips."""

from __future__ import annotations

import numpy as np
import pytest

import flexjax as fj

N = 120


def _columns(n=N, dt=1e-3):
    t = np.arange(n) * dt
    return dict(t=t, u=np.sin(t), theta_l=0.1 * t, gamma_l=np.cos(t))


def _csv(path, rows, header="t,u,theta_l,gamma_l"):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def _rows(columns=None):
    c = _columns() if columns is None else columns
    return [",".join(repr(float(c[k][i])) for k in ("t", "u", "theta_l", "gamma_l"))
            for i in range(len(c["t"]))]  # fmt: skip


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_write_then_read_is_exact(tmp_path, suffix):
    c = _columns()
    trace = fj.Trace(**c, name="x")
    path = tmp_path / f"trace{suffix}"
    fj.write_trace(path, trace)
    back = fj.read_trace(path)
    for k in c:
        np.testing.assert_array_equal(getattr(back, k), c[k])  # repr floats: exact
    assert back.n == N and back.dt == pytest.approx(1e-3) and back.name == str(path)


def test_columns_in_any_order(tmp_path):
    c = {k: [float(x) for x in v] for k, v in _columns().items()}
    rows = [f"{c['gamma_l'][i]!r},{c['t'][i]!r},{c['theta_l'][i]!r},{c['u'][i]!r}"
            for i in range(N)]  # fmt: skip
    back = fj.read_trace(_csv(tmp_path / "a.csv", rows, "gamma_l,t,theta_l,u"))
    np.testing.assert_array_equal(back.u, c["u"])


def _bad_rows(kind):
    rows = _rows()
    if kind == "width":
        rows[6] = rows[6] + ",1.0"
        return rows, "row 8", None
    if kind == "text":
        cells = rows[9].split(",")
        cells[2] = "abc"
        rows[9] = ",".join(cells)
        return rows, "row 11", "theta_l"
    if kind in ("nan", "inf"):
        cells = rows[4].split(",")
        cells[3] = kind
        rows[4] = ",".join(cells)
        return rows, "row 6", "gamma_l"
    if kind == "decreasing":
        cells = rows[20].split(",")
        cells[0] = "0.0185"
        rows[20] = ",".join(cells)
        return rows, "row 22", "'t'"
    if kind == "non-uniform":
        cells = rows[50].split(",")
        cells[0] = "0.0504"
        rows[50] = ",".join(cells)
        return rows, "row 52", "'t'"
    if kind == "late start":
        shifted = _columns()
        shifted["t"] = shifted["t"] + 1.0
        return _rows(shifted), "row 2", "'t'"
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind", ["width", "text", "nan", "inf", "decreasing", "non-uniform", "late start"]
)
def test_bad_row_names_file_row_and_column(tmp_path, kind):
    rows, row, column = _bad_rows(kind)
    path = _csv(tmp_path / "bad.csv", rows)
    with pytest.raises(ValueError) as info:
        fj.read_trace(path)
    text = str(info.value)
    assert str(path) in text and row in text and "allowed" in text
    assert "\n" not in text
    if column:
        assert column in text


@pytest.mark.parametrize(
    "header, what",
    [("t,u,theta_l", "missing"), ("t,u,theta_l,gamma_l,F_e", "unknown"),
     ("t,u,theta_l,theta_l", "missing"), ("t,u,theta,gamma_l", "missing")],
)  # fmt: skip
def test_bad_header(tmp_path, header, what):
    path = _csv(tmp_path / "h.csv", ["0,0,0,0"] * N, header)
    with pytest.raises(ValueError, match=rf"{path}: row 1 \(header\): {what}"):
        fj.read_trace(path)


def test_too_few_rows_and_missing_file(tmp_path):
    path = _csv(tmp_path / "short.csv", _rows()[:99])
    with pytest.raises(ValueError, match=r"99 row\(s\).*at least 100"):
        fj.read_trace(path)
    with pytest.raises(ValueError, match="does not exist"):
        fj.read_trace(tmp_path / "nothing.csv")
    with pytest.raises(ValueError, match="is a folder"):
        fj.read_trace(tmp_path)


def test_bad_npz(tmp_path):
    c = _columns()
    np.savez(tmp_path / "a.npz", t=c["t"], u=c["u"], theta_l=c["theta_l"])
    with pytest.raises(ValueError, match=r"a\.npz: missing array\(s\) \['gamma_l'\]"):
        fj.read_trace(tmp_path / "a.npz")
    c["u"] = c["u"].copy()
    c["u"][7] = np.nan
    np.savez(tmp_path / "b.npz", **c)
    with pytest.raises(ValueError, match=r"b\.npz: row 7, column 'u'"):
        fj.read_trace(tmp_path / "b.npz")
    (tmp_path / "c.npz").write_bytes(b"PK\x03\x04not a zip")
    with pytest.raises(ValueError, match=r"c\.npz: not a readable NPZ"):
        fj.read_trace(tmp_path / "c.npz")


def test_trace_checks_its_arrays():
    c = _columns()
    c["theta_l"] = c["theta_l"][:-1]
    with pytest.raises(ValueError, match="column 'theta_l' has shape"):
        fj.Trace(**c)
