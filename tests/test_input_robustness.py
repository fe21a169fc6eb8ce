"""Bad input never crashes and never gives a silently wrong number (issue 14, items 11-14): one test per crash or
accepted nonsense the fuzz campaign found, each failing before its fix."""

from __future__ import annotations

import json
import math
import re
import shutil
import unicodedata
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from model.analysis import AnalysisError, AnalysisOptions, analyse
from model.cg import CgError, _local_rate_reference, analyse_tilt, local_rate, rigid_tilt_high_low
from model.estimate import EstimationError, estimate_vehicle
from model.inputs import UserInputError, escape_control, read_toml
from model.recording import OperatorEntries, RecordingError, load_recording, loads_recording
from model.synthetic import TiltProfile, simulate_recording
from model.units import DEG
from model.vehicle import VehicleError, load_vehicle_toml
from sim.scenarios import ScenarioError, load_scenario
from station.cli import main
from station.config import StationConfigError, load_station_config
from station.ticket import EscPosBackend, PrintJob, TicketData, render_text

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"
VEHICLE = (CONFIG / "vehicles" / "test1.toml").read_text()
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
    front_axle_capacity_kg=5500,
    axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
)
W, H0W, ZT, T = 150000.0, 0.52, 0.65, 1.80


def _file(tmp_path: Path, name: str, data: str | bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    return p


def _si_vehicle(**changes: Any) -> str:
    """test1 in SI units with some [vehicle] values replaced (TOML literals)."""
    from model.vehicle import vehicle_to_mapping

    d = vehicle_to_mapping(load_vehicle_toml(CONFIG / "vehicles" / "test1.toml"), "SI")
    lines = ['units = "SI"', 'title = "t"', "[vehicle]"]
    for k, v in d["vehicle"].items():
        lines.append(f"{k} = {changes.pop(k, repr(v))}")
    for s in d["spring"]:
        defl = changes.pop(f"deflection{s['axle']}", repr(s["deflection"]))
        force = changes.pop(f"force{s['axle']}", repr(s["force"]))
        lines += ["[[spring]]", f"axle = {s['axle']}", f"deflection = {defl}", f"force = {force}"]
    assert not changes
    return "\n".join(lines) + "\n"


# --- one TOML reader: decoding and parsing never escape as tracebacks --------------------------------------------


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        (b'units = "SI"\xff\n', "not UTF-8"),
        (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
        (b"x = " + b"9" * 5000 + b"\n", "not valid TOML"),
        (b"x = [1,\n", "not valid TOML"),
    ],
)
def test_the_toml_reader_turns_every_decoding_failure_into_a_message(tmp_path: Path, data: bytes, pattern: str) -> None:
    p = _file(tmp_path, "x.toml", data)
    with pytest.raises(UserInputError, match=pattern):
        read_toml(p, "test file")
    with pytest.raises(VehicleError, match=pattern):
        load_vehicle_toml(p)
    with pytest.raises(StationConfigError, match=pattern):
        load_station_config(p)


def test_a_nul_in_a_file_name_is_a_message(tmp_path: Path) -> None:
    with pytest.raises(VehicleError, match="NUL"):
        load_vehicle_toml(str(tmp_path / "a\0b.toml"))


# --- physical plausibility at every input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"ZS1": "25000.0"}, r"ZS1 .* 25000 m is outside the plausible range 0.2\.\.4\.5 m"),
        ({"T1": "9.2e18"}, "T1 .* outside the plausible range"),
        ({"WAXL3": "9.2e18"}, "WAXL3 .* outside the plausible range"),
        ({"WS3": str(10**400)}, "too large to be a number"),  # OverflowError before
        ({"NA2": "9223372036854775807"}, "NA2 .* outside the plausible range"),
        ({"deflection2": "[-1e30, 0.0, 1e30]"}, "deflection .* outside the plausible range"),
        ({"force3": "[nan, 0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 90000.0]"}, "finite number"),
        ({"force1": "[-1e308, 0.0, 1e308]"}, "force .* outside the plausible range"),
    ],
)
def test_vehicle_values_outside_their_physical_range_are_refused(
    tmp_path: Path, changes: dict[str, str], pattern: str
) -> None:
    p = _file(tmp_path, "v.toml", _si_vehicle(**changes))
    with pytest.raises(VehicleError, match=pattern):
        load_vehicle_toml(p)


