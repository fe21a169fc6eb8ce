"""What the station assumes and what each assumption costs: for Test #1 and Test #2, every parameter the station
does not measure (a default, a catalogue value, a typical constant), its stated precision, and the change of the
threshold at -/+ that precision with ZS3 re-inferred from the same tilt (the analysis' own tornado list).

Writes the table into docs/measurement.md between the markers and prints it.
Usage: .venv/bin/python scripts/assumed_parameters.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from model.analysis import AnalysisOptions, analyse  # noqa: E402
from model.recording import OperatorEntries  # noqa: E402
from model.synthetic import simulate_recording  # noqa: E402
from model.vehicle import load_vehicle_toml  # noqa: E402

DOC = ROOT / "docs" / "measurement.md"
BEGIN, END = "<!-- assumed-parameters:begin -->", "<!-- assumed-parameters:end -->"
ENTRIES = OperatorEntries(
    tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
    suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
    front_axle_capacity_kg=5500,
    axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
)


def table() -> str:
    rows: dict[str, dict[str, object]] = {}
    for name in ("test1", "test2"):
        v = load_vehicle_toml(ROOT / "config" / "vehicles" / f"{name}.toml")
        r = analyse(simulate_recording(v, ENTRIES, seed=1), options=AnalysisOptions(mc_samples=100))
        assert r.estimate is not None, r.reason
        for t in r.tornado:
            p = r.estimate.parameters.get(t.parameter)
            if p is None or p.source in ("measured", "operator"):
                continue
            row = rows.setdefault(
                t.parameter, {"desc": t.description, "rule": p.rule, "src": p.source, "prec": t.precision_rel}
            )
            row[name] = 100 * t.effect_g / r.threshold_g
    lines = [
        "| parameter | what | rule (source) | precision | Test #1 effect | Test #2 effect |",
        "|---|---|---|---:|---:|---:|",
    ]
    order = sorted(rows, key=lambda k: -max(float(rows[k].get("test1", 0.0)), float(rows[k].get("test2", 0.0))))  # type: ignore[arg-type]
    for k in order:
        r_ = rows[k]
        t1, t2 = r_.get("test1"), r_.get("test2")
        lines.append(
            f"| {k} | {r_['desc']} | {r_['rule']} ({r_['src']}) | {100 * float(r_['prec']):.1f}% "  # type: ignore[arg-type]
            f"| {'-' if t1 is None else f'+/-{t1:.2f}%'} | {'-' if t2 is None else f'+/-{t2:.2f}%'} |"
        )
    return "\n".join(lines)


def main() -> None:
    text = table()
    print(text)
    doc = DOC.read_text()
    if BEGIN in doc and END in doc:
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        DOC.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


if __name__ == "__main__":
    main()
