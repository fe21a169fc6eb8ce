"""Training and test scenarios (config/scenarios/*.toml): the true vehicle, how it sits on its axles, what the
operator enters in --auto mode, sensor realism and optional faults.

A scenario file::

    name = "test2"
    title = "..."
    vehicle = "../vehicles/test2.toml"   # or an inline [vehicle] table (+ units, [[spring]]) as in that file
    vehicle_class = "general"            # "general" | "dangerous_goods" | "bus"
    expected_verdict = "FAIL"            # optional: "PASS" | "FAIL" | "REFER"

    [layout]                             # the axles, for the simulated strip and scale
    contact_patch_length_m = 0.20
    lateral_offset_m = 0.04              # where the driver puts the vehicle across the deck, m
    approach_speed_m_s = 1.5
    [layout.front]                       # one table per group: front, tractor_rear, trailer
    behind_front_m = [0.0]               # each axle's distance behind the front axle, m
    tyre_width_m = 0.279
    # inner_half_track_m / dual_spacing_m: taken from the vehicle's T and A (may be given: must agree)

    [entries]                            # model.recording.OperatorEntries, as the sim types them
    [sensors]                            # load_noise_fs, load_drift_fs_per_min, tilt_offset_deg, tilt_lag_s
    [[faults]]                           # sim/faults.py tables

Every problem raises ScenarioError naming the file and the key.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from model.inputs import UserInputError, number, read_toml
from model.recording import GROUP_NAMES, AxleGeometry, OperatorEntries, entries_from_mapping
from model.vehicle import Vehicle, VehicleError, load_vehicle_toml, vehicle_from_mapping, vehicle_to_mapping
from model.verdict import Verdict
from sim.faults import Fault, FaultConfigError, fault_from_mapping
from sim.vehicle_motion import (
    AxleLayout,
    LayoutError,
    ScaleSection,
    StripPlacement,
    VehicleLayout,
    VehicleMotion,
    axle_tyres,
)

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "config" / "scenarios"
CATALOG_DIR = ROOT / "config" / "catalog"
VEHICLE_CLASSES = ("general", "dangerous_goods", "bus")
VERDICTS = tuple(v.value for v in Verdict if v.decided)  # what a scenario may expect
GEOMETRY_TOL_M = 0.001  # layout T/A given in a scenario must match the vehicle's to 1 mm
_TOP_KEYS = {
    "name",
    "title",
    "description",
    "vehicle",
    "units",
    "spring",
    "vehicle_class",
    "expected_verdict",
    "layout",
    "entries",
    "sensors",
    "faults",
}
_GROUP_INDEX = {"front": 1, "tractor_rear": 2, "trailer": 3}


class ScenarioError(UserInputError):
    """A scenario that cannot be used; the message names the file and the key and says what to do."""


@dataclass(frozen=True)
class SensorRealism:
    """Imperfections of the simulated sensors."""

    load_noise_fs: float = 0.0  # 1-sigma load-cell noise, fraction of full scale
    load_drift_fs_per_min: float = 0.0  # load-cell zero drift, fraction of full scale per minute
    tilt_offset_deg: float = 0.0  # inclinometer mounting offset, deg
    tilt_lag_s: float = 0.0  # inclinometer first-order lag time constant, s


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario. ``vehicle`` is the true roll-model vehicle; ``layout`` its axles for the sim."""

    name: str
    title: str
    description: str
    source: str  # the file it came from
    vehicle: Vehicle
    vehicle_source: str  # the vehicle file, or "inline"
    vehicle_class: str
    layout: VehicleLayout
    lateral_offset_m: float
    approach_speed_mps: float
    entries: OperatorEntries
    sensors: SensorRealism = field(default_factory=SensorRealism)
    faults: tuple[Fault, ...] = ()
    expected_verdict: str | None = None

    def motion(self, x_front_m: float = 0.0, max_accel_mps2: float = 0.8) -> VehicleMotion:
        """A VehicleMotion of this vehicle with its front axle at ``x_front_m`` (m) and the scenario's offset."""
        return VehicleMotion(
            self.layout, x_front_m=x_front_m, lateral_offset_m=self.lateral_offset_m, max_accel_mps2=max_accel_mps2
        )

    def true_axles(self) -> dict[str, tuple[AxleGeometry, ...]]:
        """The true axle geometry per group, as the strip decoder should find it."""
        out: dict[str, tuple[AxleGeometry, ...]] = {}
        for g in self.layout.groups:
            idx = self.layout.group_axles(g)
            geo = []
            for j, k in enumerate(idx):
                a = self.layout.axles[k]
                ys = [t.centre_m for t in a.tyres]
                per_side = len(ys) // 2
                left_c = sum(ys[:per_side]) / per_side
                right_c = sum(ys[per_side:]) / per_side
                geo.append(
                    AxleGeometry(
                        track_m=right_c - left_c,
                        dual_spacing_m=0.0 if per_side == 1 else ys[1] - ys[0],
                        tyres_per_side=per_side,
                        inner_half_track_m=(ys[per_side] - ys[per_side - 1]) / 2,
                        spacing_to_previous_m=None
                        if j == 0
                        else a.behind_front_m - self.layout.axles[idx[j - 1]].behind_front_m,
                    )
                )
            out[g] = tuple(geo)
        return out

    def true_threshold_g(self) -> float:
        """The true vehicle's rollover threshold (lateral acceleration at first wheel lift, g): solved on call."""
        from model.rollover import solve

        return solve(self.vehicle).threshold_g

    def truth(self) -> dict[str, Any]:
        """The true values for Recording.truth (JSON-ready)."""
        return {
            "scenario": self.name,
            "vehicle_title": self.vehicle.title,
            "vehicle_class": self.vehicle_class,
            "vehicle": vehicle_to_mapping(self.vehicle, "SI"),
            "axles": {g: [a.__dict__.copy() for a in axles] for g, axles in self.true_axles().items()},
            "group_loads_kg": {
                "front": self.vehicle.WAXL1,
                "tractor_rear": self.vehicle.WAXL2,
                "trailer": self.vehicle.WAXL3,
            },
            "expected_verdict": self.expected_verdict,
        }


