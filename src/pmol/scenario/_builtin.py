"""Scenarios shipped with pmol (``src/pmol/scenario/builtins/*.toml``)."""

from __future__ import annotations

from importlib import resources

from pmol.errors import InputError
from pmol.scenario._schema import parse_scenario
from pmol.scenario._spec import Scenario
from pmol.validate import tomllib


def builtin_names() -> list[str]:
    """Names of the shipped scenarios."""
    files = resources.files("pmol.scenario").joinpath("builtins")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of the shipped scenario ``name``."""
    if name not in builtin_names():
        raise InputError("scenario", f"one of the built-in scenarios {builtin_names()}", name)
    return resources.files("pmol.scenario").joinpath("builtins", f"{name}.toml").read_text()


def load_builtin(name: str) -> Scenario:
    """Parse the shipped scenario ``name``."""
    return parse_scenario(tomllib.loads(builtin_text(name)), source_file=f"<builtin:{name}>")