def test_the_plain_vehicle_still_loads(tmp_path: Path) -> None:
    v = load_vehicle_toml(_file(tmp_path, "v.toml", _si_vehicle()))
    assert pytest.approx(load_vehicle_toml(CONFIG / "vehicles" / "test1.toml").ZS3) == v.ZS3


def test_station_config_refuses_a_huge_integer_and_control_characters(tmp_path: Path) -> None:
    base = (CONFIG / "station.toml").read_text()
    p = _file(tmp_path, "s.toml", base.replace("rate_deg_s = 0.25", f"rate_deg_s = {10**400}"))
    with pytest.raises(StationConfigError, match=r"\[tilt\] rate_deg_s: .* too large"):  # OverflowError before
        load_station_config(p)
    p = _file(tmp_path, "s.toml", re.sub(r'(?m)^name = ".*"$', lambda m: 'name = "North\\u001b[2J"', base, count=1))
    with pytest.raises(StationConfigError, match="control character"):
        load_station_config(p)


def _scenario(tmp_path: Path, text: str) -> Path:
    (tmp_path / "vehicles").mkdir(exist_ok=True)
    (tmp_path / "scenarios").mkdir(exist_ok=True)
    shutil.copy(CONFIG / "vehicles" / "test1.toml", tmp_path / "vehicles" / "test1.toml")
    return _file(tmp_path / "scenarios", "s.toml", text)


def test_scenario_loader_refuses_huge_integers_and_wrong_types(tmp_path: Path) -> None:
    base = (CONFIG / "scenarios" / "test1.toml").read_text()
    p = _scenario(tmp_path, base.replace("lateral_offset_m = 0.03", f"lateral_offset_m = {10**400}"))
    with pytest.raises(ScenarioError, match="too large"):  # OverflowError before
        load_scenario(p)
    p = _scenario(tmp_path, base.replace('front = "11R22.5", tractor_rear', 'front = ["11R22.5"], tractor_rear'))
    with pytest.raises(ScenarioError, match=r"tyres.front: expected text"):  # TypeError (unhashable list) before
        load_scenario(p)


# --- the recording reader: wrong shapes, huge numbers, implausible values -----------------------------------------


@pytest.fixture(scope="module")
def rec_dict() -> dict[str, Any]:
    v = load_vehicle_toml(CONFIG / "vehicles" / "test1.toml")
    rec = simulate_recording(v, ENTRIES, seed=3, profile=TiltProfile(sample_hz=5.0))
    return json.loads(rec.dumps())


def _mutated(d: dict[str, Any], path: str, value: Any) -> str:
    doc = json.loads(json.dumps(d))
    node = doc
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    return json.dumps(doc)


@pytest.mark.parametrize(
    ("path", "value", "pattern"),
    [
        ("groups", {"a": 1}, "groups: expected a list"),
        ("groups.1.axles.0", [1, 2], r"axles\[0\]: expected an object"),  # AttributeError before
        ("groups.1.tilt", [1, 2], "tilt: expected an object"),
        ("groups.1.tilt.theta_deg", 5, "theta_deg: expected a list"),
        ("groups.2.tilt.high_front_n.3", 10**400, "too large"),  # OverflowError before
        ("groups.2.tilt.high_front_n.3", 1e308, "outside the plausible range"),
        ("groups.2.zero_high_n", 9.2e18, "zero_high_n = 9.2e\\+18 N is outside"),
        ("groups.0.axles.0.track_m", 9.2e18, "track_m = 9.2e\\+18 m is outside"),
        ("station", [1, 2], "station: expected an object"),  # TypeError in dict() before
        ("station.pad_tare_n", {"high": 10**400}, "too large"),
        ("entries.spring_curves", {"trailer": [1, 2]}, "needs exactly deflection_m and force_n"),
        ("entries.axle_rating_kg", {"trailer": "heavy"}, "expected a number"),
        ("entries.axle_rating_kg", {"trailer": 1e308}, "outside the plausible range"),
        ("inspection.vehicle_id", "AB\x1d\x56\x00123", "control character"),
        ("version", True, "version True is not supported"),
    ],
)
def test_recording_reader_refuses_wrong_shapes_and_implausible_values(
    rec_dict: dict[str, Any], path: str, value: Any, pattern: str
) -> None:
    with pytest.raises(RecordingError, match=pattern):
        loads_recording(_mutated(rec_dict, path, value))


