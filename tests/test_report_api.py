"""The Python API the docs show: from_control / to_control, and the docs' complete example."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pmol.errors import InputError, ModelError
from pmol.models import VehicleModel

from conftest import COUPLED, SEED_A

control = pytest.importorskip("control")
DT = 0.01
F = np.logspace(-2, 1.5, 40)


def _tf(e: dict):
    return control.tf(e["num"], e["den"])


def test_from_control_per_axis_equals_the_table_model():
    want = VehicleModel.from_table("C", COUPLED, DT)
    axes = {a: _tf(COUPLED[a]) for a in "xyz"}
    axes.update({k: _tf(v) for k, v in COUPLED["coupling"].items()})
    got = VehicleModel.from_control("C", axes, DT)
    np.testing.assert_allclose(got.frequency_response(F), want.frequency_response(F), atol=1e-12)
    # SISO state-space entries and a list of three work the same
    ss = {a: control.ss(_tf(SEED_A[a])) for a in "xyz"}
    a1 = VehicleModel.from_control("A", ss, DT)
    a2 = VehicleModel.from_control("A", [_tf(SEED_A[a]) for a in "xyz"], DT)
    a0 = VehicleModel.from_table("A", SEED_A, DT)
    for m in (a1, a2):
        np.testing.assert_allclose(m.frequency_response(F), a0.frequency_response(F), atol=1e-12)
        assert m.to_table()["x"]["num"] == pytest.approx([16.0])  # no 1e-15 s residue


def test_to_control_round_trips():
    m = VehicleModel.from_table("C", COUPLED, DT)
    ss = m.to_control()
    assert (ss.ninputs, ss.noutputs) == (3, 3) and ss.isctime()
    assert ss.input_labels == ["sp_x", "sp_y", "sp_z"]
    back = VehicleModel.from_control("C2", ss, DT)
    np.testing.assert_allclose(back.frequency_response(F), m.frequency_response(F), atol=1e-12)
    tf = m.to_control(form="tf")
    back_tf = VehicleModel.from_control("C3", tf, DT)
    np.testing.assert_allclose(back_tf.frequency_response(F), m.frequency_response(F), atol=1e-10)
    d = m.to_control(discrete=True)
    assert d.dt == DT
    z = np.exp(2j * np.pi * F * DT)
    resp = np.stack([d(zk) for zk in z])
    np.testing.assert_allclose(resp, m.discrete.freqresp(F), atol=1e-12)


def test_one_siso_system_is_the_loop_of_every_axis():
    """A SISO system given for a vehicle applies to every axis (issue 17): the model is the
    one of the same system given per axis, and a discrete one is still refused."""
    P = _tf(SEED_A["x"])
    one = VehicleModel.from_control("A", P, DT)
    each = VehicleModel.from_control("A", {"x": P, "y": P, "z": P}, DT)
    np.testing.assert_array_equal(one.frequency_response(F), each.frequency_response(F))
    with pytest.raises(ModelError, match="continuous-time"):
        VehicleModel.from_control("A", control.c2d(P, DT), DT)


def test_from_control_refuses_what_it_cannot_use():
    P = _tf(SEED_A["x"])
    with pytest.raises(ModelError, match="continuous-time"):
        VehicleModel.from_control("A", {"x": P, "y": P, "z": control.c2d(P, DT)}, DT)
    with pytest.raises(InputError, match=r"vehicles\.A\.w"):
        VehicleModel.from_control("A", {"x": P, "y": P, "z": P, "w": P}, DT)
    with pytest.raises(InputError, match=r"vehicles\.A\.z"):
        VehicleModel.from_control("A", {"x": P, "y": P}, DT)
    with pytest.raises(InputError, match="three SISO systems"):
        VehicleModel.from_control("A", [P, P], DT)
    with pytest.raises(InputError, match=r"vehicles\.A\.z"):
        VehicleModel.from_control("A", {"x": P, "y": P, "z": control.append(P, P)}, DT)


def test_docs_complete_python_example_runs(tmp_path, monkeypatch):
    """The complete example of the docs' Python page (it was the README's ``## Python API``;
    the README's own ten lines run in tests/test_examples.py)."""
    pytest.importorskip("pandas")
    page = (Path(__file__).resolve().parents[1] / "docs" / "python.md").read_text()
    section = page.split("## A complete example", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(code, "docs/python.md", "exec"), ns)  # noqa: S102 - the page's own example
    assert (tmp_path / "python-api-out" / "report.html").exists()
    assert (tmp_path / "python-api-bode.png").stat().st_size > 10_000
    assert ns["result"].improvement < 0.02  # under 2 % of the error without learning
    assert list(ns["frame"].columns[:4]) == ["t", "target_ref_x", "target_ref_y", "target_ref_z"]
