"""One TOML reader for every loader (issue 12, item 4): a broken or unreadable TOML file gives, through each
loader, that loader's user-facing error naming the file, the line and what to do -- never a traceback."""

from __future__ import annotations

import ast
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from model.precision import PrecisionError, load_precisions
from model.suspensions import SuspensionError, load_suspension_catalog, load_suspension_file
from model.tyres import TyreError, load_tyre_catalog
from model.vehicle import VehicleError, load_vehicle_toml
from sim.scenarios import ScenarioError, load_scenario
from station.cli import EXIT_USER_ERROR, main
from station.config import StationConfigError, load_station_config
from station.errors import UserFacingError

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"
BROKEN = b'units = "SI"\ntitle "no equals sign"\n'  # line 2: a key without '='

LOADERS: dict[str, tuple[Callable[[Path], Any], type[Exception], str]] = {
    "vehicle": (load_vehicle_toml, VehicleError, "vehicle file"),
    "station config": (load_station_config, StationConfigError, "station config"),
    "tyre catalogue": (load_tyre_catalog, TyreError, "tyre catalogue"),
    "suspension file": (load_suspension_file, SuspensionError, "suspension catalogue"),
    "suspension catalogue": (lambda p: load_suspension_catalog([p]), SuspensionError, "suspension catalogue"),
    "precisions": (load_precisions, PrecisionError, "precision file"),
    "scenario": (load_scenario, ScenarioError, "scenario"),
}


@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_a_toml_syntax_error_names_the_file_the_line_and_what_to_do(loader: str, tmp_path: Path) -> None:
    load, error, what = LOADERS[loader]
    p = tmp_path / "broken.toml"
    p.write_bytes(BROKEN)
    with pytest.raises(error) as exc:
        load(p)
    assert isinstance(exc.value, UserFacingError)
    msg = exc.value.user_message
    assert msg.startswith(f"{what} {p}, line 2, column ")
    assert "not valid TOML (expected '=' after a key" in msg and "correct that line" in msg


@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_a_missing_file_says_which_and_what_to_check(loader: str, tmp_path: Path) -> None:
    load, error, what = LOADERS[loader]
    p = tmp_path / "nope.toml"
    with pytest.raises(error) as exc:
        load(p)
    msg = exc.value.user_message  # type: ignore[attr-defined]
    assert f"cannot read {what} {p}" in msg or f"no scenario named {str(p)!r}" in msg
    assert "check the file name" in msg or "known:" in msg


def test_a_file_ending_inside_a_value_says_so(tmp_path: Path) -> None:
    p = tmp_path / "v.toml"
    p.write_bytes(b'units = "SI"\nx = [1,\n')
    with pytest.raises(VehicleError, match="at the end of the file: not valid TOML .* the file ends inside a value"):
        load_vehicle_toml(p)


def test_a_broken_catalogue_beside_a_scenario_names_the_catalogue(tmp_path: Path) -> None:
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "catalog").mkdir()
    shutil.copy(CONFIG / "vehicles" / "test1.toml", tmp_path / "vehicles" / "test1.toml")
    scenario = tmp_path / "scenarios" / "s.toml"
    shutil.copy(CONFIG / "scenarios" / "test1.toml", scenario)
    shutil.copy(CONFIG / "catalog" / "suspensions.toml", tmp_path / "catalog" / "suspensions.toml")
    (tmp_path / "catalog" / "tyres.toml").write_bytes(BROKEN)
    with pytest.raises(ScenarioError, match=r"catalogue .*tyres\.toml, line 2, column \d+: not valid TOML"):
        load_scenario(scenario, catalog_dir=tmp_path / "catalog")


@pytest.mark.parametrize(
    ("argv", "what"),
    [(["solve", "{p}"], "vehicle file"), (["devices", "--config", "{p}"], "station config")],
)
def test_the_cli_shows_a_broken_toml_file_as_a_message(
    argv: list[str], what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "broken.toml"
    p.write_bytes(BROKEN)
    assert main([a.format(p=p) for a in argv]) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert f"error: {what} {p}, line 2, column " in err and "correct that line" in err and "Traceback" not in err


def test_only_model_inputs_parses_toml() -> None:
    """Every loader goes through model.inputs.read_toml / parse_toml: no other module of ours imports tomllib."""
    users = []
    for pkg in ("model", "drivers", "sim", "station", "tui", "tiltdeck"):
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = (
                    [a.name for a in node.names]
                    if isinstance(node, ast.Import)
                    else [node.module or ""]
                    if isinstance(node, ast.ImportFrom)
                    else []
                )
                if any(n.split(".")[0] in ("tomllib", "tomli", "toml") for n in names):
                    users.append(str(path.relative_to(ROOT)))
    assert users == ["model/inputs.py"]