def test_recording_reader_refuses_nan_and_deep_nesting(rec_dict: dict[str, Any]) -> None:
    text = json.dumps(rec_dict)
    with pytest.raises(RecordingError, match="NaN"):
        loads_recording(text.replace('"zero_high_n": ', '"zero_high_n": NaN, "x": ', 1))
    with pytest.raises(RecordingError, match="nested too deeply"):
        loads_recording(text[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}")


def test_recording_reader_refuses_invalid_utf8(tmp_path: Path, rec_dict: dict[str, Any]) -> None:
    p = _file(tmp_path, "r.json", json.dumps(rec_dict).encode()[:100] + b"\xff\xfe")
    with pytest.raises(RecordingError, match="not UTF-8"):
        load_recording(p)


def test_a_recording_cannot_bring_its_own_low_limit(rec_dict: dict[str, Any]) -> None:
    """threshold_g = 0.01 gave PASS: a recorded limit must lie in the range a station config allows."""
    rec = loads_recording(json.dumps(rec_dict))
    low = replace(rec, station=dict(rec.station, thresholds={"general": {"threshold_g": 0.01, "source": "x"}}))
    with pytest.raises(AnalysisError, match=r"threshold_g = 0.01 g is outside the plausible range 0.1\.\.1 g"):
        analyse(low, options=AnalysisOptions(mc_samples=40))
    huge = replace(rec, station=dict(rec.station, thresholds={"general": {"threshold_g": 10**400, "source": "x"}}))
    with pytest.raises(AnalysisError, match="too large"):  # OverflowError before
        analyse(huge, options=AnalysisOptions(mc_samples=40))


def test_estimate_checks_entries_built_in_code_too() -> None:
    """A console or a test builds OperatorEntries directly: a wrong type is a message, not a TypeError."""
    v = load_vehicle_toml(CONFIG / "vehicles" / "test1.toml")
    rec = simulate_recording(v, ENTRIES, seed=3, profile=TiltProfile(sample_hz=5.0))
    bad = replace(ENTRIES, spring_curves={"trailer": [1.0, 2.0]})  # type: ignore[dict-item]
    with pytest.raises(EstimationError, match="needs exactly deflection_m and force_n"):
        estimate_vehicle(rec.groups, bad, {"tractor_rear": 1.5, "trailer": 2.0})
    bad = replace(ENTRIES, axle_rating_kg={"trailer": 10**400})
    with pytest.raises(EstimationError, match="too large"):
        estimate_vehicle(rec.groups, bad, {"tractor_rear": 1.5, "trailer": 2.0})


# --- single bad samples, swapped columns -------------------------------------------------------------------------


def _ramp(n_up: int = 120) -> tuple[np.ndarray, np.ndarray, list[str]]:
    th = np.concatenate([np.zeros(20), np.linspace(0.0, 6.0, n_up), np.linspace(6.0, 0.0, n_up)]) * DEG
    d = ["hold"] * 20 + ["up"] * n_up + ["down"] * n_up
    return np.arange(len(th)) * 0.1, th, d


def test_a_single_spike_of_any_size_is_excluded_with_a_note() -> None:
    t, th, d = _ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    clean = analyse_tilt(th, hi, lo, T, t_s=t, direction=d)
    for k, size in ((60, 1e6), (150, 1e300), (200, -0.9 * W)):
        spiky = hi.copy()
        spiky[k] += size
        a = analyse_tilt(th, spiky, lo, T, t_s=t, direction=d)
        assert a.best.z_m == pytest.approx(clean.best.z_m, rel=1e-9)
        assert any("1 isolated spike" in n and f"sample {k}" in n for n in a.notes)
    jumpy = th.copy()
    jumpy[100] += 3.0 * DEG  # one inclinometer glitch
    a = analyse_tilt(jumpy, hi, lo, T, t_s=t, direction=d)
    assert a.best.z_m == pytest.approx(clean.best.z_m, rel=1e-9) and any("spike" in n for n in a.notes)


def test_many_spikes_are_an_error_not_a_number() -> None:
    t, th, d = _ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    bad = hi.copy()
    bad[30:250:20] *= 3.0
    with pytest.raises(CgError, match="stand out from their neighbours"):
        analyse_tilt(th, bad, lo, T, t_s=t, direction=d)


def test_noise_and_turning_points_are_not_spikes() -> None:
    rng = np.random.default_rng(5)
    t, th, d = _ramp(400)
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    a = analyse_tilt(th, hi + rng.normal(0, 30, len(th)), lo + rng.normal(0, 30, len(th)), T, t_s=t, direction=d)
    assert not any("spike" in n for n in a.notes)
    coarse = np.concatenate([np.zeros(5), np.arange(0, 6.25, 0.25), np.arange(6.0, -0.25, -0.25)]) * DEG
    h, low = rigid_tilt_high_low(coarse, W, H0W, ZT)
    a = analyse_tilt(coarse, h, low, T, options=None)
    assert not any("spike" in n for n in a.notes)


def test_swapped_high_and_low_columns_are_an_error_not_a_negative_cg() -> None:
    t, th, d = _ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    with pytest.raises(CgError, match="high and low load columns are swapped"):
        analyse_tilt(th, lo, hi, T, t_s=t, direction=d)


def test_swapped_columns_in_a_recording_are_not_assessed(rec_dict: dict[str, Any]) -> None:
    doc = json.loads(json.dumps(rec_dict))
    for g in doc["groups"][1:]:
        tl = g["tilt"]
        tl["high_front_n"], tl["low_front_n"] = tl["low_front_n"], tl["high_front_n"]
        tl["high_rear_n"], tl["low_rear_n"] = tl["low_rear_n"], tl["high_rear_n"]
    r = analyse(loads_recording(json.dumps(doc)), options=AnalysisOptions(mc_samples=40))
    assert r.verdict == "NOT_ASSESSED" and "swapped" in (r.reason or "")


# --- station cg: linear time, swapped columns, bad files -----------------------------------------------------------


def test_local_rate_from_prefix_sums_equals_one_fit_per_sample() -> None:
    """The linear-time local rate against the former quadratic loop (an independent formulation)."""
    rng = np.random.default_rng(11)
    for n in (5, 40, 3000):
        th = np.sort(rng.uniform(0.0, 6.0 * DEG, n))
        r = 0.52 * np.cos(th) - 0.65 * np.sin(th) + rng.normal(0.0, 1e-3, n)
        at = th[rng.permutation(n)]
        fast = local_rate(th, r, 0.75 * DEG, at)
        slow = _local_rate_reference(th, r, 0.75 * DEG, at)
        assert np.array_equal(np.isnan(fast), np.isnan(slow))
        ok = ~np.isnan(slow)
        assert np.allclose(fast[ok], slow[ok], rtol=1e-7, atol=1e-9)
    th = np.linspace(0, 6, 200) * DEG  # exact for a rigid body: d/dtheta (h0 cos - z sin)
    exact = -0.52 * np.sin(th) - 0.65 * np.cos(th)
    fast = local_rate(th, 0.52 * np.cos(th) - 0.65 * np.sin(th), 0.75 * DEG, th)
    assert np.allclose(fast, exact, atol=1e-9)


def _csv(tmp_path: Path, header: str = "theta_deg,high,low,t_s,direction", swap: bool = False) -> Path:
    t, th, d = _ramp()
    hi, lo = rigid_tilt_high_low(th, W, H0W, ZT)
    if swap:
        hi, lo = lo, hi
    rows = [header] + [
        f"{a / DEG:.5f},{h:.2f},{lw:.2f},{tt:.1f},{dd}" for a, h, lw, tt, dd in zip(th, hi, lo, t, d, strict=True)
    ]
    return _file(tmp_path, "s.csv", "\n".join(rows) + "\n")


def test_station_cg_says_the_columns_are_swapped(tmp_path: Path, capsys: Any) -> None:
    assert main(["cg", str(_csv(tmp_path)), "--track", "1.8"]) == 0
    assert f"{ZT * T:.3f} m" in capsys.readouterr().out
    assert main(["cg", str(_csv(tmp_path, swap=True)), "--track", "1.8"]) == 2
    assert "swapped" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        (["--track", "1e308"], "--track = 1e\\+308 m is outside"),
        (["--track", "nan"], "--track: expected a finite number"),
        (["--track", "1.8", "--pad-tare-high", "-5"], "--pad-tare-high"),
    ],
)
def test_station_cg_options_are_checked(tmp_path: Path, capsys: Any, args: list[str], pattern: str) -> None:
    assert main(["cg", str(_csv(tmp_path)), *args]) == 2
    assert re.search(pattern, capsys.readouterr().err)


