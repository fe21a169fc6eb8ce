"""The roll model's path through the fifth wheel's separation corner (issue 10's replay: 21 of 600 Monte Carlo
draws of a real Test #1 recording, and 11 tornado variants, had "no static solution"), and the batch solver's
agreement with the single-vehicle one around it.

At the separation moment the fifth wheel's stiffness drops to zero and the path of equilibria turns by more than
90 degrees (in scaled variables). The follower oriented its tangent by agreement with the previous one, so past
that corner it faced back and retraced the path to the corner, where it ended. The vehicle below is one of those
draws; its answer is checked against a second formulation: a march in prescribed trailer roll (the listing's own
parameter, which does not turn back here) with the wheel lift bisected on it.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest

from model import rollmodel as rm
from model.rollover import first_lift_many, solve_exact
from model.units import G0
from model.vehicle import SCALAR_FIELDS, Vehicle, VehicleError, vehicle_from_mapping

# a Monte Carlo draw of `station replay` of a Test #1 recording (SI; angles in deg, as vehicle_to_mapping writes)
DRAW = {
    "units": "SI",
    "title": "replay draw at the separation corner",
    "vehicle": {
        "WS2": 1102.922680977034, "WS3": 15384.77028610898, "WAXL1": 4986.506320001886,
        "WAXL2": 9075.674415429541, "WAXL3": 9023.980412446774, "WU1": 565.1416702032205,
        "WU2": 1109.599825007181, "WU3": 688.4580105592274, "T1": 0.9865446925395011, "A1": 0.0,
        "T2": 0.7574339703088085, "A2": 0.3444451790524303, "T3": 0.7507658121498544, "A3": 0.35085435265004916,
        "S1": 0.4227494296557171, "S2": 0.5017802929828209, "S3": 0.479556336757579, "ZS1": 1.1354149377956202,
        "ZS2": 1.1698278181544728, "ZS3": 1.7062481266905705, "R1": 0.516372189836285, "R2": 0.5141642041061946,
        "R3": 0.5437519051535087, "HR1": 0.5163347612852505, "HR2": 0.8144670149233162,
        "HR3": 0.8195670604390893, "Z5": 1.10820061974349, "ZFR": 0.8243200446506381, "KT11": 877445.4032489514,
        "KT21": 872424.4512949273, "NA2": 1, "KT31": 879092.7327936344, "NA3": 1, "KYT1": 532759.0178032815,
        "KYT2": 521386.39824585343, "KYT3": 524074.7351810691, "KOVT1": 112.87205313758278,
        "KOVT2": 113.48288860973821, "KOVT3": 112.20495734680577, "KRS1": 0.0, "KRS2": 0.0, "KRS3": 0.0,
        "KFR": 1143.8888501046458, "COULFR": 1239.5916193940923, "M5": 115032.63871556164,
        "FWR": 0.2839356471519612, "LASH5": 1.5,
    },
    "spring": [
        {"axle": 1, "deflection": [-0.1, 0.0, 0.1], "force": [-26978.84316041619, 0.0, 26978.84316041619]},
        {
            "axle": 2,
            "deflection": [-0.1016, -0.0508, 0.0, 0.01524, 0.0254, 0.0381, 0.04826, 0.0508],
            "force": [-21172.26019100914, 0.0, 0.0, 8468.865998682339, 14820.610691997392, 29641.221383994784,
                      50813.481575003934, 84689.04076403659],
        },
        {
            "axle": 3,
            "deflection": [-0.08001, -0.06858, -0.0254, 0.0, 0.01397, 0.0254, 0.03556, 0.04572],
            "force": [-42036.490346006976, -31527.41501041722, 0.0, 0.0, 12610.984904531684, 29425.59994329927,
                      54647.475250538664, 84072.98069201395],
        },
    ],
}


@pytest.fixture(scope="module")
def draw() -> Vehicle:
    return vehicle_from_mapping(DRAW)


def _march_lift(v: Vehicle, lo: float, hi: float) -> tuple[float, int]:
    """First lift by prescribed trailer roll: Newton for every other unknown (a included) at each p3, the margin's
    zero bisected in p3. Returns (a at the lift, axle 1-3)."""
    P = rm.model_arrays([v])
    z, ok = rm.newton(P, np.zeros((1, rm.N_Z)), rm.PATH_UNKNOWNS)
    assert ok.all()
    for p3 in np.arange(0.002, lo, 0.002):  # walk up to the bracket so Newton stays on the path
        z[0, rm.IDX_P3] = p3
        z, ok = rm.newton(P, z, rm.PATH_UNKNOWNS, max_iter=80)
        assert ok.all(), p3

    def at(p3: float, guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = guess.copy()
        g[0, rm.IDX_P3] = p3
        zz, okk = rm.newton(P, g, rm.PATH_UNKNOWNS, max_iter=80)
        assert okk.all(), p3
        return zz, rm.lift_margins(P, zz)[0]

    z_lo, m_lo = at(lo, z)
    z_hi, m_hi = at(hi, z_lo)
    axle = int(np.argmin(m_hi))
    assert m_lo.min() > 0 > m_hi[axle]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        z_mid, m_mid = at(mid, z_lo)
        if m_mid[axle] > 0:
            lo, z_lo = mid, z_mid
        else:
            hi = mid
    return float(z_lo[0, rm.IDX_A]), axle + 1


def test_the_path_goes_on_past_the_fifth_wheel_separation_to_the_wheel_lift(draw: Vehicle) -> None:
    r = solve_exact(draw)
    assert r.first_wheel_lift is not None, r.unstable
    msep = draw.W5 * G0 * draw.FWR
    # the path passes the separation corner (the fifth wheel moment holds at W5 FWR over the lash)
    assert any(abs(p.fifth_wheel_moment_nm - msep) < 1e-6 * msep for p in r.path)
    # and the trailer lifts beyond it, with the plate on its edge in the lash
    lift_point = next(p for p in r.path if p.event is not None)
    assert abs(lift_point.fifth_wheel_moment_nm - msep) < 1e-6 * msep
    a_march, axle = _march_lift(draw, 0.110, 0.120)
    assert r.first_wheel_lift.axle == axle == 3
    assert abs(r.first_wheel_lift.ay_g - a_march) < 1e-6, (r.first_wheel_lift.ay_g, a_march)
    batch = first_lift_many([draw])
    assert batch.converged.all()
    assert abs(batch.ay_g[0] - a_march) < 1e-6


def _draws_around(v: Vehicle, n: int, spread: float, seed: int) -> list[Vehicle]:
    rng = np.random.default_rng(seed)
    out: list[Vehicle] = []
    while len(out) < n:
        ch: dict[str, object] = {
            f: getattr(v, f) * (1 + spread * rng.uniform(-1, 1)) for f in SCALAR_FIELDS if f not in ("NA2", "NA3")
        }
        with contextlib.suppress(VehicleError):
            out.append(v.with_values(**ch))
    return out


def test_batch_equals_exact_on_draws_around_the_separation_corner(draw: Vehicle) -> None:
    """Draws like the replay's Monte Carlo (every input +/-4%): most paths turn the separation corner, some end at
    a wheel lift that is itself a corner. Every one has a lift, and the batch (which turns the corners itself)
    equals the single-vehicle continuation."""
    from tests.test_rollover import assert_batch_equals_exact

    batch = assert_batch_equals_exact(_draws_around(draw, 40, 0.04, seed=3))
    assert all(math.isfinite(r) for r in batch.trailer_roll_rad)
