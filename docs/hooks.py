"""MkDocs hook: the scenario reference page, generated from pmol's schema at build time.

The page (``scenario.md``) lists every table of the scenario format with its keys,
read from the parser itself (:data:`pmol.scenario.KEYS` when the schema
exports it, else the key sets its validation calls check), the allowed values of
every choice (:mod:`pmol.scenario` when present) and the meaning of each
key as the annotated format of ``docs/scenarios.md`` states it. Nothing is written into ``docs/``.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))

from scenario_reference import scenario_reference  # noqa: E402


def on_files(files, config):
    from mkdocs.structure.files import File

    page = scenario_reference(ROOT / "docs" / "scenarios.md")
    files.append(File.generated(config, "scenario.md", content=page))
    return files
