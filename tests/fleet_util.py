"""Small sealed station logs for the fleet tests, built without a deck (fast): inspections with raw samples,
results, printed tickets (text + PDF), a calibration and a station-level event, all sealed, signed, anchored."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

from station.log.repository import LogRepository
from station.log.seal import seal_text
from station.log.writer import Sample, SampleWriter
from tests.test_log_models import FRONT_AXLES, TRAILER_AXLES, samples

TICKET = "TILT-DECK TICKET\nplate {plate}\nthreshold 0.370 g\n{seal}\n"


def add_inspection(
    repo: LogRepository,
    station_id: str,
    plate: str,
    *,
    n_samples: int = 30,
    load_scale: float = 1.0,
    zs3_m: float = 1.95,
) -> int:
    """One closed, sealed inspection with a ticket (text and PDF); loads in N, CG heights in m."""
    iid = repo.create_inspection(
        station_id, operator="J. Smith", vehicle_id="VIN-" + plate, plate=plate, vehicle_class="general"
    )
    front = repo.add_group(iid, "front", FRONT_AXLES, zero_high_n=30e3 * load_scale, zero_low_n=31e3 * load_scale)
    trailer = repo.add_group(
        iid, "trailer", TRAILER_AXLES, zero_high_n=100e3 * load_scale, zero_low_n=101e3 * load_scale
    )
    with SampleWriter(repo.engine, batch_size=64) as w:
        for s in samples(iid, trailer, n_samples):
            w.put(s)
        w.put(Sample(iid, front, 0, 0.0, 1.7e9, 0.0, 15e3, 15e3, 15.5e3, 15.5e3, "static"))
    repo.add_event(iid, "transition", "identify -> front_on_strip", state="identify")
    repo.add_result(
        iid,
        {
            "threshold_g": 0.37,
            "verdict": "PASS",
            "zs3_model_m": zs3_m,
            "cg": [{"group": "trailer", "apparent_z_m": zs3_m + 0.1, "model_z_m": zs3_m}],
        },
        software_version="0.1",
        config_hash="c0ffee" * 10 + "abcd",
    )

    def finish(seal_hash: str, seq: int) -> tuple[str, bytes]:
        text = TICKET.format(plate=plate, seal=seal_text(seal_hash, seq))
        return text, b"%PDF-1.4\n" + text.encode() + b"\n%%EOF\n"

    repo.close_and_seal(iid, "PASS", ticket_text=TICKET.format(plate=plate, seal=seal_text(None, None)), finish=finish)
    return iid


_TEMPLATES: dict[tuple[object, ...], Path] = {}


def make_station_log(
    path: Path, station_id: str = "ST-01", plates: tuple[str, ...] = ("A1", "B2", "C3"), **kw: float
) -> Path:
    """A sealed log at ``path`` (key and anchor beside it, in ``path``'s folder); returns the path.

    Built once per set of arguments and process, then copied (the files are the station's, byte for byte): the
    copies of one template share its station key."""
    key = (path.name, station_id, plates, tuple(sorted(kw.items())))
    template = _TEMPLATES.get(key)
    if template is None:
        folder = tempfile.mkdtemp(prefix="fleet-log-")
        atexit.register(shutil.rmtree, folder, True)
        template = Path(folder) / path.name
        with LogRepository.open(template) as repo:
            repo.ensure_station(station_id, f"Station {station_id}", "0.1")
            for plate in plates:
                add_inspection(repo, station_id, plate, **kw)  # type: ignore[arg-type]
            repo.add_calibration(station_id, "span", "high_front", 1.0021, "A. Tech")
            repo.add_event(None, "note", "station-level note", station_id=station_id)
        _TEMPLATES[key] = template
    path.parent.mkdir(parents=True, exist_ok=True)
    for f in template.parent.iterdir():
        if f.is_file() and not f.name.endswith(".lock"):
            shutil.copy2(f, path.parent / f.name)
    return path
