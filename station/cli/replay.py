"""`station replay RECORDING`: the whole analysis of one recorded inspection (docs/recording-format.md)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from typing import Any

from model.analysis import DEFAULT_THRESHOLDS, AnalysisOptions, AnalysisResult, Threshold, analyse, recorded_thresholds
from model.inputs import escape_control
from model.recording import Recording, load_recording
from station.cli import UsageError

HELP = "re-analyse a recorded inspection: CG heights, vehicle, threshold with interval, verdict"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", help="recording JSON (station review export ID --format json)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--mc", type=int, default=AnalysisOptions().mc_samples, metavar="N", help="Monte Carlo draws")
    p.add_argument("--rigid", action="store_true", help="give the apparent CG height to the model (report's way)")
    p.add_argument(
        "--config", metavar="FILE", help="this station's config, to compare limits (default config/station.toml)"
    )
    p.add_argument(
        "--station-thresholds",
        action="store_true",
        help="judge by this station's limits instead of those the recording carries",
    )


def threshold_differences(rec: Recording, station: Mapping[str, Any]) -> list[str]:
    """Where the limits the recording carries (or the built-in defaults it falls back to) differ from this station's
    ``[thresholds]`` (name -> object with threshold_g), one line per class."""
    recorded = recorded_thresholds(rec)
    theirs: Mapping[str, Threshold] = recorded if recorded is not None else DEFAULT_THRESHOLDS
    what = "the recording" if recorded is not None else "the built-in defaults (the recording carries none)"
    out = []
    for name in sorted(theirs):
        a = theirs[name].limit_g if name in theirs else None
        b = float(station[name].threshold_g) if name in station else None
        if a is None or b is None or abs(a - b) > 1e-9:
            sa = "-" if a is None else f"{a:.2f} g"
            sb = "-" if b is None else f"{b:.2f} g"
            out.append(f"class {name}: {sa} in {what}, {sb} at this station")
    return out


def _fmt(x: Any, unit: str = "", nd: int = 3) -> str:
    return "-" if x is None else f"{x:.{nd}f}{unit}"


def summary(r: AnalysisResult) -> str:
    d = r.to_dict()
    out = []
    if not r.assessed:
        out.append(f"NOT ASSESSED: {r.reason}")
        return "\n".join(out)
    lo, hi = d["interval_g"]
    out.append(f"verdict:    {r.verdict}   (class {r.vehicle_class}, limit {r.limit.limit_g:.2f} g: {r.limit.source})")
    out.append(
        f"threshold:  {r.threshold_g:.3f} g at first wheel lift (axle {r.first_lift_axle}), "
        f"95% interval {_fmt(lo)} - {_fmt(hi)} g"
    )
    wl, wh = d["worst_case_g"]
    out.append(f"            report-style worst-case sum {_fmt(wl)} - {_fmt(wh)} g")
    out.append("CG heights: group          apparent (rigid)   model-consistent sprung mass")
    for c in d["cg"]:
        flag = "" if c["rigid_body_ok"] else "  (not rigid: " + c["rigid_body_reason"] + ")"
        out.append(
            f"            {c['group']:<14} {c['apparent_z_m']:.3f} +/- {1.96 * c['apparent_se_m']:.3f} m   "
            f"{_fmt(c['model_z_m'], ' m')}{flag}"
        )
    if r.zs3_model_m is not None and r.threshold_rigid_cg_g is not None:
        out.append(f"            (the apparent height given to the model would give {r.threshold_rigid_cg_g:.3f} g)")
    out.append("what limits the certainty (threshold +/- g at each input's precision):")
    for t in r.tornado[:8]:
        out.append(
            f"            {t.parameter:<8} {t.description:<40} +/-{100 * t.precision_rel:4.1f}%  {t.effect_g:.4f} g"
        )
    wp = d["would_pass"]
    if wp is not None:
        out.append(
            f"would pass: trailer sprung-mass CG at or below {wp['zs3_max_m']:.2f} m "
            f"(lower the load by about {wp['lower_load_by_m']:.2f} m)"
        )
    out.append("vehicle (value, source, precision):")
    for k, p in d["parameters"].items():
        v = p["value"]
        val = f"{v:.4g}" if isinstance(v, float) else ("table" if isinstance(v, dict) else str(v))
        out.append(f"            {k:<7} {val:>10} {p['unit']:<8} {p['source']:<10} +/-{100 * p['precision_rel']:.1f}%")
    for n in r.notes:
        out.append(f"note: {n}")
    return "\n".join(out)


def run(args: argparse.Namespace) -> int:
    from station.config import load_station_config

    if not 1 <= args.mc <= 1_000_000:
        raise UsageError(f"--mc {args.mc}: give a number of Monte Carlo draws from 50 to 1000000")
    rec = load_recording(args.recording)
    cfg = load_station_config(args.config)
    station = {k: Threshold(k, t.threshold_g, t.source) for k, t in cfg.thresholds.items()}
    differ = threshold_differences(rec, cfg.thresholds)
    opts = AnalysisOptions(mc_samples=max(int(args.mc), 50), invert=not args.rigid)
    result = analyse(rec, thresholds=station if args.station_thresholds else None, options=opts)
    judged = f"this station's ({cfg.source})" if args.station_thresholds else "the recording's"
    if args.json:
        d = result.to_dict()
        d["threshold_differences"] = differ
        d["judged_by"] = "station" if args.station_thresholds else "recording"
        print(json.dumps(d, indent=1))
    else:
        print("\n".join(escape_control(line) for line in summary(result).splitlines()))
        if differ:
            print(f"note: the limits differ from this station's ({cfg.source}); the verdict uses {judged}:")
            for line in differ:
                print(f"      {line}")
            if not args.station_thresholds:
                print("      pass --station-thresholds to judge by this station's limits")
    return 0
