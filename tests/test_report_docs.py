"""The docs: the tutorial notebook executes, the scenario reference covers the parser."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_tutorial_notebook_executes(tmp_path):
    nbformat = pytest.importorskip("nbformat", reason='needs the "docs" extra')
    nbclient = pytest.importorskip("nbclient", reason='needs the "docs" extra')
    pytest.importorskip("ipykernel", reason='needs the "docs" extra')
    pytest.importorskip("pandas")
    nb = nbformat.read(ROOT / "docs" / "tutorial.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outs if o.get("output_type") == "stream")
    assert "RMS error from t_1 with the shift" in text and "report.html" in text
    assert (tmp_path / "tutorial-out" / "report.html").exists()


def test_scenario_reference_lists_every_table_the_parser_checks():
    sys.path.insert(0, str(ROOT / "docs"))
    from scenario_reference import scenario_reference, schema_keys

    keys = schema_keys()
    for table in ("scenario", "reference", "sources", "learning", "limits", "truth"):
        assert table in keys
    page = scenario_reference(ROOT / "docs" / "scenarios.md")
    for k in keys["learning"]:
        assert f"| `{k}` |" in page
    assert "`norm-optimal`" in page and "`minjerk`" in page
