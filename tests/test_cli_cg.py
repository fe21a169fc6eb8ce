"""`station cg SAMPLES.csv --track M`: JSON keys, text output, and clear errors for bad CSVs."""

import json

import numpy as np
import pytest

from model.cg import METHODS, rigid_tilt_high_low
from model.units import DEG
from station.cli import main

Z_T, T = 0.6, 1.75


def write_csv(path, *, tare=0.0, extra_cols=True):
    th_deg = np.concatenate([np.zeros(20), np.linspace(0.05, 6.5, 130), np.linspace(6.5, 0.0, 130)])
    hi, lo = rigid_tilt_high_low(th_deg * DEG, 120000.0, 0.5, Z_T)
    hi, lo = hi + tare * np.cos(th_deg * DEG), lo + tare * np.cos(th_deg * DEG)
    d = ["hold"] * 20 + ["up"] * 130 + ["down"] * 130
    lines = ["theta_deg,high,low,t_s,direction" if extra_cols else "theta_deg,high,low"]
    for k, (a, h, l) in enumerate(zip(th_deg, hi, lo, strict=True)):
        lines.append(f"{a:.6f},{h:.6f},{l:.6f},{0.1 * k:.1f},{d[k]}" if extra_cols else f"{a:.6f},{h:.6f},{l:.6f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_json_output_has_every_method_with_the_required_keys(tmp_path, capsys):
    f = write_csv(tmp_path / "s.csv", tare=3000.0)
    assert main(["cg", str(f), "--track", str(T), "--pad-tare-high", "3000", "--pad-tare-low", "3000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for k in METHODS:
        m = out["methods"][k]
        assert m["z_m"] == pytest.approx(Z_T * T, rel=1e-4)
        assert m["z_over_t"] == pytest.approx(Z_T, rel=1e-4)
        assert {"stderr_m", "residual_rms", "rigid_body_ok"} <= set(m)
    assert set(out["passes"]) == {"up", "down", "both"}


def test_text_output_without_optional_columns(tmp_path, capsys):
    f = write_csv(tmp_path / "s.csv", extra_cols=False)
    assert main(["cg", str(f), "--track", str(T)]) == 0
    out = capsys.readouterr().out
    assert "CG height" in out and f"{Z_T * T:.3f}" in out


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("theta_deg,high\n0,1\n", "missing column(s) low"),
        ("theta_deg,high,low\n0,100,100\n1,abc,100\n", "line 3: column high is not a number"),
        ("theta_deg,high,low\n0,100,100\n1,100,100\n", "only 2 samples"),
        ("theta_deg,high,low\n" + "".join(f"{2 + k * 0.1},100,100\n" for k in range(40)), "no zero-tilt samples"),
        ("theta_deg,high,low\n" + "".join(f"{k * 0.1},-100,100\n" for k in range(40)), "negative load"),
        ("theta_deg,high,low\n" + "".join("0,100,100\n" for k in range(40)), "every angle is zero"),
        ("", "empty file"),
    ],
)
def test_bad_csv_gets_a_clear_error_and_exit_2(tmp_path, capsys, content, words):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    assert main(["cg", str(f), "--track", "1.8"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("station cg: error:")
    assert words in err
    assert "Traceback" not in err


def test_missing_file_is_a_user_error(tmp_path, capsys):
    assert main(["cg", str(tmp_path / "none.csv"), "--track", "1.8"]) == 2
    assert "cannot read" in capsys.readouterr().err
