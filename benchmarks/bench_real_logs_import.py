"""Import every shared real flight log; write ``benchmarks/results/real-logs/import.md``.

Run ``python benchmarks/bench_real_logs_import.py [--shared DIR] [--repeat 3]``. For
each log in ``shared/data/px4`` and ``shared/data/ardupilot`` it imports with the
defaults of ``pmol import`` and tabulates: format, firmware, duration, rate of the
setpoint and position streams, the setpoint source chosen, the segments kept (mode,
axes, span), the samples dropped per reason, the gaps and warnings, and the import
time (median of ``--repeat`` runs). Reads ``shared/data`` only.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

from pmol.io.logs import LogImportWarning, import_log

HERE = Path(__file__).resolve().parent
OUT = HERE / "results" / "real-logs"


def shared_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    repo = HERE.parent
    for c in (repo.parent / "shared" / "data", repo / "shared" / "data"):
        if c.is_dir():
            return c
    sys.exit("shared/data not found: pass --shared DIR")


def row(path: Path, repeat: int) -> dict:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LogImportWarning)
            out = import_log(path)
        times.append(time.perf_counter() - t0)
    rec, rep = out.flight, out.report
    segs = [s for s in rec.segments() if s.n_samples >= 20]
    short = len(rec.segments()) - len(segs)
    kept = {ax: d["kept"] for ax, d in rep.drops.items()}
    why = {}
    for d in rep.drops.values():
        for k, v in d.items():
            if k != "kept":
                why[k] = max(why.get(k, 0), v)
    return {
        "log": path.name,
        "format": rep.format,
        "firmware": rep.firmware,
        "duration_s": round(rec.duration, 1),
        "dt_s": rec.dt,
        "samples": rec.n_samples,
        "setpoint": " + ".join(
            f"{s.name} {s.rate:.3g} Hz" for s in rep.streams if s.role == "setpoint"
        ),
        "position": " + ".join(
            f"{s.name} {s.rate:.3g} Hz" for s in rep.streams if s.role == "position"
        ),
        "chosen": rep.setpoint_choice.split(":")[0].split(" (")[0]
        + "".join(
            f"; not used: {s.name} {s.rate:.3g} Hz" for s in rep.streams if s.role == "not used"
        ),
        "modes": ", ".join(f"{m.name} {m.start:.1f}-{m.end:.1f}" for m in rep.modes),
        "segments": [
            f"{s.mode_name} {''.join(s.axes)} {s.t_start:.1f}-{s.t_end:.1f} s" for s in segs
        ],
        "short_segments": short,
        "kept": kept,
        "dropped_by_reason": why,
        "gaps": len(rep.gaps),
        "longest_gap_s": round(max((g.length for g in rep.gaps), default=0.0), 2),
        "warnings": list(rep.warnings),
        "import_s": statistics.median(times),
    }


def markdown(rows: list[dict]) -> str:
    lines = [
        "# Real logs: import",
        "",
        "Made by `python benchmarks/bench_real_logs_import.py` (defaults of `pmol import`: "
        "grid at the position rate, gaps marked, nothing held or interpolated across them). "
        "Segments: runs where the position loop tracked a position setpoint, of at least 20 "
        "samples (shorter runs counted apart). Dropped: samples of the most affected axis "
        "carrying each reason (reasons overlap). Import time: median of the runs, this machine.",
        "",
        "| log | format | firmware | duration | dt, samples | setpoint (rate) | position (rate) "
        "| segments kept (mode, axes, span) | kept x/y/z | dropped by reason | gaps (longest) "
        "| warnings | import |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        segs = "<br>".join(r["segments"]) or "none"
        if r["short_segments"]:
            segs += f"<br>(+{r['short_segments']} shorter)"
        why = ", ".join(f"{k} {v}" for k, v in r["dropped_by_reason"].items())
        kept = "/".join(str(r["kept"][a]) for a in "xyz")
        warn = "<br>".join(w.replace("|", "/") for w in r["warnings"]) or "-"
        lines.append(
            f"| {r['log']} | {r['format']} | {r['firmware']} | {r['duration_s']} s "
            f"| {r['dt_s']:g} s, {r['samples']} | {r['setpoint']} (chosen: {r['chosen']}) "
            f"| {r['position']} | {segs} | {kept} | {why} | {r['gaps']} ({r['longest_gap_s']} s) "
            f"| {warn} | {r['import_s']:.2f} s |"
        )
    lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=None, help="the shared/data folder")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    data = shared_dir(args.shared)
    logs = sorted((data / "px4").glob("*.ulg")) + sorted((data / "ardupilot").glob("*.bin"))
    rows = [row(p, args.repeat) for p in logs]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "import.md").write_text(markdown(rows))
    (OUT / "import.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
