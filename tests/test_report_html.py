"""The report builder: the Report API, and pages built from an output folder's files alone."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.errors import InputError
from pmol.reports import Report, build_report, derived_checks, figure_data_uri, format_number

from conftest import SEED_A, SEED_B

PNG_1PX = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg=="
)


def test_report_escapes_text_and_embeds_figures(tmp_path):
    (tmp_path / "f.png").write_bytes(PNG_1PX)
    rep = Report("A <b>title</b>", question="Is 1 < 2?")
    rep.headline([("rms", 0.012345678), ("n", 3)])
    rep.warnings(["shift > 5 m & chattering"])
    sec = rep.section("Results")
    sec.table(["a", "b"], [[1, 2.5e-14], ["<x>", None]])
    sec.figure(tmp_path / "f.png", "a figure")
    html = rep.render()
    assert "<b>title</b>" not in html and "A &lt;b&gt;title&lt;/b&gt;" in html
    assert "shift &gt; 5 m &amp; chattering" in html
    assert "Is 1 &lt; 2?" in html
    assert "0.01235" in html and "2.5e-14" in html and "&lt;x&gt;" in html
    uri = "data:image/png;base64," + base64.b64encode(PNG_1PX).decode()
    assert f'src="{uri}"' in html
    assert "<script" not in html and "http" not in html.split("<style>")[0]
    # an empty warning list says so
    assert "No warnings." in Report("t").warnings([]).render()
    # two sections of the same title get distinct anchors
    r2 = Report("t")
    assert r2.section("A b").id != r2.section("A b").id


def test_figure_data_uri_and_numbers(tmp_path):
    svg = tmp_path / "f.svg"
    svg.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="4" height="4"/>')
    assert figure_data_uri(svg).startswith("data:image/svg+xml;base64,")
    (tmp_path / "f.pdf").write_bytes(b"%PDF")
    with pytest.raises(ValueError, match="PNG, SVG or JPEG"):
        figure_data_uri(tmp_path / "f.pdf")
    assert format_number(float("nan")) == "n/a" and format_number(None) == "-"
    assert format_number(True) == "yes" and format_number(1234567.0) == "1.235e+06"


def test_derived_checks_state_what_the_numbers_imply():
    m = {
        "warnings": [],
        "convergence": {"value": 1.15, "holds": False, "bound": 1.0, "peak_hz": 0.7},
        "target": {
            "preview": [{"source": "source0", "preview_needed": 60, "preview_available": 1}]
        },
        "limits": {"solver": {"status": "solved inaccurate"}},
    }
    w = derived_checks(m)
    assert any("1.15" in x and "fails" in x for x in w)
    assert any("60 samples of preview" in x for x in w)
    assert any("solved inaccurate" in x for x in w)
    # nothing said twice when the run already warned
    m["warnings"] = ["convergence fails", "preview short", "QP solved inaccurate"]
    assert derived_checks(m) == []


def test_resonance_flag_uses_the_identifications_peak_criterion():
    from pmol.identification import resonances_outside_band

    # P = wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta = 0.2: peak 1 / (2 zeta sqrt(1 - zeta^2))
    zeta, wn = 0.2, 2 * np.pi * 1.0
    num, den = [wn**2], [1.0, 2 * zeta * wn, wn**2]
    peak_db = 20 * np.log10(1 / (2 * zeta * np.sqrt(1 - zeta**2)))
    f_peak = np.sqrt(1 - 2 * zeta**2)  # Hz
    [(f, db)] = resonances_outside_band(num, den, (0.05, 0.5), 5.0)
    assert db == pytest.approx(peak_db, abs=0.01) and f == pytest.approx(f_peak, rel=0.01)
    assert resonances_outside_band(num, den, (0.05, 2.0), 5.0) == []  # inside the band
    well_damped = [1.0, 2 * 0.8 * wn, wn**2]  # no peak above 6 dB
    assert resonances_outside_band(num, well_damped, (0.05, 0.5), 5.0) == []


def _scenario(tmp_path):
    data = {
        "name": "small",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5]],
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {"A": SEED_A, "B": SEED_B},
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4, 0, 0], "lead": 1}],
        "learning": {"law": "seed"},
        "limits": {"max_shift": 2.0},
    }
    p = tmp_path / "sc.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def test_run_report_from_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(_scenario(tmp_path)), "--out", str(out), "--format", "svg"]) == 0
    capsys.readouterr()
    m = json.loads((out / "metrics.json").read_text())
    html = (out / "report.html").read_text()
    # the headline numbers are the metrics' own
    t = m["target"]
    assert f"{1000 * t['rms_error_without_learning_m']:.3g} mm" in html
    assert f"{1000 * t['rms_error_m']:.3g} mm" in html
    # the seed law does not converge here (1.15 > 1): the report says so even if the run did not
    assert m["convergence"]["holds"] is False
    assert "the seed&#x27;s condition fails" in html or "convergence" in " ".join(m["warnings"])
    # figures are the SVGs written beside it, embedded
    for stem in ("routes", "timeseries", "bode", "convergence"):
        assert (out / f"{stem}.svg").exists() and not (out / f"{stem}.png").exists()
    assert html.count("data:image/svg+xml;base64,") == 4
    # per-axis table agrees with series.csv (independent recomputation)
    d = np.loadtxt(out / "series.csv", delimiter=",", skiprows=1)
    names = (out / "series.csv").read_text().splitlines()[0].split(",")
    e = d[:, names.index("target_ref_y")] - d[:, names.index("target_pos_y")]
    assert f"{np.sqrt(np.mean(e**2)):.4g}" in html
    # rebuilding from the files gives the same page (except the build time)
    rebuilt = build_report(out).render()
    assert [ln for ln in rebuilt.splitlines() if "built " not in ln] == [
        ln for ln in html.splitlines() if "built " not in ln
    ]


def test_pdf_figures_get_a_png_for_the_report(tmp_path):
    from matplotlib.figure import Figure

    from pmol.reports import figure_files, save_figures

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    paths = save_figures({"small": fig}, tmp_path, fmt="pdf")
    assert [p.name for p in paths] == ["small.pdf", "small.png"]
    assert (tmp_path / "small.pdf").read_bytes()[:4] == b"%PDF"
    assert figure_files(tmp_path) == {"small": tmp_path / "small.png"}  # what a report embeds
    with pytest.raises(InputError, match="--format"):
        save_figures({"small": fig}, tmp_path, fmt="eps")


def test_report_command_refuses_what_it_cannot_read(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "metrics.json" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing")]) == 2
    with pytest.raises(InputError):
        build_report(_scenario(tmp_path))  # a scenario, not an identified model file


def test_learn_report(tmp_path, capsys):
    run = tmp_path / "run"
    sc = _scenario(tmp_path)
    assert main(["run", str(sc), "--out", str(run), "--records", "--no-figures"]) == 0
    shift = tmp_path / "shift.csv"
    argv = ["learn", "--from", str(run / "records" / "source0.csv"), "--models", str(sc)]
    argv += ["--target", "B", "--route", str(sc), "--out", str(shift), "--weights", "1"]
    assert main(argv) == 0
    capsys.readouterr()
    meta = json.loads(shift.with_suffix(".json").read_text())
    np.testing.assert_allclose(meta["records"][0]["scale"], [2.0, 0.5, 0.5], rtol=1e-9)
    html = shift.with_suffix(".html").read_text()
    assert "Learned shift for B" in html and "data:image/png;base64," in html
    assert f"{meta['predicted_rms_with_m']:.4g} m" in html
