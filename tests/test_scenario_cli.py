"""Scenario files and the command line: end-to-end runs and every bad-input case."""

from __future__ import annotations

import argparse
import copy
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.errors import InputError
from pmol.scenario import builtin_names, builtin_text, load_builtin, parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.validate import tomllib

SECOND = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
FAST = {"num": [36.0], "den": [1.0, 7.2, 36.0]}


def example() -> dict:
    """The issue's example scenario, shortened."""
    return {
        "name": "example",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0]],
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {
            "A": {"x": SECOND, "y": SECOND, "z": SECOND},
            "B": {"x": FAST, "y": FAST, "z": FAST},
        },
        "target": {"vehicle": "B"},
        "sources": [
            {
                "vehicle": "A",
                "scale": [2.0, 0.5, 0.5],
                "start": [4.0, 0.0, 0.0],
                "lead": 1,
                "weight": 1.0,
            }
        ],
        "learning": {"law": "exact", "robust_filter": {"kind": "auto"}},
        "limits": {"max_shift": 5.0},
        "truth": {"noise_std": 0.0, "seed": 0},
    }


def _write(tmp_path: Path, data: dict, name="sc.toml") -> Path:
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


def test_run_writes_files_with_the_documented_content(tmp_path, capsys):
    sc_path = _write(tmp_path, example())
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "target, exact law" in printed and "convergence quantity" in printed
    m = json.loads((out / "metrics.json").read_text())
    for key in ("dt", "samples"):
        assert key in m
    t = m["target"]
    assert t["rms_error_m"] < 1e-9 < t["rms_error_without_learning_m"]
    assert t["max_error_m"] < 1e-9
    assert m["convergence"]["holds"] is True and m["convergence"]["value"] < 1e-6
    assert m["sources"][0]["rms_error_m"] > 0.05
    with open(out / "series.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "t" and len(rows) - 1 == m["samples"] == 251
    for grp in (
        "target_ref",
        "target_pos",
        "target_pos_nolearn",
        "target_shift",
        "source0_ref",
        "source0_pos",
        "source0_shift",
    ):
        for ax in "xyz":
            assert f"{grp}_{ax}" in header
    data = np.array(rows[1:], dtype=float)
    col = {h: data[:, i] for i, h in enumerate(header)}
    # absolute coordinates: the source flies start + Lambda (r - w0)
    np.testing.assert_allclose(col["source0_ref_x"], 4.0 + 2.0 * col["target_ref_x"])
    # the metrics agree with the series (RMS of the 3-D norm over all samples)
    e = np.stack([col[f"target_ref_{a}"] - col[f"target_pos_nolearn_{a}"] for a in "xyz"], 1)
    assert np.isclose(np.sqrt(np.mean((e**2).sum(1))), t["rms_error_without_learning_m"])
    for fig in ("routes", "timeseries", "bode", "convergence"):
        assert (out / f"{fig}.png").stat().st_size > 10_000


def test_builtin_scenarios_parse_and_demo_matches_the_seed_setup():
    assert "seed_unified" in builtin_names()
    sc = load_builtin("seed_unified")
    assert sc.target == "B" and sc.sources[0].vehicle == "A"
    np.testing.assert_array_equal(sc.sources[0].scale, [2.0, 0.5, 0.5])
    # the training vehicle overshoots a 1 m step by 28.6 % (the seed's figure data: 1.286 m)
    assert abs(sc.vehicles["A"].step_peak() - 1.286) < 0.002
    for name in builtin_names():
        parse_scenario(tomllib.loads(builtin_text(name)))


def test_noise_and_truth_mismatch_are_honoured():
    data = example()
    data["truth"] = {
        "noise_std": 0.002,
        "seed": 3,
        "vehicles": {"A": {"x": FAST, "y": SECOND, "z": SECOND}},
    }
    r1 = run_scenario(parse_scenario(data))
    r2 = run_scenario(parse_scenario(data))
    np.testing.assert_array_equal(r1.target.shift, r2.target.shift)  # seeded, repeatable
    assert 1e-4 < rms_error(r1.target.error) < rms_error(r1.target_nolearn.error)
    data["truth"]["seed"] = 4
    r3 = run_scenario(parse_scenario(data))
    assert not np.array_equal(r1.target.shift, r3.target.shift)


def _mutate(path: str, value):
    data = example()
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if value is KeyError:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


BAD = [
    ("missing-dt", _mutate("dt", KeyError), r"dt: expected a value \(missing\)"),
    ("missing-waypoints", _mutate("reference.waypoints", KeyError), r"reference\.waypoints"),
    ("wrong-type-dt", _mutate("dt", "fast"), r"dt: expected a sample period > 0 s, found 'fast'"),
    ("wrong-type-scale", _mutate("sources.0.scale", "big"), r"sources\[0\]\.scale"),
    ("weights", _mutate("sources.0.weight", 0.7), r"sum to 1.*found 0\.7"),
    ("zero-scale", _mutate("sources.0.scale", [2.0, 0.0, 1.0]), r"sources\[0\]\.scale.*non-zero"),
    ("unknown-vehicle", _mutate("target.vehicle", "Q"), r"target\.vehicle.*found 'Q'"),
    ("unknown-source-vehicle", _mutate("sources.0.vehicle", "Z"), r"sources\[0\]\.vehicle"),
    (
        "unstable",
        _mutate("vehicles.A.x", {"num": [1.0], "den": [1.0, -1.0, 4.0]}),
        r"vehicles\.A\.x: unstable",
    ),
    (
        "improper",
        _mutate("vehicles.A.y", {"num": [1.0, 2.0, 3.0], "den": [1.0, 2.0]}),
        r"vehicles\.A\.y: improper",
    ),
    ("missing-axis", _mutate("vehicles.B.z", KeyError), r"vehicles\.B\.z"),
    ("bad-shape", _mutate("reference.shape", "spline"), r"reference\.shape.*'spline'"),
    ("bad-lead", _mutate("sources.0.lead", -2), r"sources\[0\]\.lead"),
    ("bad-law", _mutate("learning.law", "magic"), r"learning\.law"),
    (
        "bad-cutoff",
        _mutate("learning.robust_filter", {"kind": "lowpass", "cutoff_hz": 80.0}),
        r"cutoff_hz.*Nyquist",
    ),
    ("typo-key", _mutate("limits", {"max_shfit": 1.0}), r"limits.*max_shfit"),
    ("negative-noise", _mutate("truth.noise_std", -1.0), r"truth\.noise_std"),
    ("relay-order", _mutate("sources.0.learns_from", [0]), r"sources\[0\]\.learns_from"),
    ("bad-coupling", _mutate("vehicles.A.coupling", {"zz": SECOND}), r"coupling\.zz"),
]


@pytest.mark.parametrize("name,data,pattern", BAD, ids=[b[0] for b in BAD])
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, name, data, pattern):
    sc_path = _write(tmp_path, data)
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("pmol run: error: ")
    assert re.search(pattern, err), err
    assert not out.exists()
    assert not list(tmp_path.glob(".out*"))  # no staging directory left behind


