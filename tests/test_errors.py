"""One user-facing error base (issue 12, item 4): every exception class of the project either is a
``station.errors.UserFacingError`` whose sample instance has a non-empty ``user_message``, or is on the short list
of internal exceptions below, with the reason. The CLI and the console test ``isinstance(exc, UserFacingError)``,
never ``hasattr(exc, "user_message")``."""

from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import pickle
import pkgutil
from pathlib import Path
from typing import Any

import pytest

from station.errors import UserFacingError, user_message_of

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("model", "drivers", "sim", "station", "tui", "tiltdeck")

# internal exceptions: never shown to the operator as such (qualified name -> why)
INTERNAL = {
    "drivers.serial_frames.FrameError": "wire-format error; the load-cell driver turns it into a ProtocolError "
    "(a DeviceError, user-facing) before it leaves the driver, the simulated indicator into a BAD_COMMAND reply",
    "tui.session.AnalysisProcessError": "the analysis crashed in its process without a user message (a bug): the "
    "inspection logs its traceback; one with a message is made as AnalysisUserError, which is user-facing",
}

# modules that cannot be imported outside their tool (alembic's env scripts): checked to define no class instead
NOT_IMPORTABLE = {"station.migrations.env", "station.office.migrations.env"}


def _modules() -> list[Any]:
    mods = []
    for name in PACKAGES:
        pkg = importlib.import_module(name)
        mods.append(pkg)
        for info in pkgutil.walk_packages(pkg.__path__, f"{name}."):
            if info.name in NOT_IMPORTABLE or ".migrations.versions." in info.name:
                continue
            mods.append(importlib.import_module(info.name))
    return mods


def _exception_classes() -> dict[str, type[BaseException]]:
    out: dict[str, type[BaseException]] = {}
    for mod in _modules():
        for obj in vars(mod).values():
            if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == mod.__name__:
                out[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return out


CLASSES = _exception_classes()


def _sample(cls: type[BaseException]) -> BaseException:
    """An instance made with a plausible string for every required argument (``device``: "drive")."""
    args = []
    for p in list(inspect.signature(cls.__init__).parameters.values())[1:]:
        if p.kind not in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) or p.default is not p.empty:
            continue
        args.append("drive" if p.name == "device" else f"sample {p.name}: what is wrong, what to do")
    return cls(*args)


def test_the_walk_finds_the_project_s_exception_classes() -> None:
    # a walk that imports nothing would pass vacuously: these must be among what it found
    for name in ("station.errors.StationError", "drivers.errors.DeviceError", "model.errors.ModelError"):
        assert name in CLASSES
    assert len(CLASSES) >= 45
    for name in NOT_IMPORTABLE:  # skipped modules: nothing to check in them
        path = ROOT / Path(*name.split(".")).with_suffix(".py")
        assert not [n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ClassDef)], name


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_every_exception_class_is_user_facing_or_listed_as_internal(name: str) -> None:
    cls = CLASSES[name]
    exc = _sample(cls)
    if name in INTERNAL:
        assert not isinstance(exc, UserFacingError), f"{name} is user-facing: take it off the internal list"
        assert user_message_of(exc) is None
        return
    assert issubclass(cls, UserFacingError), f"{name} is neither a UserFacingError nor listed as internal"
    assert isinstance(exc.user_message, str) and exc.user_message.strip(), name  # type: ignore[attr-defined]
    assert user_message_of(exc) == exc.user_message  # type: ignore[attr-defined]


def test_the_internal_list_names_only_classes_that_exist() -> None:
    assert set(INTERNAL) <= set(CLASSES)


