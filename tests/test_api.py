"""The package's public surface: lazy names resolve, and docs exist for them."""

from __future__ import annotations

import inspect

import pytest

import pmol


@pytest.mark.parametrize("name", [n for n in pmol.__all__ if n != "__version__"])
def test_every_public_name_resolves_and_is_documented(name):
    obj = getattr(pmol, name)
    doc = inspect.getdoc(obj)
    assert doc and len(doc.split()) >= 5, f"{name} needs a docstring"


def test_unknown_names_raise_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        pmol.nonsense  # noqa: B018


def test_a_model_file_that_does_not_parse_is_a_clear_error(tmp_path, capsys):
    from pmol.cli import main

    bad = tmp_path / "m.toml"
    bad.write_text("[vehicles.A]\nx = { num = [1.0], den = [1.0, 1.0] \n")
    route = tmp_path / "r.toml"
    route.write_text("dt = 0.01\n[reference]\nwaypoints = [[0,0,0],[1,0,0]]\n")
    rec = tmp_path / "rec.csv"
    rec.write_text(
        "t,ref_x,ref_y,ref_z,setpoint_x,setpoint_y,setpoint_z,pos_x,pos_y,pos_z\n"
        "0,0,0,0,0,0,0,0,0,0\n0.01,0,0,0,0,0,0,0,0,0\n"
    )
    out = tmp_path / "s.csv"
    code = main(
        [
            "learn",
            "--from",
            str(rec),
            "--models",
            str(bad),
            "--target",
            "A",
            "--route",
            str(route),
            "--out",
            str(out),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "m.toml: expected a valid TOML file" in err and err.count("\n") == 1
    assert not out.exists()
