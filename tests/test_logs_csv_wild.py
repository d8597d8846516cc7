"""CSV as found in the wild: quoted cells, vector cells (``--map pos_x=p[0]``), jittered
time stamps, any column order; malformed files are one line and exit 2."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.io import ImportOptions, import_log
from pmol.io.logs import import_csv

MAP = "t=stamp,pos_x=p[0],pos_y=p[1],pos_z=p[2],setpoint_x=sp[0],setpoint_y=sp[1],setpoint_z=sp[2]"


def flight(n=3000, dt=0.01, jitter=0.0, seed=0):
    """A take-off, a hover, a circle at 1 m; times with uniform jitter (s)."""
    rng = np.random.default_rng(seed)
    t = dt * np.arange(n) + rng.uniform(-jitter, jitter, n)
    t[0] = 0.0
    w = 2 * np.pi / 8.0
    sp = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones(n)])
    pos = np.column_stack([np.cos(w * (t - 0.3)), np.sin(w * (t - 0.3)), np.ones(n) + 0.01])
    return t, sp, pos


def write_wild(path, t, sp, pos, *, vector=True, quote=True, order=None):
    """Columns shuffled, every cell quoted, vectors as ``"[x, y, z]"``."""
    q = '"' if quote else ""
    if vector:
        cols = {
            "note": ['"ok, fine"'] * t.size,
            "p": [f'"[{a:.6f}, {b:.6f}, {c:.6f}]"' for a, b, c in pos],
            "stamp": [f"{q}{v:.6f}{q}" for v in t],
            "sp": [f'"({a:.6f} {b:.6f} {c:.6f})"' for a, b, c in sp],
        }
    else:
        cols = {"stamp": [f"{q}{v:.6f}{q}" for v in t]}
        for k, a in enumerate("xyz"):
            cols[f"px{a}"] = [f"{q}{v:.6f}{q}" for v in pos[:, k]]
            cols[f"sx{a}"] = [f"{q}{v:.6f}{q}" for v in sp[:, k]]
    names = order or list(cols)
    with open(path, "w") as fh:
        fh.write(",".join(f'"{n}"' if quote else n for n in names) + "\n")
        for i in range(t.size):
            fh.write(",".join(cols[n][i] for n in names) + "\n")


def test_vector_and_quoted_cells_in_any_order(tmp_path):
    t, sp, pos = flight()
    path = tmp_path / "wild.csv"
    write_wild(path, t, sp, pos, order=["sp", "note", "stamp", "p"])
    out = import_csv(path, ImportOptions(columns=MAP, flying_window=False))
    rec = out.flight
    np.testing.assert_allclose(rec.pos, pos[: rec.n_samples], atol=1e-6)
    np.testing.assert_allclose(rec.setpoint, sp[: rec.n_samples], atol=1e-6)
    assert "timing" not in out.report.notes  # regular stamps: nothing to say
    assert out.report.fields["x"]["position"].endswith("p[0]")


def test_jittered_times_are_resampled_and_said(tmp_path):
    t, sp, pos = flight(jitter=0.003)
    path = tmp_path / "jitter.csv"
    write_wild(path, t, sp, pos)
    out = import_log(path, ImportOptions(columns=MAP, flying_window=False))
    rec, rep = out.flight, out.report
    assert np.allclose(np.diff(rec.t), rec.dt)  # a regular grid
    assert rec.dt == pytest.approx(0.01, rel=0.02)
    assert "irregular time stamps" in rep.notes["timing"] and "regular grid" in rep.notes["timing"]
    assert "timing" in rep.summary()
    # the positions: the source's, interpolated on the grid (1 cm)
    want = np.column_stack([np.interp(rec.t, t, pos[:, k]) for k in range(3)])
    kept = rec.kept.all(axis=1)
    assert np.abs(rec.pos - want)[kept].max() < 0.01


def test_scalar_columns_quoted_and_shuffled(tmp_path, capsys):
    t, sp, pos = flight()
    path = tmp_path / "flat.csv"
    write_wild(
        path, t, sp, pos, vector=False, order=["pxz", "sxy", "stamp", "sxx", "pxx", "sxz", "pxy"]
    )
    cmap = "t=stamp,pos_x=pxx,pos_y=pxy,pos_z=pxz,setpoint_x=sxx,setpoint_y=sxy,setpoint_z=sxz"
    out = tmp_path / "r.csv"
    assert main(["import", str(path), "--map", cmap, "--no-window", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    "cmap, text, match",
    [
        # an element the vector does not have
        (
            MAP.replace("p[2]", "p[3]"),
            None,
            r"line 2, column 'p': expected a vector with an element 3",
        ),
        # a vector cell mapped whole
        (MAP.replace("p[0]", "p"), None, r"column 'p': expected a number \(a vector cell"),
        # no axis with both a setpoint and a position
        (
            "t=stamp,pos_x=p[0],setpoint_y=sp[1]",
            None,
            "setpoint_A and pos_A columns for at least one axis",
        ),
        # a column that is not there
        (MAP.replace("sp[0]", "q[0]"), None, "a column 'q' in the file"),
        # text in a number column
        (
            MAP,
            'stamp,p,sp\n0,"[1,2,3]","[1,2,3]"\nlater,"[1,2,3]","[1,2,3]"\n',
            "line 3, column 'stamp': expected a number",
        ),
    ],
)
def test_malformed_files_are_one_line(tmp_path, cmap, text, match):
    path = tmp_path / "bad.csv"
    if text is None:
        t, sp, pos = flight(n=50)
        write_wild(path, t, sp, pos)
    else:
        path.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        import_csv(path, ImportOptions(columns=cmap))
    assert "\n" not in str(e.value)