# --- loading ------------------------------------------------------------------------------------------------


def _num(x: Any, where: str, lo: float | None = None, hi: float | None = None) -> float:
    return number(x, where, ScenarioError, lo=lo, hi=hi)


def _table(d: Mapping[str, Any], key: str, where: str, required: bool = True) -> Mapping[str, Any]:
    t = d.get(key)
    if t is None and not required:
        return {}
    if not isinstance(t, Mapping):
        raise ScenarioError(f"{where}: missing [{key}] table" if t is None else f"{where}: '{key}' must be a table")
    return t


def _unknown(d: Mapping[str, Any], allowed: set[str], where: str) -> None:
    extra = set(d) - allowed
    if extra:
        raise ScenarioError(
            f"{where}: unknown key(s) {', '.join(sorted(extra))} (allowed: {', '.join(sorted(allowed))})"
        )


def _catalog_ids(catalog_dir: Path) -> tuple[dict[str, set[str]], set[str]]:
    """Suspension id -> positions, and tyre codes, from the catalogues (and their .local files)."""
    susp: dict[str, set[str]] = {}
    tyres: set[str] = set()
    for stem, key in (("suspensions", "suspension"), ("tyres", "tyre")):
        for p in (catalog_dir / f"{stem}.toml", catalog_dir / f"{stem}.local.toml"):
            if not p.exists():
                continue
            data = read_toml(p, "catalogue", ScenarioError)
            listed = data.get(key, [])
            for e in listed if isinstance(listed, list) else []:
                if not isinstance(e, Mapping):
                    continue
                if key == "suspension":
                    ids = [e.get("id"), *e.get("aliases", [])]
                    for i in ids:
                        if isinstance(i, str):
                            susp[i] = set(e.get("positions", GROUP_NAMES[1:]))
                elif isinstance(e.get("code"), str):
                    tyres.add(e["code"])
    return susp, tyres


