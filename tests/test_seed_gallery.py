"""Every seed figure in ``pmol reproduce``: six figures, captions with numbers, failures kept."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pmol.reports import reproduce_report
from pmol.studies.seed import (
    GALLERY,
    compare_with_seed,
    reproduce_seed,
    seed_gallery,
    write_gallery,
    write_reproduction,
)

SMALL_GRID = {
    "law": ("seed", "exact"),
    "cutoff_hz": (None, 8.0),
    "max_shift": (None,),
    "lead": (1,),
}


@pytest.fixture(scope="module")
def flown():
    rows = reproduce_seed(shapes=("step",))
    return rows, compare_with_seed(rows, grid=SMALL_GRID)


@pytest.fixture(scope="module")
def gallery(flown):
    rows, cmp = flown
    return seed_gallery(cmp, rows)


def test_six_figures_in_the_seeds_order_all_drawn(gallery):
    assert [g.figure_number for g in gallery] == [1, 2, 3, 4, 5, 6]
    assert [g.stem for g in gallery] == list(GALLERY)
    assert all(g.error is None and g.figure is not None for g in gallery), [
        g.error for g in gallery
    ]
    for g in gallery:
        assert g.caption.startswith(f"Seed Fig. {g.figure_number} ")
        json.dumps(g.as_dict())


def test_captions_carry_the_numbers(flown, gallery):
    rows, cmp = flown
    by = {g.figure_number: g for g in gallery}
    assert "Matches exactly" in by[2].caption and by[2].numbers["max_waypoint_distance_m"] == 0
    # Fig. 3 / 6: the seed's words against pmol's overshoot and RMS
    iii = {r.law: r for r in rows if r.study == "III"}
    assert by[3].numbers["rms_nolearn_m"] == iii["seed"].rms_nolearn_m
    assert f"{1000 * iii['seed'].rms_nolearn_m:.0f} mm" in by[3].caption
    assert "the seed law agrees" in by[3].caption
    # Sec. V: the seed's law makes the first overshoot larger than no learning
    assert "the seed law does not agree" in by[6].caption
    assert "the exact law agrees" in by[6].caption
    # Fig. 4: the training loop's resonant peak, against the damping the seed's data imply
    n4 = by[4].numbers
    assert n4["zeta_from_seed_peak"] == pytest.approx(0.37, abs=5e-4)
    zeta = 0.37  # pmol's training loop: its 2nd-order resonant peak
    assert n4["training_peak_db"] == pytest.approx(
        -20 * math.log10(2 * zeta * math.sqrt(1 - zeta**2)), abs=0.01
    )
    assert abs(n4["training_peak_db"] - n4["peak_db_from_seed"]) < 0.01
    assert "3 x 3 grid" in by[4].caption  # what does not match, said
    # Fig. 5: the seed's numbers and pmol's
    assert f"{cmp.seed['training_peak_per_m']:.4f}" in by[5].caption
    assert by[5].numbers["training_path_rms_m"] == cmp.segment_time[1]


def test_the_two_laws_map_s_k_alike(flown):
    """Both laws' maps from the training UAV's shift are M^-1 = G_k / G (Fig. 4's caption)."""
    _, cmp = flown
    f = np.logspace(-2, 1.5, 50)
    _, Ss = cmp.fitted["seed"].learned.filters[0].frequency_maps(f)
    _, Se = cmp.fitted["exact"].learned.filters[0].frequency_maps(f)
    np.testing.assert_allclose(Ss, Se, rtol=1e-6, atol=1e-9)


def test_a_missing_study_is_a_placeholder_not_an_error(flown, tmp_path):
    rows, cmp = flown
    only_iv = [r for r in rows if r.study == "IV"]
    items = seed_gallery(cmp, only_iv)
    failed = {g.figure_number: g.error for g in items if g.error}
    assert set(failed) == {2, 3, 6}
    assert "Sec. III was not flown" in failed[3] and "Sec. V was not flown" in failed[6]
    write_reproduction(only_iv, tmp_path / "out", comparison=cmp)
    html = (tmp_path / "out" / "report.html").read_text()
    assert html.count('class="placeholder"') == 3
    assert "Seed Fig. 6 (Tracking with both" in html  # the warning


def test_a_figure_that_fails_to_draw_never_takes_the_report(flown, tmp_path, monkeypatch):
    rows, cmp = flown
    import pmol.reports as reports

    def boom(*a, **k):
        raise RuntimeError("no Bode today")

    monkeypatch.setattr(reports, "seed_bode_figure", boom)
    items = seed_gallery(cmp, rows)
    bad = [g for g in items if g.error]
    assert [g.figure_number for g in bad] == [4] and "no Bode today" in bad[0].error
    out = tmp_path / "out"
    out.mkdir()
    write_gallery(items, out)
    (out / "reproduce.json").write_text(json.dumps([r.as_dict() for r in rows]))
    page = reproduce_report(out).render()
    assert "no Bode today" in page and page.count("<img ") == 5


def test_a_missing_figure_file_is_a_placeholder(flown, gallery, tmp_path):
    rows, _ = flown
    out = tmp_path / "out"
    out.mkdir()
    write_gallery(gallery, out)
    assert sorted(p.name for p in out.glob("*.png")) == sorted(f"{s}.png" for s in GALLERY)
    (out / "seed_fig1_loop.png").unlink()
    (out / "reproduce.json").write_text(json.dumps([r.as_dict() for r in rows]))
    page = reproduce_report(out).render()
    assert page.count("<img ") == 5 and "seed_fig1_loop.* is missing" in page


@pytest.mark.slow
def test_pmol_reproduce_shows_all_six(tmp_path, capsys):
    from pmol.cli import main

    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    said = capsys.readouterr()
    assert "the seed's figures: 6 of 6 drawn" in said.out and "not drawn" not in said.err
    html = (out / "report.html").read_text()
    caps = [c for c in html.split("<figcaption>")[1:] if c.startswith("Seed Fig. ")]
    assert [int(c.split()[2]) for c in caps] == [1, 2, 3, 4, 5, 6]
    index = json.loads((out / "seed_gallery.json").read_text())["figures"]
    assert all((out / it["file"]).exists() and it["error"] is None for it in index)
    md = (out / "reproduce.md").read_text()
    assert md.count("![Seed Fig. ") == 6