def test_file_not_found_and_bad_toml(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = = 1\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: expected a valid TOML file" in err and err.count("\n") == 1


def test_a_failed_run_leaves_an_existing_output_untouched(tmp_path, monkeypatch):
    sc_path = _write(tmp_path, example())
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out), "--no-figures"]) == 0
    before = (out / "metrics.json").read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr("pmol.reports._output.write_series_csv", boom)
    with pytest.raises(RuntimeError):
        main(["run", str(sc_path), "--out", str(out), "--no-figures"])
    assert (out / "metrics.json").read_bytes() == before
    assert not list(tmp_path.glob(".out*"))


def test_auto_weights_beat_equal_weights_on_a_noisy_and_a_clean_source():
    base = example()
    base["sources"] = [
        {"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4.0, 0.0, 0.0], "lead": 1},
        {"vehicle": "A", "scale": [1.0, 1.0, 1.0], "start": [0.0, 3.0, 0.0], "lead": 2},
    ]
    base["truth"] = {"seed": 1, "source_noise_std": [0.005, 0.0002]}
    results = {}
    for mode in ("equal", "auto"):
        data = copy.deepcopy(base)
        for s in data["sources"]:
            s["weight"] = 0.5 if mode == "equal" else "auto"
        results[mode] = run_scenario(parse_scenario(data))
    auto, equal = results["auto"], results["equal"]
    assert rms_error(auto.target.error) < 0.5 * rms_error(equal.target.error)
    w = auto.fusion.weights
    assert w[1] > 0.95 and np.isclose(sum(w), 1.0)
    # the noise estimates recover the simulated noise levels (251 samples per axis: the MAD
    # estimator's standard error is about 8 %, a route's own jerk adds a little)
    est = np.array(auto.fusion.noise_std_m)
    np.testing.assert_allclose(est.mean(axis=1), [0.005, 0.0002], rtol=0.2)
    m = auto.metrics()
    assert m["sources"][1]["weight_auto"] and m["fusion"]["weights"] == list(w)


def test_learning_from_stored_flights_reproduces_the_live_result(tmp_path, capsys):
    data = example()
    data["sources"] = [
        {
            "vehicle": "A",
            "scale": [2.0, 0.5, 0.5],
            "start": [4.0, 0.0, 0.0],
            "lead": "all",
            "weight": 0.5,
        },
        {
            "vehicle": "B",
            "scale": [0.5, 1.0, 2.0],
            "start": [0.0, 2.0, 0.0],
            "lead": "all",
            "weight": 0.5,
        },
    ]
    data["truth"] = {"seed": 2, "noise_std": 0.001}
    sc_path = _write(tmp_path, data)
    out = tmp_path / "run"
    assert main(["run", str(sc_path), "--out", str(out), "--records", "--no-figures"]) == 0
    live = np.loadtxt(out / "series.csv", delimiter=",", skiprows=1)
    header = (out / "series.csv").read_text().splitlines()[0].split(",")
    live_shift = live[:, [header.index(f"target_shift_{a}") for a in "xyz"]]
    shift_csv = tmp_path / "shift.csv"
    argv = [
        "learn",
        "--from",
        str(out / "records" / "source0.csv"),
        str(out / "records" / "source1.csv"),
        "--models",
        str(sc_path),
        "--target",
        "B",
        "--route",
        str(sc_path),
        "--out",
        str(shift_csv),
        "--weights",
        "0.5,0.5",
        "--max-shift",
        "5",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "scale [2.0, 0.5, 0.5]" in printed and "scale [0.5, 1.0, 2.0]" in printed
    got = np.loadtxt(shift_csv, delimiter=",", skiprows=1)
    cols = (shift_csv.read_text().splitlines()[0]).split(",")
    assert cols == [
        "t",
        "ref_x",
        "ref_y",
        "ref_z",
        "setpoint_x",
        "setpoint_y",
        "setpoint_z",
        "shift_x",
        "shift_y",
        "shift_z",
    ]
    # the scales are read off the records and the shift is the one the live run flew
    np.testing.assert_allclose(got[:, 7:10], live_shift, atol=1e-9)
    np.testing.assert_allclose(got[:, 4:7], got[:, 1:4] + got[:, 7:10], atol=1e-12)
    # a record whose route is not a scaled copy of the target's is refused, nothing written
    bad = tmp_path / "bad.toml"
    other = example()
    other["reference"]["waypoints"] = [[0, 0, 0], [1, 1, 0], [1, 1, 0]]
    bad.write_text(tomli_w.dumps(other))
    argv[argv.index("--route") + 1] = str(bad)
    argv[argv.index("--out") + 1] = str(tmp_path / "never.csv")
    assert main(argv) == 2
    assert "scaled copy of the target's route" in capsys.readouterr().err
    assert not (tmp_path / "never.csv").exists()


# ------------------------------------------------------------------ output directories
def test_an_output_directory_is_replaced_whole_and_foreign_ones_need_overwrite(tmp_path, capsys):
    sc_path = _write(tmp_path, example())
    out = tmp_path / "out"
    argv = ["run", str(sc_path), "--out", str(out), "--no-figures"]
    assert main(argv) == 0
    (out / "stale.png").write_text("from an earlier run")
    assert main(argv) == 0  # pmol wrote it: replaced whole, nothing stale survives
    assert not (out / "stale.png").exists() and (out / "metrics.json").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    capsys.readouterr()
    assert main(["run", str(sc_path), "--out", str(mine), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "--overwrite" in err
    assert (mine / "notes.txt").read_text() == "keep me"
    assert main(["run", str(sc_path), "--out", str(mine), "--no-figures", "--overwrite"]) == 0
    assert not (mine / "notes.txt").exists() and (mine / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "out", "sc.toml"]


# ------------------------------------------------------------------ schema details
def test_source_names_default_to_source_k_and_must_be_unique_safe_identifiers():
    data = example()
    data["sources"] = [
        {"vehicle": "A", "weight": 0.5},
        {"vehicle": "A", "weight": 0.5, "lead": 2, "name": "leader-2"},
    ]
    sc = parse_scenario(data)
    assert [s.name for s in sc.sources] == ["source0", "leader-2"]
    data["sources"][0]["name"] = "leader-2"
    with pytest.raises(InputError, match=r"sources\[1\]\.name: expected a name not used"):
        parse_scenario(data)
    data["sources"][0]["name"] = "a/b"
    with pytest.raises(InputError, match=r"sources\[0\]\.name"):
        parse_scenario(data)


@pytest.mark.parametrize(
    "table,key,hint",
    [
        ("", "dtt", "dt"),
        ("reference", "shap", "shape"),
        ("learning", "lwa", "law"),
        ("limits", "max_sped", "max_speed"),
        ("truth", "noize_std", "noise_std"),
        ("iterations", "trails", "trials"),
    ],
)
def test_unknown_keys_name_the_key_and_suggest_the_closest(table, key, hint):
    data = example()
    (data.setdefault(table, {}) if table else data)[key] = 1
    where = f"{table}.{key}" if table else key
    with pytest.raises(InputError, match=rf"^{re.escape(where)}: .*did you mean '{hint}'\?"):
        parse_scenario(data)


def test_ilc_gains_are_checked_against_the_law_before_anything_flies(monkeypatch):
    data = example()
    data["iterations"] = {"trials": 2, "law": "norm-optimal", "gains": {"lamda": 1e-4}}
    fail = lambda *a, **k: pytest.fail("flew before the check")  # noqa: E731
    monkeypatch.setattr("pmol.scenario._runner._fly", fail)
    with pytest.raises(InputError, match=r"iterations\.gains\.lamda: .*did you mean 'lam'"):
        run_scenario(parse_scenario(data))
    data["iterations"]["gains"] = {"kp": 0.5}  # a gain of another law
    with pytest.raises(InputError, match=r"iterations\.gains\.kp: expected one of the keys"):
        parse_scenario(data)
    data["iterations"] = {"trials": 1, "law": "pd", "gains": {"kp": [1, 1, 1], "kd": 0.01}}
    assert parse_scenario(data).iterations.options == {"kp": [1, 1, 1], "kd": 0.01}


def test_parsing_builds_no_simulator(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("a simulator was built while parsing")

    monkeypatch.setattr("pmol.sim._backends.LinearSimulator", refuse)
    data = example()
    data["truth"]["vehicles"] = {"A": data["vehicles"]["B"]}
    sc = parse_scenario(data)
    assert sc.truth_of("A").name == "A" and sc.truth_of("B") is sc.vehicles["B"]


def test_sizes_beyond_the_memory_budget_are_refused_from_the_sample_count(monkeypatch):
    data = example()
    data["dt"] = 1e-7  # 2.5e7 samples: refused, nothing allocated
    with pytest.raises(InputError, match=r"^dt: expected a size within the memory budget of 4 GiB"):
        parse_scenario(data)
    monkeypatch.setenv("PMOL_MEMORY_BUDGET", "200K")
    data["dt"] = 0.01  # 251 samples x 3 flights x 1 KiB planned
    with pytest.raises(InputError, match=r"budget of 200 KiB"):
        parse_scenario(data)
    monkeypatch.setenv("PMOL_MEMORY_BUDGET", "128G")
    data["dt"] = 1e-7
    assert parse_scenario(data).dt == 1e-7  # a bigger machine may (parsing allocates nothing)


# ------------------------------------------------------------------ the command line
def _parsers():
    from pmol.cli import build_parser

    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, dict(subs.choices)


def test_every_option_of_every_command_has_help_in_one_style_with_its_default():
    from pmol.cli import HelpFormatter

    _, commands = _parsers()
    assert {"run", "demo", "reproduce", "learn", "identify", "import-ulog", "excite"} <= set(
        commands
    )
    for name, sub in commands.items():
        fmt = HelpFormatter(f"pmol {name}")
        for action in sub._actions:
            label = f"pmol {name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{label} has no help"
            assert action.help[0].isupper() and not action.help.endswith("."), label
            text = fmt._get_help_string(action)
            flag = isinstance(action, (argparse._StoreTrueAction, argparse._HelpAction))
            if action.option_strings and not action.required and not flag:
                assert "default" in text, f"{label} does not say its default: {text!r}"
    help_text = commands["reproduce"].format_help()
    assert "(default: pmol-reproduce)" in help_text


def test_choice_lists_come_from_the_registries():
    from pmol.ilc import KINDS
    from pmol.inverse import METHODS
    from pmol.scenario import ILC_LAWS, INVERSES
    from pmol.transfer import LAWS

    assert INVERSES is METHODS and ILC_LAWS is KINDS
    _, commands = _parsers()
    from pmol.learn import LAWS as LEARN_LAWS

    law = next(a for a in commands["learn"]._actions if a.dest == "law")
    assert tuple(law.choices) == LEARN_LAWS and set(LAWS) < set(LEARN_LAWS)
    # the annotated scenario format (moved from the README to the docs site) names them all
    page = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    for name in (*METHODS, *KINDS, *LAWS):
        assert f'"{name}"' in page, name


def test_bash_completion_completes_commands_options_and_choices(tmp_path, capsys):
    import shutil
    import subprocess

    assert main(["completion", "bash"]) == 0  # the script, as users get it
    script = tmp_path / "pmol.bash"
    script.write_text(capsys.readouterr().out)
    bash = shutil.which("bash")
    assert bash is not None
    probe = (
        f"source {script}\n"
        'for w in "pmol ex" "pmol excite --ki" "pmol excite --kind m" "pmol completion z"; do\n'
        '  read -a COMP_WORDS <<< "$w"; COMP_CWORD=$((${#COMP_WORDS[@]} - 1))\n'
        '  _pmol_complete; echo "${COMPREPLY[*]}"\n'
        "done\n"
    )
    got = subprocess.run([bash, "-c", probe], capture_output=True, text=True, check=True)
    assert got.stdout.splitlines() == ["excite", "--kind", "multisine", "zsh"]
    assert main(["completion", "zsh"]) == 0
    zsh = capsys.readouterr().out
    assert "bashcompinit" in zsh and "_pmol_complete()" in zsh


def test_usage_errors_are_one_line_with_a_pointer_to_help(capsys):
    assert main(["excite", "--dt", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "pmol excite: error: the following arguments are required: --duration, --out "
        "(see pmol excite --help)\n"
    )
    assert main(["lern"]) == 2
    assert "did you mean 'learn'?" in capsys.readouterr().err


def test_ci_runs_the_readmes_test_command():
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, flags=re.S)
    demo, tests = blocks[0], blocks[1]
    assert "pytest" in tests and "pmol demo" in demo
    venv = re.compile(r"python3 -m venv (\S+)")
    assert venv.search(demo).group(1) != venv.search(tests).group(1)  # one venv each
    assert tests in (root / ".ci" / "run").read_text().splitlines()


def test_print_scenario_writes_nothing_and_checks_no_output(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pmol-demo").mkdir()
    (tmp_path / "pmol-demo" / "notes.txt").write_text("not pmol's")  # the default --out
    assert main(["demo", "--print-scenario"]) == 0
    assert "[[sources]]" in capsys.readouterr().out


def test_an_output_given_as_a_link_replaces_the_directory_it_points_to(tmp_path):
    sc_path = _write(tmp_path, example())
    real = tmp_path / "real"
    assert main(["run", str(sc_path), "--out", str(real), "--no-figures"]) == 0
    link = tmp_path / "link"
    link.symlink_to(real)
    assert main(["run", str(sc_path), "--out", str(link), "--no-figures"]) == 0
    assert link.is_symlink() and (real / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real", "sc.toml"]