def _entries(d: Mapping[str, Any], where: str, catalog_dir: Path) -> OperatorEntries:
    allowed = set(OperatorEntries.__dataclass_fields__)
    _unknown(d, allowed, where)
    entries_from_mapping(d, where, ScenarioError)  # types, shapes and the entry ranges (model.entry_ranges) first
    susp_ids, tyre_codes = _catalog_ids(catalog_dir)
    for key in ("tyres", "suspensions", "spring_spacing_m", "axle_rating_kg", "spring_curves", "leaf_springs"):
        t = d.get(key, {})
        if not isinstance(t, Mapping):
            raise ScenarioError(f"{where}.{key}: must be a table keyed by group ({', '.join(GROUP_NAMES)})")
        for g in t:
            if g not in GROUP_NAMES:
                raise ScenarioError(f"{where}.{key}: unknown group {g!r}; use {', '.join(GROUP_NAMES)}")
    for g, code in d.get("tyres", {}).items():
        if tyre_codes and code not in tyre_codes:
            raise ScenarioError(
                f"{where}.tyres.{g}: tyre size {code!r} is not in the tyre catalogue ({', '.join(sorted(tyre_codes))})"
            )
    for g, sid in d.get("suspensions", {}).items():
        if g == "front":
            raise ScenarioError(f"{where}.suspensions.front: the front suspension is not identified (rear groups only)")
        if susp_ids and sid not in susp_ids:
            raise ScenarioError(
                f"{where}.suspensions.{g}: {sid!r} is not in the suspension catalogue ({', '.join(sorted(susp_ids))})"
            )
        if susp_ids and g not in susp_ids[sid]:
            raise ScenarioError(f"{where}.suspensions.{g}: {sid!r} is not made for the {g} position")
    if d.get("tractor_size", "large") not in ("small", "large"):
        raise ScenarioError(f'{where}.tractor_size: must be "small" or "large", got {d.get("tractor_size")!r}')
    if d.get("trailer_width", "wide") not in ("wide", "8ft"):
        raise ScenarioError(f'{where}.trailer_width: must be "wide" or "8ft", got {d.get("trailer_width")!r}')
    return entries_from_mapping(d, where, ScenarioError)


