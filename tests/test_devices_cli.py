"""`station devices` and the station config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from station.cli import main
from station.config import StationConfigError, load_station_config


def test_devices_sim_json_shows_all_four_healthy(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["devices", "--sim", "--json", "--time-scale", "2"])
    report = json.loads(capsys.readouterr().out)
    assert set(report["devices"]) == {"drive", "inclinometer", "strip", "loadcells"}
    bad = {k: v.get("last_error") for k, v in report["devices"].items() if not v["healthy"]}
    assert not bad and rc == 0
    assert report["devices"]["drive"]["identity"]["device_name"] == "TD-JD402 jack drive"
    assert report["devices"]["inclinometer"]["readings"]["angle_deg"] == pytest.approx(0.05, abs=0.02)
    assert report["devices"]["loadcells"]["readings"]["high_front_n"] == pytest.approx(4000.0, abs=20.0)


def test_devices_without_sim_uses_the_configured_hardware(capsys: pytest.CaptureFixture[str]) -> None:
    # the default config is the real station: socketcan can0, which this machine does not have
    rc = main(["devices"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "cannot open CAN interface 'socketcan' channel 'can0'" in err and "Traceback" not in err


def test_devices_on_a_missing_serial_port_fails_with_a_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from station.cli import sim_deck

    deck, bridge = sim_deck.start(None, None, 1.0, 0, 0)
    try:
        cfg = tmp_path / "station.toml"
        text = (
            Path("config/station.toml").read_text().replace('can_interface = "socketcan"', 'can_interface = "remote"')
        )
        text = text.replace('can_channel = "can0"', f'can_channel = "{bridge.url}"')
        cfg.write_text(text.replace('serial_port = "/dev/ttyUSB0"', 'serial_port = "/dev/nonexistent-tty9"'))
        rc = main(["devices", "--config", str(cfg)])
    finally:
        bridge.close()
        deck.stop()
    err = capsys.readouterr().err
    assert rc == 2
    assert "cannot open the load-cell serial port '/dev/nonexistent-tty9'" in err and "Traceback" not in err


def test_config_errors_name_the_key(tmp_path: Path) -> None:
    base = Path("config/station.toml").read_text()
    cases = {
        "max_angle_deg = 7.5": ("max_angle_deg = 9.0", r"\[deck\] max_angle_deg"),
        "node_id = 16": ("node_id = 5", "node_id"),
        'backend = "file"': ('backend = "fax"', r"\[ticket\] backend"),
        "pitch_m = 0.012": ('pitch_m = "wide"', r"\[strip\] pitch_m"),
    }
    for old, (new, pattern) in cases.items():
        p = tmp_path / "bad.toml"
        p.write_text(base.replace(old, new))
        with pytest.raises(StationConfigError, match=pattern):
            load_station_config(p)


def test_default_config_loads() -> None:
    c = load_station_config()
    assert c.drive.node_id == 5 and c.inclinometer.node_id == 16 and c.strip.node_id == 32
    assert c.thresholds["general"].threshold_g == 0.35 and c.tilt.target_deg == 6.0
    assert c.loadcells.channel_map == (0, 1, 2, 3)


def test_sim_deck_process_is_reachable_over_loopback(tmp_path: Path) -> None:
    from station.cli import sim_deck
    from station.config import station_config_from_mapping
    from station.hardware import build_hardware

    deck, bridge = sim_deck.start(None, None, 2.0, 0, 0)
    try:
        assert bridge.url.startswith("ws://127.0.0.1:") and deck.serial_url.startswith("socket://127.0.0.1:")
        import tomllib

        data = tomllib.loads(Path("config/station.toml").read_text())
        data["hardware"].update(
            kind="canopen+serial",
            can_interface="remote",
            can_channel=bridge.url,
            serial_port=deck.serial_url,
            time_scale=2.0,
        )
        hw = build_hardware(station_config_from_mapping(data, "test"))
        try:
            hw.clock.sleep_s(0.5)
            assert hw.drive.read_identity().product_code == 0x402
            assert all(d.health().healthy for d in (hw.drive, hw.inclinometer, hw.strip))
            assert hw.loadcells.last is not None
            hw.drive.enable()
            hw.drive.set_velocity(0.01)
            hw.clock.sleep_s(0.5)
            assert deck.truth().jack_velocity_m_s > 0.0
        finally:
            hw.close()
    finally:
        bridge.close()
        deck.stop()


def test_devices_watch_refreshes_until_ctrl_c(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from station.cli import devices

    pauses: list[float] = []

    def pause(s: float) -> None:
        pauses.append(s)
        if len(pauses) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(devices, "_pause", pause)
    rc = main(["devices", "--sim", "--watch", "--interval", "0.2", "--time-scale", "2"])
    out = capsys.readouterr().out
    assert rc == 0 and pauses == [0.2, 0.2]
    # report, pause, report, pause -> Ctrl-C: two reports
    assert out.count("\ndrive ") == 2 and out.count("all devices healthy") + out.count("NOT all devices") == 2