def test_station_cg_file_not_utf8_or_not_csv(tmp_path: Path, capsys: Any) -> None:
    p = _file(tmp_path, "b.csv", b"theta_deg,high,low\n\xff\xfe1,2,3\n")
    assert main(["cg", str(p), "--track", "1.8"]) == 2
    assert "not UTF-8" in capsys.readouterr().err
    p = _file(tmp_path, "n.csv", "theta_deg,high,low\n" + "".join(f"{k * 0.1},1,1\n" for k in range(40)) + '"x\n')
    assert main(["cg", str(p), "--track", "1.8"]) == 2
    assert "station cg: error" in capsys.readouterr().err
    p = _file(tmp_path, "r.csv", "theta_deg,high,low\n" + "".join(f"{k},1,1\n" for k in range(100, 140)))
    assert main(["cg", str(p), "--track", "1.8"]) == 2
    assert "is not a deck angle in degrees" in capsys.readouterr().err


# --- station catalog import-spring ------------------------------------------------------------------------------


def _import(tmp_path: Path, curve: str, catalog: Path | None = None, **opts: str) -> list[str]:
    p = _file(tmp_path, "c.csv", curve)
    args = ["catalog", "import-spring", str(p), "--id", "acme-x", "--name", opts.pop("name", "Acme"), "--positions"]
    args += ["trailer", "--rating-kg", opts.pop("rating", "9000"), "--catalog", str(catalog or tmp_path / "l.toml")]
    assert not opts
    return args


