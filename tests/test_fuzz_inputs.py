"""Fuzzing every file loader and the recording reader: a mutated file gives a value or an error carrying a
``user_message``, never a traceback (issue 14, item 11).

The mutations are those of the 1,200-case campaign: truncation, byte flips, invalid UTF-8, deep nesting, huge
integers, NaN and infinity, wrong types, wrong shapes (a table where a number was, a key dropped or repeated), and
swapped fields or columns. Hypothesis is derandomized with a bounded number of examples and no deadline: the same
cases every run, whatever the host's speed.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model.precision import load_precisions
from model.recording import load_recording
from model.suspensions import load_suspension_file
from model.synthetic import TiltProfile, simulate_recording
from model.tyres import load_tyre_catalog
from model.vehicle import load_vehicle_toml
from sim.scenarios import load_scenario
from station.cli import main
from station.config import load_station_config
from station.errors import UserFacingError

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config"

FUZZ = settings(
    derandomize=True,
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
)

# values a mutation puts where a value was (TOML literals): NaN / inf, huge and negative numbers, wrong types and
# shapes, control characters, deep nesting
TOML_VALUES = [
    "nan",
    "inf",
    "-inf",
    "+nan",
    "9" * 400,
    "-" + "9" * 25,
    "9" * 5000,
    "1e400",
    "1e308",
    "-1e308",
    "1e-320",
    "0",
    "-1",
    "0.0",
    "92233720368547758070",
    '"text"',
    '""',
    '"\\u001b[2J\\u001dV"',
    "true",
    "[]",
    "[1, 2]",
    '["a", 1]',
    "{}",
    "{ a = 1 }",
    "1979-05-27T07:32:00Z",
    "[" * 50 + "]" * 50,
    "[" * 3000 + "]" * 3000,
]
BAD_UTF8 = [b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xe2\x82", b"\x00", b"\xef\xbb\xbf"]


def _lines(text: str) -> list[str]:
    return text.split("\n")


def mutate_text_file(data: st.DataObject, base: bytes, values: list[str], assign: re.Pattern[str]) -> bytes:
    """One to three mutations of a line-oriented text file (TOML or CSV)."""
    out = base
    for op in data.draw(st.lists(st.sampled_from(OPS), min_size=1, max_size=3), label="ops"):
        if op == "truncate":
            out = out[: data.draw(st.integers(0, len(out)))]
        elif op == "flip" and out:
            i = data.draw(st.integers(0, len(out) - 1))
            out = out[:i] + bytes([data.draw(st.integers(0, 255))]) + out[i + 1 :]
        elif op == "bad_utf8":
            i = data.draw(st.integers(0, len(out)))
            out = out[:i] + data.draw(st.sampled_from(BAD_UTF8)) + out[i:]
        else:
            text = out.decode("utf-8", "replace")
            lines = _lines(text)
            if not lines:
                continue
            k = data.draw(st.integers(0, len(lines) - 1))
            if op == "value":
                cand = [j for j, line in enumerate(lines) if assign.match(line)]
                if cand:
                    j = data.draw(st.sampled_from(cand))
                    m = assign.match(lines[j])
                    assert m is not None
                    lines[j] = m.group(1) + data.draw(st.sampled_from(values))
            elif op == "drop":
                del lines[k]
            elif op == "dup":
                lines.insert(k, lines[k])
            elif op == "swap":
                cand = [j for j, line in enumerate(lines) if assign.match(line)]
                if len(cand) >= 2:
                    a, b = data.draw(st.sampled_from(cand)), data.draw(st.sampled_from(cand))
                    ma, mb = assign.match(lines[a]), assign.match(lines[b])
                    assert ma is not None and mb is not None
                    lines[a] = ma.group(1) + lines[b][mb.end(1) :]
                    lines[b] = mb.group(1) + lines[a][ma.end(1) :] if a != b else lines[b]
            elif op == "table":  # a table header turned into an array of tables, or the reverse
                lines[k] = (
                    lines[k].replace("[[", "[").replace("]]", "]")
                    if "[[" in lines[k]
                    else lines[k].replace("[", "[[").replace("]", "]]")
                )
            out = "\n".join(lines).encode("utf-8")
    return out


OPS = ["truncate", "flip", "bad_utf8", "value", "value", "value", "drop", "dup", "swap", "table"]
TOML_ASSIGN = re.compile(r"^(\s*[A-Za-z0-9_.\"-]+\s*=\s*)\S")


def expect_no_traceback(load: Callable[[], Any]) -> None:
    """The loader returns, or raises an error the CLI shows as a message (a UserFacingError's ``user_message``)."""
    try:
        load()
    except Exception as exc:  # noqa: BLE001 - the point: anything without a user message is a traceback
        assert isinstance(exc, UserFacingError), f"traceback: {type(exc).__name__}: {exc!r}"[:2000]
        assert isinstance(exc.user_message, str) and exc.user_message.strip(), repr(exc)


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fuzz")
    (d / "scenarios").mkdir()
    (d / "vehicles").mkdir()
    shutil.copy(CONFIG / "vehicles" / "test1.toml", d / "vehicles" / "test1.toml")
    return d


TOML_LOADERS: dict[str, tuple[Path, str, Callable[[Path], Any]]] = {
    "vehicle": (CONFIG / "vehicles" / "test2.toml", "v.toml", load_vehicle_toml),
    "station config": (CONFIG / "station.toml", "station.toml", load_station_config),
    "tyre catalogue": (CONFIG / "catalog" / "tyres.toml", "tyres.toml", load_tyre_catalog),
    "suspension catalogue": (CONFIG / "catalog" / "suspensions.toml", "susp.toml", load_suspension_file),
    "precisions": (CONFIG / "precision.toml", "precision.toml", load_precisions),
    "scenario": (CONFIG / "scenarios" / "test1.toml", "scenarios/s.toml", load_scenario),
}


@pytest.mark.parametrize("loader", sorted(TOML_LOADERS))
@FUZZ
@given(data=st.data())
def test_toml_loaders_never_raise_a_traceback(loader: str, work: Path, data: st.DataObject) -> None:
    base, name, load = TOML_LOADERS[loader]
    p = work / name
    p.write_bytes(mutate_text_file(data, base.read_bytes(), TOML_VALUES, TOML_ASSIGN))
    expect_no_traceback(lambda: load(p))


# --- CSV: `station cg` samples and `station catalog import-spring` curves -----------------------------------------

CSV_VALUES = ["nan", "inf", "-inf", "1e400", "9" * 400, "1e308", "-1e308", "abc", "", "-1", "0", '"', "1,2,3", "\x1b"]
CSV_CELL = re.compile(r"^((?:[^,\n]*,)*)")  # everything up to the last cell of a line


def _cg_csv() -> bytes:
    import numpy as np

    from model.cg import rigid_tilt_high_low
    from model.units import DEG

    th = np.concatenate([np.zeros(10), np.linspace(0, 6, 60), np.linspace(6, 0, 60)])
    d = ["hold"] * 10 + ["up"] * 60 + ["down"] * 60
    hi, lo = rigid_tilt_high_low(th * DEG, 150000.0, 0.52, 0.65)
    rows = ["theta_deg,high,low,t_s,direction"]
    rows += [
        f"{a:.4f},{h:.1f},{lw:.1f},{0.1 * k:.1f},{dd}"
        for k, (a, h, lw, dd) in enumerate(zip(th, hi, lo, d, strict=True))
    ]
    return ("\n".join(rows) + "\n").encode()


def mutate_csv(data: st.DataObject, base: bytes) -> bytes:
    if data.draw(st.booleans(), label="swap header"):  # swapped columns
        head, _, rest = base.partition(b"\n")
        cols = head.split(b",")
        i, j = data.draw(st.integers(0, len(cols) - 1)), data.draw(st.integers(0, len(cols) - 1))
        cols[i], cols[j] = cols[j], cols[i]
        base = b",".join(cols) + b"\n" + rest
    return mutate_text_file(data, base, CSV_VALUES, CSV_CELL)


@settings(FUZZ, max_examples=50)
@given(data=st.data())
def test_cg_samples_csv_never_raises_a_traceback(work: Path, data: st.DataObject, capsys: Any) -> None:
    p = work / "samples.csv"
    p.write_bytes(mutate_csv(data, _cg_csv()))
    code = main(["cg", str(p), "--track", "1.8", "--json"])
    capsys.readouterr()
    assert code in (0, 2)


@settings(FUZZ, max_examples=50)
@given(data=st.data())
def test_spring_curve_csv_never_raises_a_traceback(work: Path, data: st.DataObject, capsys: Any) -> None:
    base = b"deflection_m,force_n\n-0.1,-5000\n0,0\n0.05,20000\n0.1,45000\n0.15,70000\n0.22,90000\n"
    p = work / "curve.csv"
    p.write_bytes(mutate_csv(data, base))
    cat = work / "local.toml"
    cat.unlink(missing_ok=True)
    args = ["catalog", "import-spring", str(p), "--id", "fuzz-x", "--name", "Fuzz", "--positions", "trailer"]
    code = main([*args, "--rating-kg", "9000", "--catalog", str(cat)])
    capsys.readouterr()
    assert code in (0, 2)


# --- the recording reader -----------------------------------------------------------------------------------------

JSON_LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.sampled_from([10**400, -(10**400), 2**63, 0, -1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 5e-324]),
    st.text(max_size=8),
    st.sampled_from(["up", "down", "hold", "front", "trailer", "\x1b[2J", "SI"]),
)
JSON_VALUES = st.recursive(
    JSON_LEAVES, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3), max_leaves=6
)


