"""`station catalog`: list the suspension catalogue, import a manufacturer spring curve from CSV."""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

from model.entry_ranges import AXLE_RATING_KG
from model.inputs import UserInputError, number, plain_text, read_text
from model.suspensions import (
    KINDS,
    LOCAL_CATALOG_PATH,
    POSITIONS,
    SuspensionError,
    load_suspension_catalog,
    load_suspension_file,
    validated_table,
)
from model.tyres import default_tyre_catalog
from model.units import G0, IN_TO_M, LBF_TO_N

HELP = "suspension and tyre catalogues: list, import-spring"


AUX_ROLL_MAX_NM_PER_RAD = 1.0e8


class CatalogInputError(UserInputError):
    """A curve file or an option of `station catalog` that cannot be used; the message says what to change."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="catalog_command", metavar="ACTION", required=True)
    ls = sub.add_parser("list", help="list suspensions (and tyres)")
    ls.add_argument("--position", choices=POSITIONS, help="only suspensions that fit this axle position")
    ls.add_argument("--catalog", action="append", metavar="FILE", help="catalogue file(s) instead of the default")
    ls.add_argument("--tyres", action="store_true", help="list the tyre catalogue instead")
    imp = sub.add_parser("import-spring", help="add a spring curve from a CSV to a catalogue file")
    imp.add_argument("csv", metavar="CSV", help="deflection_m,force_n (or deflection_in,force_lb with --units US)")
    imp.add_argument("--id", required=True, help="short slug, e.g. acme-hd-4spring")
    imp.add_argument("--name", required=True, help="human-readable name")
    imp.add_argument("--positions", required=True, help="comma list of: " + ",".join(POSITIONS))
    imp.add_argument("--rating-kg", type=float, required=True, help="axle rating the curve belongs to, kg per axle")
    imp.add_argument("--kind", choices=KINDS, default="steel", help="sets the section 3.5 spring spacing")
    imp.add_argument("--units", choices=("SI", "US"), default="SI")
    imp.add_argument("--aux-roll-stiffness", type=float, default=0.0, help="N.m/rad per axle")
    imp.add_argument("--source", default="", help="where the curve comes from (maker, document)")
    imp.add_argument("--catalog", default=str(LOCAL_CATALOG_PATH), metavar="FILE", help="catalogue file to append to")


def _read_curve(path: Path, units: str) -> tuple[list[float], list[float]]:
    want = ("deflection_m", "force_n") if units == "SI" else ("deflection_in", "force_lb")
    text = read_text(path, "spring curve", CatalogInputError)
    try:
        rows = [r for r in csv.reader(text.splitlines()) if r and not r[0].lstrip().startswith("#")]
    except csv.Error as exc:
        raise CatalogInputError(f"{path}: not a CSV file ({exc})") from None
    if not rows:
        raise CatalogInputError(f"{path}: empty; expected a header {','.join(want)}")
    header = [h.strip().lower() for h in rows[0]]
    if not all(w in header for w in want):
        raise CatalogInputError(
            f"{path}: header must name {','.join(want)} (found {','.join(header)}); "
            + ("use --units US for inches and pounds" if units == "SI" else "use --units SI for metres and newtons")
        )
    i_d, i_f = header.index(want[0]), header.index(want[1])
    d: list[float] = []
    f: list[float] = []
    for n, r in enumerate(rows[1:], start=2):
        try:
            d.append(float(r[i_d]))
            f.append(float(r[i_f]))
        except (ValueError, IndexError):
            raise CatalogInputError(f"{path}, row {n}: expected two numbers, got {','.join(r)[:60]!r}") from None
    if units == "US":
        d = [x * IN_TO_M for x in d]
        f = [x * LBF_TO_N for x in f]
    return d, f


def _fmt(xs: list[float]) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in xs) + "]"


def run(args: argparse.Namespace) -> int:
    if args.catalog_command == "list":
        if args.tyres:
            tc = default_tyre_catalog()
            print(f"{'code':14s} {'diam m':>7s} {'KT N/m':>10s} {'prec':>5s}  source")
            for code, e in sorted(tc.entries.items()):
                kt, prec = e["kt_n_per_m"], e["precision_rel"]
                print(f"{code:14s} {e['diameter_m']:7.3f} {kt:10.0f} {prec:5.0%}  {e['source']}")
            return 0
        cat = load_suspension_catalog(args.catalog)
        entries = cat.for_position(args.position) if args.position else list(cat.entries.values())
        print(f"{'id':22s} {'kind':5s} {'positions':22s} {'typical':7s}  name")
        for s in entries:
            print(f"{s.id:22s} {s.kind:5s} {','.join(s.positions):22s} {'yes' if s.typical else 'no':7s}  {s.name}")
        return 0

    ident = args.id.strip()
    if not re.match(r"^[a-z0-9][a-z0-9-]{0,39}$", ident):
        raise CatalogInputError(f"--id {ident!r}: use a short lower-case slug of letters, digits and dashes")
    positions = [p.strip() for p in args.positions.split(",") if p.strip()]
    bad = [p for p in positions if p not in POSITIONS]
    if bad or not positions:
        raise CatalogInputError(f"--positions: {','.join(bad) or 'empty'} not among {', '.join(POSITIONS)}")
    AXLE_RATING_KG.check(args.rating_kg, "--rating-kg (axle rating)", CatalogInputError)
    number(args.aux_roll_stiffness, "--aux-roll-stiffness", CatalogInputError, lo=0.0, hi=AUX_ROLL_MAX_NM_PER_RAD,
           unit="N.m/rad")  # fmt: skip
    plain_text(args.name, "--name", CatalogInputError, max_len=120)
    plain_text(args.source, "--source", CatalogInputError, max_len=300)
    d, f = _read_curve(Path(args.csv), args.units)
    try:
        validated_table(d, f, str(args.csv), static_load_n=args.rating_kg * G0 / 2.0)
    except SuspensionError as exc:
        raise CatalogInputError(exc.user_message) from None
    target = Path(args.catalog)
    existing = load_suspension_catalog(
        [p for p in dict.fromkeys([Path(x) for x in load_suspension_catalog().files] + [target]) if p.exists()]
    )
    try:
        existing.get(ident)
    except SuspensionError:
        pass
    else:
        raise CatalogInputError(f"suspension id {ident!r} already exists: choose another --id")
    block = [
        "",
        "[[suspension]]",
        f'id = "{ident}"',
        f"name = {_toml_str(args.name)}",
        f'kind = "{args.kind}"',
        "typical = false",
        "positions = [" + ", ".join(f'"{p}"' for p in positions) + "]",
        f"source = {_toml_str(args.source or f'imported from {Path(args.csv).name}')}",
    ]
    for p in positions:
        block += [
            f"[suspension.{p}]",
            f"reference_rating_kg = {args.rating_kg:.6g}",
            f"deflection_m = {_fmt(d)}",
            f"force_n = {_fmt(f)}",
            f"aux_roll_stiffness_nm_per_rad = {args.aux_roll_stiffness:.6g}",
        ]
    header = "" if target.exists() else '# Station suspension curves (format: config/catalog/README.md)\nunits = "SI"\n'
    old = read_text(target, "suspension catalogue", CatalogInputError) if target.exists() else ""
    new = header + old + "\n".join(block) + "\n"
    tmp = target.with_suffix(target.suffix + ".tmp")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(new, encoding="utf-8")
    except OSError as exc:
        msg = f"cannot write {tmp}: {exc.strerror or exc}; choose a writable --catalog FILE"
        raise CatalogInputError(msg) from None
    try:
        load_suspension_file(tmp)  # the file must still load before it replaces the old one
    except SuspensionError as exc:
        tmp.unlink()
        raise CatalogInputError(f"the new entry does not validate: {exc.user_message}") from None
    try:
        tmp.replace(target)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CatalogInputError(f"cannot write {target}: {exc.strerror or exc}") from None
    print(f"added suspension {ident!r} ({', '.join(positions)}) to {target}")
    return 0


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