CURVE = "deflection_m,force_n\n-0.1,-5000\n0,0\n0.05,20000\n0.1,45000\n0.15,70000\n0.22,90000\n"


def test_springs_of_1e308_newton_are_not_imported(tmp_path: Path, capsys: Any) -> None:
    cat = tmp_path / "l.toml"
    bad = CURVE.replace("0.22,90000", "0.22,1e308")
    assert main(_import(tmp_path, bad)) == 2
    assert "outside the plausible range" in capsys.readouterr().err and not cat.exists()
    assert main(_import(tmp_path, CURVE.replace("0.22,90000", "0.22,inf"))) == 2
    assert main(_import(tmp_path, CURVE, rating="1e308")) == 2
    assert main(_import(tmp_path, CURVE, name="Acme\x1b[2J")) == 2
    assert "control character" in capsys.readouterr().err and not cat.exists()
    assert main(_import(tmp_path, CURVE)) == 0 and cat.exists()


def test_an_unwritable_catalogue_is_a_message(tmp_path: Path, capsys: Any) -> None:
    blocker = _file(tmp_path, "file", "x")
    assert main(_import(tmp_path, CURVE, catalog=blocker / "sub" / "l.toml")) == 2
    assert "cannot write" in capsys.readouterr().err


# --- the log and ticket folder -----------------------------------------------------------------------------------


def test_review_with_a_huge_id_is_a_usage_error(tmp_path: Path, capsys: Any) -> None:
    with pytest.raises(SystemExit) as e:
        main(["review", "show", "99999999999999999999", "--db", str(tmp_path / "x.db")])
    assert e.value.code == 2 and "not an inspection number" in capsys.readouterr().err