@pytest.fixture(scope="module")
def recording_json() -> str:
    from model.recording import OperatorEntries

    entries = OperatorEntries(
        tyres={"front": "11R22.5", "tractor_rear": "11R22.5", "trailer": "11R22.5"},
        suspensions={"tractor_rear": "steel-multileaf", "trailer": "4-spring"},
        front_axle_capacity_kg=5500,
        axle_rating_kg={"tractor_rear": 9072, "trailer": 9072},
    )
    rec = simulate_recording(load_vehicle_toml(CONFIG / "vehicles" / "test1.toml"), entries, profile=TiltProfile(
        sample_hz=4.0))  # fmt: skip
    return rec.dumps()


def _paths(x: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path into a JSON document (lists sampled: their first, second and last element)."""
    out = [prefix]
    if isinstance(x, dict):
        for k, v in x.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(x, list) and x:
        for i in sorted({0, min(1, len(x) - 1), len(x) - 1}):
            out += _paths(x[i], (*prefix, i))
    return out


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


def mutate_recording(data: st.DataObject, text: str) -> bytes:
    kind = data.draw(st.sampled_from(["value", "value", "value", "swap", "nest", "drop", "bytes"]), label="kind")
    if kind == "bytes":
        return mutate_text_file(data, text.encode(), ["NaN", "Infinity", "9" * 5000, "[]", "{}", '"x"'], re.compile(
            r'^(\s*"[^"]+":\s*)\S'))  # fmt: skip
    doc = json.loads(text)
    paths = _paths(doc)
    path = data.draw(st.sampled_from(paths), label="path")
    if kind == "value":
        doc = _set(doc, path, data.draw(JSON_VALUES, label="value"))
    elif kind == "nest":  # deep nesting where a value was
        depth = data.draw(st.sampled_from([30, 3000, 100_000]))
        doc = _set(doc, path, "@NEST@")
        return json.dumps(doc).replace('"@NEST@"', "[" * depth + "]" * depth).encode()
    elif kind == "drop" and path:
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        del parent[path[-1]]
    elif kind == "swap":  # swapped columns: the high and low loads, the angle and a load, or two groups
        g = data.draw(st.sampled_from([1, 2]))
        tilt = doc["groups"][g]["tilt"]
        a, b = data.draw(st.sampled_from([("high_front_n", "low_front_n"), ("theta_deg", "high_rear_n"),
                                          ("t_s", "theta_deg"), ("high_rear_n", "low_rear_n")]))  # fmt: skip
        tilt[a], tilt[b] = tilt[b], tilt[a]
    return json.dumps(doc, allow_nan=True).encode()


@FUZZ
@given(data=st.data())
def test_recording_reader_never_raises_a_traceback(work: Path, recording_json: str, data: st.DataObject) -> None:
    p = work / "rec.json"
    p.write_bytes(mutate_recording(data, recording_json))
    expect_no_traceback(lambda: load_recording(p))
