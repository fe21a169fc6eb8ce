"""`station supervisor set-pin | status | key`: the supervisor PIN that unlocks the console's Calibration screen,
and the station's seal key (``key``: made if missing, its public half shown for `station office register`).

``set-pin`` asks for the new PIN twice (no echo), or reads it from the first line of stdin with ``--pin-stdin``
(scripts). An existing PIN must be given first (its retry limit applies), unless ``--force`` (a supervisor with a
shell on the station resets a forgotten PIN). The PIN is stored salted and hashed (scrypt) in the station's data
directory (``[station] data_dir``, ``$TILTDECK_DATA_DIR`` or ``~/.local/share/tiltdeck``), never in the checkout.
"""

from __future__ import annotations

import argparse
import getpass
import sys

from station.errors import InputError

HELP = "set the supervisor PIN (stored salted and hashed in the station's data directory)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("set-pin", help="set or change the supervisor PIN (4-12 digits)")
    s.add_argument("--pin-stdin", action="store_true", help="read the new PIN from stdin (first line)")
    s.add_argument("--force", action="store_true", help="replace an existing PIN without giving it")
    st = sub.add_parser("status", help="where the PIN file is, and whether a PIN is set")
    for q in (s, st):
        q.add_argument("--config", metavar="FILE", help="station config (default config/station.toml)")
        q.add_argument("--data-dir", metavar="DIR", help="the station's data directory (overrides the config)")
    k = sub.add_parser("key", help="make the station's seal key if missing; show its public key for the office")
    k.add_argument(
        "--db", metavar="PATH", default=None, help="the station log: the key lives beside it (default: $STATION_DB)"
    )
    k.add_argument("--station", metavar="ID", default="ST-01", help="the station id to show in the office command")


def _key(args: argparse.Namespace) -> int:
    from station.log import signing
    from station.log.db import resolve_url, sqlite_path

    path = sqlite_path(resolve_url(args.db))
    if path is None:
        raise InputError("the seal key lives beside an SQLite station log", "give the log file with --db PATH")
    if not path.parent.is_dir():
        raise InputError(f"folder {path.parent} does not exist", "give the station log's path with --db PATH")
    existed = (path.parent / signing.KEY_FILE).exists()
    signer = signing.load_or_create(path.parent)
    pub = path.parent / signing.PUBLIC_FILE
    print(f"station seal key {'kept' if existed else 'made'}: {path.parent / signing.KEY_FILE} (owner only)")
    print(f"public key {signer.public_hex} (key id {signing.key_id(signer.public_hex)}), in {pub}")
    print(
        f"register it at the office: station office register --office URL --station {args.station} --public-key {pub}"
    )
    return 0


def _store(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from station.config import load_station_config
    from station.supervisor import PinStore, station_data_dir

    if args.data_dir:
        return PinStore(station_data_dir(args.data_dir))
    return PinStore(station_data_dir(load_station_config(args.config).station.data_dir))


def run(args: argparse.Namespace) -> int:
    from station.supervisor import PinError, check_pin_format

    if args.action == "key":
        return _key(args)
    store = _store(args)
    if args.action == "status":
        if store.is_set:
            print(f"supervisor PIN set: {store.path} ({store.tries_left()} tries left)")
        else:
            print(f"no supervisor PIN: {store.path} (set one with `station supervisor set-pin`)")
        return 0
    if store.is_set and not args.force:
        if args.pin_stdin:
            raise InputError("a PIN is already set", "give --force to replace it from a script")
        old = getpass.getpass("current supervisor PIN: ")
        if not store.check(old):
            raise PinError(f"wrong PIN ({store.tries_left()} tries left before a lockout)")
    if args.pin_stdin:
        pin = sys.stdin.readline().strip()
    else:
        pin = getpass.getpass("new supervisor PIN (4-12 digits): ")
        check_pin_format(pin)
        if getpass.getpass("the same PIN again: ") != pin:
            raise InputError("the two PINs differ", "run the command again")
    store.set_pin(pin)
    print(f"supervisor PIN set: {store.path}")
    return 0