def test_a_database_url_without_its_driver_is_a_message(capsys: Any) -> None:
    # (postgresql:// has its driver now, psycopg, for the office: a server that is not there is the next test)
    assert main(["review", "list", "--db", "mysql://user:secret@localhost/log"]) == 2
    err = capsys.readouterr().err
    assert "driver for mysql:// is not installed" in err and "secret" not in err


def test_a_database_server_that_does_not_answer_is_a_message_without_the_password(capsys: Any) -> None:
    assert main(["review", "list", "--db", "postgresql://user:secret@127.0.0.1:9/log"]) == 2
    err = capsys.readouterr().err
    assert "is not a readable database" in err and "secret" not in err and "Traceback" not in err


def test_an_unwritable_ticket_dir_is_refused_before_the_inspection(tmp_path: Path, capsys: Any) -> None:
    blocker = _file(tmp_path, "file", "x")
    args = ["inspect", "--sim", "--auto", "--scenario", "test1", "--db", str(tmp_path / "l.db")]
    assert main([*args, "--ticket-dir", str(blocker / "tickets")]) == 2
    assert "--ticket-dir" in capsys.readouterr().err
    assert not (tmp_path / "l.db").exists()


# --- control characters: refused at input, escaped at output ----------------------------------------------------


def _controls(s: str) -> list[str]:
    return [c for c in s if unicodedata.category(c) in ("Cc", "Cf") and c != "\n"]


def test_ticket_text_escapes_control_characters() -> None:
    data = TicketData(
        "ST-01",
        "North\x1b[2J",
        __import__("datetime").datetime(2026, 12, 1, 10, 0),
        "op\x07",
        "VIN\x1dV\x00123",  # GS V NUL: the ESC/POS full cut
        "PASS",
        threshold_g=0.4,
        threshold_lo_g=0.38,
        threshold_hi_g=0.42,
        limit_g=0.35,
        plate="AB\r\n12",
    )
    text = render_text(data)
    assert _controls(text) == []
    assert "VIN\\x1dV\\x00123" in text and "North\\x1b[2J" in text


def test_escpos_output_escapes_control_characters(monkeypatch: pytest.MonkeyPatch) -> None:
    sent: list[str] = []

    class FakePrinter:
        def text(self, s: str) -> None:
            sent.append(s)

        def cut(self) -> None:
            sent.append("<cut>")

        def close(self) -> None:
            pass

    backend = EscPosBackend("file:/dev/null")
    monkeypatch.setattr(backend, "_open", lambda: FakePrinter())
    backend.print_ticket(PrintJob("t", "plate AB\x1dV\x00\nline\x1b@", None))
    assert sent[-1] == "<cut>" and _controls("".join(sent[:-1])) == []


def test_inspection_refuses_control_characters_in_the_vehicle_id() -> None:
    from station.errors import InputError
    from tests.test_sequencer import FakeDeck, make_inspection

    deck = FakeDeck()
    insp = make_inspection(deck)
    try:
        for vid in ("AB\x1b[2J", "AB\x1dV\x00", "AB\u202e12"):
            with pytest.raises(InputError, match="control character"):
                insp.start(vid, "general", "op")
    finally:
        insp.close()


def test_escape_control_is_reversible_enough_to_read() -> None:
    assert escape_control("A\x1bB\u202eC") == "A\\x1bB\\u202eC"
    assert escape_control("plain ÅÖ text") == "plain ÅÖ text"


# --- station replay says when the limits differ ------------------------------------------------------------------


def test_replay_says_when_the_recording_limits_differ_from_the_station(
    tmp_path: Path, rec_dict: dict[str, Any], capsys: Any
) -> None:
    doc = json.loads(json.dumps(rec_dict))
    doc["station"]["thresholds"] = {"general": {"threshold_g": 0.30, "source": "old rule"}}
    p = _file(tmp_path, "r.json", json.dumps(doc))
    assert main(["replay", str(p), "--mc", "50"]) == 0
    out = capsys.readouterr().out
    assert "limit 0.30 g: old rule" in out
    assert "class general: 0.30 g in the recording, 0.35 g at this station" in out
    assert main(["replay", str(p), "--mc", "50", "--station-thresholds", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["limit_g"] == 0.35 and d["judged_by"] == "station" and len(d["threshold_differences"]) == 1
    assert not math.isnan(d["limit_g"])
