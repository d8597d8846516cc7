"""report.html in a real browser: headless Chromium (Debian's) driven by Playwright.

For a run, an identification (a real PX4 log) and ``pmol reproduce`` (its step
studies, with all six of the seed's figures), the page is loaded from disk with
the network off; the test checks the DOM (tables, headline, warnings), that every
image decoded (``naturalWidth > 0``), that nothing was fetched and nothing logged
an error, that the page reflows on a phone-sized viewport (no sideways scrolling
of the page itself) and that the print style hides the navigation. A full-page
screenshot is kept in the test's temp directory.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pmol.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium package")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    sync = pytest.importorskip("playwright.sync_api", reason="needs the playwright package")
    profile = tmp_path_factory.mktemp("chromium-profile")  # a fresh --user-data-dir
    with sync.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(profile),
            executable_path=CHROMIUM,
            headless=True,
            args=FLAGS,
            offline=True,
            viewport={"width": 1200, "height": 900},
        )
        yield ctx
        ctx.close()


def _check_page(ctx, html: Path, shot: Path, min_tables: int, min_images: int) -> dict:
    page = ctx.new_page()
    errors, requests = [], []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(html.resolve().as_uri(), wait_until="load")
    dom = page.evaluate(
        """() => ({
        tables: document.querySelectorAll('table').length,
        rows: document.querySelectorAll('tbody tr').length,
        images: [...document.images].map(i => [i.complete, i.naturalWidth, i.naturalHeight]),
        title: document.querySelector('h1').textContent,
        question: document.querySelector('p.question')?.textContent || '',
        warnings: document.getElementById('warnings')?.textContent || '',
        scripts: document.scripts.length,
        external: [...document.querySelectorAll('[src],link[href]')]
            .map(e => e.getAttribute('src') || e.getAttribute('href'))
            .filter(u => !u.startsWith('data:')),
    })"""
    )
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000
    # the page itself was the only request: figures embedded, no CDN, no script
    assert [u for u in requests if not u.startswith("data:")] == [html.resolve().as_uri()]
    assert dom["external"] == [] and dom["scripts"] == 0
    assert errors == []
    assert dom["tables"] >= min_tables and dom["rows"] > 0
    assert len(dom["images"]) >= min_images
    assert all(c and w > 0 and h > 0 for c, w, h in dom["images"]), dom["images"]
    assert dom["question"].startswith("Question.")
    # a phone: the page reflows (wide tables scroll inside their own box)
    page.set_viewport_size({"width": 390, "height": 844})
    over = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert over <= 1
    page.screenshot(path=str(shot.with_name(shot.stem + "-phone.png")))
    # print: no navigation, figures kept whole
    page.emulate_media(media="print")
    nav = page.evaluate(
        "(() => { const n = document.querySelector('nav.toc');"
        " return n ? getComputedStyle(n).display : 'none'; })()"
    )
    assert nav == "none"
    page.close()
    return dom


def test_run_report_in_chromium(browser, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    capsys.readouterr()
    dom = _check_page(browser, out / "report.html", tmp_path / "run.png", 4, 4)
    assert "seed-unified" in dom["title"]
    # the report is rebuilt from the files alone, with the same content
    before = (out / "report.html").read_text()
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    after = (out / "report.html").read_text()
    strip = [line for line in before.splitlines() if "built " not in line]
    assert strip == [line for line in after.splitlines() if "built " not in line]


def test_identification_report_in_chromium(browser, shared_data, tmp_path, capsys):
    pytest.importorskip("pyulog", reason='needs the "logs" extra')
    log = shared_data / "px4" / "sample_px4_events.ulg"
    model = tmp_path / "px4.toml"
    argv = [
        "identify",
        str(log),
        "--setpoint-topic",
        "vehicle_local_position_setpoint",
        "--axes",
        "z",
        "--window",
        "16.004",
        "25.81",
        "--out",
        str(model),
    ]
    assert main(argv) == 0
    capsys.readouterr()
    dom = _check_page(browser, tmp_path / "px4.html", tmp_path / "identify.png", 2, 1)
    # the fitted z loop has a gain peak outside its trusted band: said plainly, as the
    # model file says it
    from pmol.validate import tomllib

    meta = tomllib.loads(model.read_text())["vehicles"]["sample_px4_events"]["identification"]
    said = [w for w in meta["z"]["warnings"] if "outside the trusted band" in w]
    assert said and said[0][:60] in dom["warnings"]


def test_reproduce_report_in_chromium(browser, tmp_path):
    from pmol.studies.seed import GALLERY, compare_with_seed, reproduce_seed, write_reproduction

    # the six step runs of the twelve and four settings of the search keep the test short
    rows = reproduce_seed(shapes=("step",))
    grid = {"law": ("seed", "exact"), "cutoff_hz": (None, 8.0), "max_shift": (None,), "lead": (1,)}
    cmp = compare_with_seed(rows, grid=grid)
    out = tmp_path / "reproduce"
    write_reproduction(rows, out, comparison=cmp)
    assert all((out / f"{stem}.png").exists() for stem in GALLERY)
    dom = _check_page(browser, out / "report.html", tmp_path / "reproduce.png", 3, 6)
    assert "Sec. IV, Fig. 5, target overshoot" in dom["warnings"]  # not reproduced: said so
    # every seed figure is there, decoded, with its caption, in the seed's order
    page = browser.new_page()
    page.goto((out / "report.html").resolve().as_uri(), wait_until="load")
    figs = page.evaluate(
        """() => [...document.querySelectorAll('figure')].map(f => {
            const i = f.querySelector('img');
            return [i.naturalWidth, (f.querySelector('figcaption') || {}).textContent || ''];
        })"""
    )
    placeholders = page.evaluate("document.querySelectorAll('.placeholder').length")
    page.close()
    seed = [cap for w, cap in figs if cap.startswith("Seed Fig. ")]
    assert [int(c.split()[2]) for c in seed] == [1, 2, 3, 4, 5, 6]
    assert all(w > 0 for w, _ in figs) and placeholders == 0
    assert "pmol's training loop peaks at" in seed[3] and "RMS distance" in seed[4]
    # the study reports it links to exist and load too
    _check_page(browser, out / "IV-step-exact" / "report.html", tmp_path / "iv.png", 4, 4)