def _layout(d: Mapping[str, Any], vehicle: Vehicle, where: str) -> tuple[VehicleLayout, float, float]:
    _unknown(d, {"contact_patch_length_m", "lateral_offset_m", "approach_speed_m_s", *GROUP_NAMES}, where)
    patch = _num(d.get("contact_patch_length_m", 0.20), f"{where}.contact_patch_length_m", 0.05, 0.5)
    offset = _num(d.get("lateral_offset_m", 0.0), f"{where}.lateral_offset_m", -0.5, 0.5)
    speed = _num(d.get("approach_speed_m_s", 1.5), f"{where}.approach_speed_m_s", 0.1, 5.0)
    axles: list[AxleLayout] = []
    for g in GROUP_NAMES:
        gw = f"{where}.{g}"
        t = _table(d, g, where)
        _unknown(t, {"behind_front_m", "tyre_width_m", "inner_half_track_m", "dual_spacing_m"}, gw)
        i = _GROUP_INDEX[g]
        T, A = getattr(vehicle, f"T{i}"), getattr(vehicle, f"A{i}")
        for key, true in (("inner_half_track_m", T), ("dual_spacing_m", A)):
            if key in t and abs(_num(t[key], f"{gw}.{key}") - true) > GEOMETRY_TOL_M:
                sym = f"T{i}" if key == "inner_half_track_m" else f"A{i}"
                raise ScenarioError(
                    f"{gw}.{key} = {t[key]:g} m disagrees with the vehicle's {sym} = {true:.4f} m; "
                    "remove it (it is taken from the vehicle) or fix the vehicle"
                )
        xs = t.get("behind_front_m")
        if not isinstance(xs, list) or not xs:
            raise ScenarioError(f"{gw}.behind_front_m: expected a list of axle positions in m")
        n_expected = 1 if g == "front" else getattr(vehicle, f"NA{i}")
        if len(xs) != n_expected:
            sym = "front axle" if g == "front" else f"NA{i} = {n_expected}"
            raise ScenarioError(f"{gw}.behind_front_m: {len(xs)} axle(s) listed but the vehicle has {sym}")
        width = _num(t.get("tyre_width_m"), f"{gw}.tyre_width_m", 0.15, 0.5)
        for k, x in enumerate(xs):
            axles.append(AxleLayout(g, _num(x, f"{gw}.behind_front_m[{k}]", 0.0, 30.0), axle_tyres(T, A, width)))
    try:
        return VehicleLayout(tuple(axles), patch), offset, speed
    except LayoutError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def scenario_from_mapping(
    data: Mapping[str, Any], source: str = "scenario", base_dir: Path | None = None, catalog_dir: Path = CATALOG_DIR
) -> Scenario:
    """Build a Scenario from parsed TOML; ``base_dir`` resolves a relative vehicle file."""
    _unknown(data, _TOP_KEYS, source)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{source}: 'name' must be a non-empty string")
    vref = data.get("vehicle")
    try:
        if isinstance(vref, str):
            vpath = (base_dir or Path.cwd()) / vref
            vehicle = load_vehicle_toml(vpath)
            vsource = str(vpath)
        elif isinstance(vref, Mapping):
            inline = {k: data[k] for k in ("units", "spring") if k in data}
            inline["vehicle"] = vref
            inline["title"] = data.get("title", name)
            vehicle = vehicle_from_mapping(inline, f"{source} [vehicle]")
            vsource = "inline"
        else:
            raise ScenarioError(
                f"{source}: 'vehicle' must be a file (vehicle = \"../vehicles/x.toml\") or an inline [vehicle] table"
            )
    except VehicleError as exc:
        raise ScenarioError(f"{source}: vehicle: {exc.user_message}") from None
    vclass = data.get("vehicle_class", "general")
    if vclass not in VEHICLE_CLASSES:
        raise ScenarioError(f"{source}: vehicle_class must be one of {', '.join(VEHICLE_CLASSES)}, got {vclass!r}")
    verdict = data.get("expected_verdict")
    if verdict is not None and verdict not in VERDICTS:
        raise ScenarioError(f"{source}: expected_verdict must be one of {', '.join(VERDICTS)}, got {verdict!r}")
    layout, offset, speed = _layout(_table(data, "layout", source), vehicle, f"{source} [layout]")
    entries = _entries(_table(data, "entries", source), f"{source} [entries]", catalog_dir)
    s = _table(data, "sensors", source, required=False)
    _unknown(s, set(SensorRealism.__dataclass_fields__), f"{source} [sensors]")
    sensors = SensorRealism(
        load_noise_fs=_num(s.get("load_noise_fs", 0.0), f"{source} [sensors].load_noise_fs", 0.0, 0.05),
        load_drift_fs_per_min=_num(
            s.get("load_drift_fs_per_min", 0.0), f"{source} [sensors].load_drift_fs_per_min", -0.01, 0.01
        ),
        tilt_offset_deg=_num(s.get("tilt_offset_deg", 0.0), f"{source} [sensors].tilt_offset_deg", -2.0, 2.0),
        tilt_lag_s=_num(s.get("tilt_lag_s", 0.0), f"{source} [sensors].tilt_lag_s", 0.0, 2.0),
    )
    raw_faults = data.get("faults", [])
    if not isinstance(raw_faults, list):
        raise ScenarioError(f"{source}: 'faults' must be an array of tables ([[faults]])")
    faults: list[Fault] = []
    for k, f in enumerate(raw_faults):
        if not isinstance(f, Mapping):
            raise ScenarioError(f"{source}: faults[{k}] is not a table")
        try:
            faults.append(fault_from_mapping(f, f"{source} faults[{k}]"))
        except FaultConfigError as exc:
            raise ScenarioError(exc.user_message) from None
    return Scenario(
        name=name,
        title=str(data.get("title", name)),
        description=str(data.get("description", "")),
        source=source,
        vehicle=vehicle,
        vehicle_source=vsource,
        vehicle_class=vclass,
        layout=layout,
        lateral_offset_m=offset,
        approach_speed_mps=speed,
        entries=entries,
        sensors=sensors,
        faults=tuple(faults),
        expected_verdict=verdict,
    )


def scenario_names(directory: Path = SCENARIO_DIR) -> list[str]:
    """Names of the scenarios in a directory (file stems), sorted."""
    return sorted(p.stem for p in directory.glob("*.toml"))


