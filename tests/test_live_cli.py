"""Bad input to the live commands: exit status 2 and one line on stderr, nothing started."""

from __future__ import annotations

import pytest
import tomli_w

from pmol.cli import main
from pmol.scenario import builtin_text
from pmol.validate import tomllib

pytest.importorskip("zenoh")


def _scenario(tmp_path, **change):
    data = tomllib.loads(builtin_text("seed_unified"))
    for key, value in change.items():
        section, field = key.split("__")
        if section == "sources":
            data["sources"][0][field] = value
        else:
            data.setdefault(section, {})[field] = value
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(data))
    return str(path)


@pytest.mark.parametrize(
    "args, pattern",
    [
        (["vehicle", "--name", "nobody"], "--name: expected one of the scenario's vehicles"),
        (["vehicle", "--name", "target"], "max_speed and max_accel"),
        (
            ["vehicle", "--name", "target", "--max-speed", "2", "--max-accel", "-1"],
            "--max-accel: expected a number > 0",
        ),
        (["vehicle", "--name", "source0", "--fleet", "a/b"], "--fleet"),
        (["vehicle", "--name", "source0", "--keys", "missing.toml"], "missing.toml"),
        (["learner", "--zenoh", "missing.json5"], "missing.json5"),
        (["learner", "--partition", "2/2"], "--partition: expected I/N with 0 <= I < N"),
        (["learner", "--partition", "half"], "--partition: expected I/N"),
        (["learner", "--learners", "source0"], "learners: expected some of the scenario's"),
        (["learner", "--prior", "target"], "--prior: expected NAME=SHIFT.csv"),
        (["learner", "--prior", "target=missing.csv"], "--prior"),
        (
            [
                "vehicle",
                "--name",
                "target",
                "--max-speed",
                "2",
                "--max-accel",
                "9",
                "--prior",
                "missing.csv",
            ],
            "--prior",
        ),  # fmt: skip
        (["vehicle", "--name", "source0", "--decay", "-1"], "--decay"),
    ],
)
def test_bad_node_arguments_exit_2_with_one_line(tmp_path, capsys, args, pattern):
    scen = _scenario(tmp_path)
    role, *rest = args
    assert main(["node", role, "--scenario", scen, *rest, "--timeout", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and pattern in err[0], err


@pytest.mark.parametrize(
    "change, pattern",
    [({"sources__lead": "all"}, "sources[0].lead"), ({"sources__weight": "auto"}, "weight")],
)
def test_scenarios_that_cannot_fly_live_are_refused(tmp_path, capsys, change, pattern):
    scen = _scenario(tmp_path, **change)
    assert main(["node", "learner", "--scenario", scen, "--timeout", "1"]) == 2
    assert pattern in capsys.readouterr().err


def test_keys_command_writes_a_key_for_every_node(tmp_path, capsys):
    scen = _scenario(tmp_path)
    assert main(["node", "keys", "--scenario", scen, "--out", str(tmp_path / "k.toml")]) == 0
    text = (tmp_path / "k.toml").read_text()
    for name in ("learner", "target", "source0"):
        assert f"{name} = " in text
