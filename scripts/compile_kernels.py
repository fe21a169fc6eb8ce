"""Compile the roll model's numba kernels into their cache where they are stale (`make venv` runs this, so
that the first inspection of a fresh checkout does not wait ~40 s for them)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from model.rollmodel import kernels_compiled  # noqa: E402
from model.rollover import compile_kernels  # noqa: E402
from model.vehicle import load_vehicle_toml  # noqa: E402

if __name__ == "__main__":
    if not kernels_compiled():
        print("compiling the roll model's kernels (numba, about 40 s once per checkout) ...", flush=True)
        compile_kernels(load_vehicle_toml(ROOT / "config" / "vehicles" / "test1.toml"))