def test_builtin_bases_are_kept() -> None:
    """Callers catch these by their builtin base: the one user-facing base is beside it, not instead of it."""
    from model.rollover import SolverError
    from model.tilt import TiltError
    from sim.faults import FaultConfigError
    from sim.pad_loads import PadLoadError
    from sim.vehicle_motion import LayoutError
    from station.cli import UsageError
    from station.fleet.bundle import BundleError
    from station.hardware import HardwareError
    from station.office.quality import QualityError
    from station.supervisor import PinError
    from tui.review import FilterError

    for cls in (FaultConfigError, PadLoadError, LayoutError, UsageError, BundleError, QualityError, PinError):
        assert issubclass(cls, ValueError)
    for rt in (SolverError, TiltError, HardwareError):
        assert issubclass(rt, RuntimeError)
    assert issubclass(FilterError, ValueError)


def test_an_analysis_error_is_user_facing_exactly_when_it_carries_a_message() -> None:
    from tui.session import AnalysisProcessError, AnalysisUserError

    crashed = AnalysisProcessError("ZeroDivisionError: division by zero", None, "Traceback ...")
    refused = AnalysisProcessError("AnalysisError: no tilt", "no tilt data: tilt the deck again", "Traceback ...")
    assert not isinstance(crashed, UserFacingError) and not hasattr(crashed, "user_message")
    assert isinstance(refused, AnalysisUserError) and isinstance(refused, UserFacingError)
    assert refused.user_message == "no tilt data: tilt the deck again" and refused.detail == "Traceback ..."
    again = pickle.loads(pickle.dumps(refused))
    assert isinstance(again, AnalysisUserError) and again.user_message == refused.user_message


class _Raises:
    """A `station` sub-command that raises ``error``."""

    HELP = "raise"

    def __init__(self, error: BaseException):
        self.error = error

    def add_arguments(self, p: argparse.ArgumentParser) -> None:
        pass

    def run(self, args: argparse.Namespace) -> int:
        raise self.error


@pytest.mark.parametrize(
    "error",
    [
        pytest.param(("drivers.errors", "DeviceTimeout", ("drive", "no answer", "check the CAN cable")), id="driver"),
        pytest.param(("model.tilt", "TiltError", ("the vehicle tips over at 6 deg",)), id="model"),
        pytest.param(("sim.faults", "FaultConfigError", ("unknown fault kind 'x'",)), id="sim"),
        pytest.param(("station.supervisor", "PinError", ("no PIN set: run station supervisor set-pin",)), id="station"),
    ],
)
def test_the_cli_prints_every_user_facing_error_without_a_traceback(
    error: tuple[str, str, tuple[str, ...]], capsys: pytest.CaptureFixture[str]
) -> None:
    from station.cli import EXIT_USER_ERROR, main

    mod, name, args = error
    exc = getattr(importlib.import_module(mod), name)(*args)
    assert main(["boom"], extra={"boom": _Raises(exc)}) == EXIT_USER_ERROR
    err = capsys.readouterr().err
    assert err == f"station boom: error: {exc.user_message}\n" and "Traceback" not in err


def test_the_cli_keeps_the_traceback_of_an_internal_error() -> None:
    from drivers.serial_frames import FrameError
    from station.cli import main

    with pytest.raises(FrameError):
        main(["boom"], extra={"boom": _Raises(FrameError("unknown frame type 0x7f"))})


def test_the_analysis_worker_sends_back_the_message_of_a_user_facing_error_only(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import model.analysis
    from model.analysis import AnalysisError
    from tui.session import _analyse_in_worker

    def refuse(recording: Any, options: Any = None) -> Any:
        raise AnalysisError("no tilt data: tilt the deck again")

    def crash(recording: Any, options: Any = None) -> Any:
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(model.analysis, "analyse", refuse)
    status, _, (message, detail) = _analyse_in_worker(None, None)
    assert (status, message) == ("error", "no tilt data: tilt the deck again") and "Traceback" in detail
    monkeypatch.setattr(model.analysis, "analyse", crash)
    status, value, (message, detail) = _analyse_in_worker(None, None)
    assert (status, value, message) == ("error", "ZeroDivisionError: division by zero", None)