def load_scenario(
    name_or_path: str | Path, directory: Path = SCENARIO_DIR, catalog_dir: Path = CATALOG_DIR
) -> Scenario:
    """Load a scenario by name (config/scenarios/NAME.toml) or by path."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = directory / f"{name_or_path}.toml"
        if "\0" in str(name_or_path) or not p.exists():
            known = ", ".join(scenario_names(directory)) or "none"
            raise ScenarioError(f"no scenario named {name_or_path!r} (known: {known})")
    data = read_toml(p, "scenario", ScenarioError)
    return scenario_from_mapping(data, str(p), p.parent, catalog_dir)


# --- a simulated deck carrying a scenario's vehicle -----------------------------------------------------------

DEFAULT_STRIP_X_M = 3.0  # config/station.toml [deck] strip_x_m
DEFAULT_SCALE_START_M = 4.0  # [deck] scale_start_x_m
DEFAULT_SCALE_END_M = 12.0  # [deck] scale_end_x_m


def on_pad(motion: VehicleMotion, scale: ScaleSection) -> dict[str, tuple[float, float]]:
    """Groups on the pads for sim.pad_loads: group -> (load centre ahead of the rear cell line in m, share of the
    group's load on the pads = the fraction of its axles fully on them)."""
    on = set(motion.axles_on_scale(scale))
    out: dict[str, tuple[float, float]] = {}
    for g in motion.layout.groups:
        idx = [k for k in motion.layout.group_axles(g) if k in on]
        if idx:
            centre = sum(motion.axle_x_m(k) for k in idx) / len(idx)
            out[g] = (centre - scale.start_m, len(idx) / len(motion.layout.group_axles(g)))
    return out


def build_sim_deck(
    name: str,
    config: Any,
    *,
    strip_x_m: float = DEFAULT_STRIP_X_M,
    scale_start_m: float = DEFAULT_SCALE_START_M,
    scale_end_m: float = DEFAULT_SCALE_END_M,
    x_front_m: float | None = None,
) -> Any:
    """A SimDeck (not started) with the scenario's vehicle standing before the strip (front axle 1 m before it
    unless ``x_front_m`` is given, m), its pad loads from sim.pad_loads, its sensor realism and its faults.
    ``config`` is a sim.deck.SimDeckConfig."""
    from dataclasses import replace

    from sim.deck import SimDeck
    from sim.pad_loads import PadLoadModel

    s = load_scenario(name)
    cfg = replace(
        config,
        inclinometer_offset_deg=s.sensors.tilt_offset_deg,
        inclinometer_tau_s=s.sensors.tilt_lag_s,
        faults=tuple(config.faults) + s.faults,
    )
    scale = ScaleSection(scale_start_m, scale_end_m)
    motion = s.motion(x_front_m=strip_x_m - 1.0 if x_front_m is None else x_front_m)
    loads = PadLoadModel(
        s.vehicle,
        pad_tare_n=cfg.pad_tare_high_n,
        cell_spacing_m=scale_end_m - scale_start_m,
        full_scale_n=cfg.full_scale_n,
        noise_fraction=s.sensors.load_noise_fs,
        drift_n_per_s=abs(s.sensors.load_drift_fs_per_min) * cfg.full_scale_n / 60.0,
        seed=cfg.seed,
    )

    def pad_loads(world: Any) -> tuple[float, float, float, float]:
        c = loads.loads(world.deck_angle_rad, on_pad(motion, scale), world.t_s)
        return (c.high_front_n, c.high_rear_n, c.low_front_n, c.low_rear_n)

    def cargo_shift(fault: Any) -> None:
        """A CARGO_SHIFT fault starts (shift the groups it names, or those on the pads) or ends (None)."""
        if fault is None:
            loads.clear_cargo_shift()
            return
        groups = [fault.target] if fault.target in GROUP_NAMES else list(on_pad(motion, scale))
        for g in groups:
            loads.shift_cargo(g, fault.param("dy_m", 0.1))

    logger.info("sim deck with scenario %s (%s)", s.name, s.title)
    deck = SimDeck(cfg, vehicle=motion, pad_load_model=pad_loads, strip_placement=StripPlacement(x_m=strip_x_m))
    deck.world.cargo_shift_hook = cargo_shift
    return deck
