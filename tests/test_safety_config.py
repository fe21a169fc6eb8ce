"""Config values that would switch a guard off are refused with a message naming the key and its allowed range;
the drive's 16-bit heartbeat-consumer field is never overflowed (issue 14 item 4)."""

from __future__ import annotations

import pytest

from drivers.errors import ConfigurationError
from drivers.jack_drive import consumer_entry
from station.config import SAFETY_RANGES, StationConfigError, load_station_config, station_config_from_mapping

BAD = [
    ("safety", "cargo_shift_share", 10.0),
    ("safety", "angle_disagreement_deg", 1000.0),
    ("safety", "lift_margin_deg", -10.0),
    ("safety", "standstill_max_std_n", 1e12),
    ("safety", "standstill_window_s", 1e12),
    ("safety", "standstill_release_s", 1e12),
    ("safety", "heartbeat_timeout_ms", 1_000_000_000),
    ("safety", "creep_total_frac", 0.9),
    ("safety", "high_side_min_share", 0.0001),
    ("drive", "max_velocity_m_s", 20.0),
    ("drive", "consumer_timeout_ms", 300_000),
    ("loadcells", "rate_hz", 0),
]


@pytest.mark.parametrize(("section", "key", "value"), BAD, ids=[f"{s}.{k}" for s, k, _ in BAD])
def test_a_value_that_switches_a_guard_off_is_refused(section: str, key: str, value: float) -> None:
    with pytest.raises(StationConfigError, match=rf"\[{section}\] {key} = .* outside its allowed range"):
        station_config_from_mapping({section: {key: value}}, "station.toml")


def test_the_standstill_hysteresis_is_read_from_the_file_and_must_be_shorter_than_the_window() -> None:
    """Issue 11 item 13: the release time of the standstill hysteresis is a station setting that reaches the
    inspection; one as long as the window would let a load step at rest pass as standstill, so it is refused."""
    from station.session import inspection_config_from

    cfg = station_config_from_mapping({"safety": {"standstill_release_s": 0.3}}, "station.toml")
    assert inspection_config_from(cfg).safety.standstill_release_s == 0.3
    with pytest.raises(StationConfigError, match=r"standstill_release_s = 1.0 must be shorter than standstill_window"):
        station_config_from_mapping({"safety": {"standstill_release_s": 1.0}}, "station.toml")


def test_the_shipped_config_and_the_defaults_are_inside_every_range() -> None:
    for cfg in (load_station_config(), station_config_from_mapping({}, "defaults")):
        for (section, key), (lo, hi, _) in SAFETY_RANGES.items():
            assert lo <= getattr(getattr(cfg, section), key) <= hi, (section, key)


def test_every_range_is_documented() -> None:
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "hardware.md").read_text(encoding="utf-8")
    for section, key in SAFETY_RANGES:
        assert f"`[{section}] {key}`" in doc, (section, key)


def test_the_consumer_entry_is_masked_into_its_16_bit_field() -> None:
    assert consumer_entry(127, 300) == (127 << 16) | 300
    assert consumer_entry(127, 0xFFFF) >> 16 == 127  # the timeout never spills into the node id
    for node, ms in ((127, 300_000), (127, 0), (0, 300), (128, 300)):
        with pytest.raises(ConfigurationError):
            consumer_entry(node, ms)


def test_config_hash_names_the_config_and_catalogues_in_use(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from station.config import DEFAULT_PATH, config_hash, load_station_config

    base = config_hash(load_station_config())
    assert len(base) == 64 and int(base, 16) >= 0
    assert config_hash(load_station_config()) == base  # the same files: the same hash
    edited = tmp_path / "station.toml"
    edited.write_text(DEFAULT_PATH.read_text().replace("target_deg = 6.0", "target_deg = 5.5"))
    assert config_hash(load_station_config(edited)) != base
