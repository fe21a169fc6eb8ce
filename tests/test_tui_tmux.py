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
