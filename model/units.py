"""Unit conversions at the edges. Everything inside the project is SI (kg, m, N, rad, s)."""

from __future__ import annotations

import math

G0 = 9.80665  # standard gravity, m/s^2
LB_TO_KG = 0.45359237  # 1 lb (mass; weight in lbf under G0) in kg
LBF_TO_N = LB_TO_KG * G0
IN_TO_M = 0.0254
DEG = math.pi / 180.0  # rad per degree

LBF_PER_IN_TO_N_PER_M = LBF_TO_N / IN_TO_M
LBF_IN_TO_N_M = LBF_TO_N * IN_TO_M
