"""The seed's own figure data: the coordinate tables inside its LaTeX (pgfplots) figures.

The seed's source (``DSCC2019LearningFinal.txt``: the paper's ``.tex`` with its
``figure/*.tex`` files appended, each after a ``%% file: NAME`` line) draws two
figures with pgfplots, and their ``\\addplot3 ... table[row sep=crcr] {...}``
blocks hold the numbers the seed plotted:

* Fig. 2 (``figure/Reference2.tex``, Sec. III): the training and target references
  of the heterogeneous-scenario study, and their start and end points;
* Fig. 5 (``figure/DifferentModel.tex``, Sec. IV): the references and the flown
  paths of the training UAV and of the target UAV learning from it.

The other result figures (Figs. 3, 4 and 6) are images the source does not
contain. :func:`parse_seed_figures` extracts the tables; the result ships as
``pmol/studies/data/seed_figures.json`` (see the README beside it) and is read
with :func:`load_seed_figures`.
"""

from __future__ import annotations

import json
import re
from importlib import resources
from typing import Any

#: ``figure/*.tex`` stem -> (figure number in the paper, section, what it shows).
FIGURES = {
    "Reference2": (2, "III", "References for the training UAV and the target UAV"),
    "DifferentModel": (
        5,
        "IV",
        "Trajectory tracking of the training and the target UAVs with different dynamics",
    ),
}

_FILE = re.compile(r"^%% file: (.+)$", re.M)
_PLOT = re.compile(
    r"\\addplot3\s*(\[[^\]]*\])?\s*table\s*\[[^\]]*\]\s*\{%?(.*?)\};\s*\\addlegendentry\{([^}]*)\}",
    re.S,
)


def _rows(body: str) -> list[list[float]]:
    out = []
    for row in body.split("\\\\"):
        cells = row.split()
        if len(cells) != 3:
            continue
        try:
            out.append([float(c) for c in cells])
        except ValueError:  # the "x y z" header of a marks table
            continue
    return out


def parse_seed_figures(text: str) -> dict[str, Any]:
    """Every ``\\addplot3`` table of the seed's figure files, keyed by figure stem.

    Returns ``{stem: {"figure", "section", "title", "file", "series": [{"legend",
    "style", "points"}]}}`` with ``points`` a list of ``[x, y, z]`` in m.
    """
    marks = list(_FILE.finditer(text))
    out: dict[str, Any] = {}
    for k, m in enumerate(marks):
        name = m.group(1).strip()
        stem = name.rsplit("/", 1)[-1].removesuffix(".tex")
        if stem not in FIGURES:
            continue
        end = marks[k + 1].start() if k + 1 < len(marks) else len(text)
        body = text[m.end() : end]
        series = [
            {
                "legend": p.group(3).strip(),
                "style": (p.group(1) or "").strip("[] "),
                "points": _rows(p.group(2)),
            }
            for p in _PLOT.finditer(body)
        ]
        num, sec, title = FIGURES[stem]
        out[stem] = {
            "figure": num,
            "section": sec,
            "title": title,
            "file": name,
            "series": series,
        }
    return out


def load_seed_figures() -> dict[str, Any]:
    """The packaged seed figure data (``seed_figures.json``)."""
    data = resources.files("pmol.studies").joinpath("data/seed_figures.json").read_text()
    return json.loads(data)["figures"]
