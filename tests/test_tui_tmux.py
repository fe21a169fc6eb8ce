"""The console in a real terminal: scripts/tmux_console.sh runs `station console --sim` in tmux at 80x24,
sends keys and reads the screen back (capture-pane)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "tmux_console.sh"


@pytest.mark.timeout(150)
def test_console_renders_and_accepts_keys_in_tmux() -> None:
    if shutil.which("tmux") is None:
        pytest.skip("tmux is not installed (apt-get install tmux to run the terminal test)")
    station = Path(sys.executable).with_name("station")
    if not station.exists():
        pytest.skip(f"the station command is not installed beside {sys.executable} (pip install -e .)")
    out = subprocess.run(
        ["bash", str(SCRIPT)],
        env={"PATH": "/usr/bin:/bin", "STATION": str(station), "HOME": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=140,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "F12 E-STOP" in out.stdout and "TMUX01" in out.stdout
    assert "tmux_console: ok" in out.stdout


INSPECTION = ROOT / "scripts" / "tmux_inspection.sh"


@pytest.mark.timeout(1900)
def test_a_complete_inspection_from_make_run_in_tmux(tmp_path: Path) -> None:
    """scripts/tmux_inspection.sh: several minutes of simulated deck time, so opt-in (TILTDECK_TMUX_INSPECTION=1)."""
    import os

    if not os.environ.get("TILTDECK_TMUX_INSPECTION"):
        pytest.skip("set TILTDECK_TMUX_INSPECTION=1 to run the whole inspection in tmux (several minutes)")
    if shutil.which("tmux") is None or shutil.which("make") is None:
        pytest.skip("tmux and make are needed")
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "OUT": str(tmp_path / "captures"), "TIME_SCALE": "2"}
    out = subprocess.run(["bash", str(INSPECTION)], env=env, capture_output=True, text=True, timeout=1850)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-3000:]
    assert "tmux_inspection: ok" in out.stdout
    ticket = (tmp_path / "captures" / "ticket.txt").read_text(encoding="utf-8")
    assert "AB123C" in ticket and "VERDICT" in ticket and "Calibration" in ticket
