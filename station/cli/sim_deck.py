"""`station sim-deck`: the simulated deck as its own process, reachable on loopback only.

CAN: a python-can-remote server on ws://127.0.0.1:CAN_PORT/ bridging to the deck's virtual bus (a station connects
with ``can_interface = "remote"``, ``can_channel = "ws://127.0.0.1:CAN_PORT/"``). Serial: the load-cell indicator
on ``socket://127.0.0.1:SERIAL_PORT``. Never udp_multicast, never an address other than 127.0.0.1.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from typing import Any

from station.config import load_station_config
from station.hardware import HardwareError, build_sim_deck

HELP = "run the simulated deck as its own process (CAN bridge and serial indicator on 127.0.0.1)"
HOST = "127.0.0.1"
DEFAULT_CAN_PORT = 54701
DEFAULT_SERIAL_PORT = 54702

logger = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario", metavar="NAME", help="training scenario from config/scenarios (default: empty deck)"
    )
    parser.add_argument("--time-scale", type=float, default=1.0, help="data time per wall time (default 1)")
    parser.add_argument("--can-port", type=int, default=DEFAULT_CAN_PORT, help="CAN bridge TCP port on 127.0.0.1")
    parser.add_argument("--serial-port", type=int, default=DEFAULT_SERIAL_PORT, help="indicator TCP port on 127.0.0.1")
    parser.add_argument("--config", metavar="FILE", help="station config TOML (default config/station.toml)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")


class CanBridge:
    """A python-can-remote server on 127.0.0.1 serving one virtual channel."""

    def __init__(self, channel: str, port: int) -> None:
        from can_remote import RemoteServer

        try:
            self.server: Any = RemoteServer(HOST, port, interface="virtual", channel=channel)
        except OSError as exc:
            raise HardwareError(f"cannot listen on {HOST}:{port} for the CAN bridge: {exc.strerror}") from None
        self.port = int(self.server.server_port)
        self.url = f"ws://{HOST}:{self.port}/"
        self._thread = threading.Thread(target=self.server.serve_forever, name="can-bridge", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(timeout=5.0)


def start(
    config_path: str | None, scenario: str | None, time_scale: float, can_port: int, serial_port: int
) -> tuple[Any, CanBridge]:
    """Build and start the deck and its CAN bridge; the caller stops both."""
    if not time_scale > 0:
        raise HardwareError(f"--time-scale must be > 0, got {time_scale}")
    config = load_station_config(config_path)
    deck = build_sim_deck(
        config, time_scale=time_scale, serial_mode="tcp", serial_port=serial_port, scenario=scenario
    ).start()
    try:
        bridge = CanBridge(deck.can_channel, can_port)
    except BaseException:
        deck.stop()
        raise
    return deck, bridge


def run(args: argparse.Namespace) -> int:
    deck, bridge = start(args.config, args.scenario, args.time_scale, args.can_port, args.serial_port)
    try:
        print(f"simulated deck running at x{args.time_scale:g}; point the station's [hardware] at it:", flush=True)
        print('  kind = "canopen+serial"', flush=True)
        print('  can_interface = "remote"', flush=True)
        print(f'  can_channel = "{bridge.url}"', flush=True)
        print(f'  serial_port = "{deck.serial_url}"', flush=True)
        print(f"  time_scale = {args.time_scale:g}", flush=True)
        print("Ctrl-C stops it.", flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        while end is None or time.monotonic() < end:
            if deck.physics_error is not None:
                raise HardwareError(f"the simulated deck stopped: {deck.physics_error}")
            time.sleep(0.1)
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        bridge.close()
        deck.stop()
