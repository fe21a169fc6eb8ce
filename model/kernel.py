"""Compiled (numba) kernels of the roll model's hot loops: the equations of one vehicle with their analytic
Jacobian, the damped Newton iterations, the path tangent, and the batch solver's whole march to the first wheel
lift, one vehicle after another.

Every function here is a transcription of the pure-Python/numpy reference (rollmodel.generic_equations and
rollmodel.equations; ScalarSystem.newton and rollmodel.newton; continuation.newton_augmented_j, tangent and
orientation; the per-vehicle rules of rollover.first_lift_many, its corner turn and its lift at the end of a
path included), the same operations in the same order, so the numbers agree to rounding (tests/test_kernel.py holds
them within 1e-9). Where the reference would leave its common path (a singular matrix, a corner no step gets round,
a lift not placed within its step, a path that ends without a lift), the batch kernel says so and the caller runs
the reference for that vehicle.

Imported lazily (rollmodel.kernel()): importing numba costs ~0.3 s and the station's processes that never solve
should not pay it. Compiled once per checkout (cache=True, in model/__pycache__). error_model="numpy": a division
by zero gives inf or nan (and Newton then fails to converge) as numpy does, never an exception.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# parameter vector of one vehicle (pack()): per axle i, field + i; per tyre slot, field + 4 i + j
W, WU, SW, Q, HR, R = 0, 3, 6, 9, 12, 15
TP, TK = 18, 30
D0T, KYT, KOVT, KRS, S, D0S = 42, 45, 48, 51, 54, 57
KFR, COUL, SLIPS, KSTICK, M5, LASH, MSEP, LS = 60, 61, 62, 63, 64, 65, 66, 67
NPAR = 68

TOL = 1e-11
# status of a vehicle in first_lift_batch; SCALAR: the march went as the reference's to where the reference hands
# the vehicle to the single-vehicle continuation (its answer is that continuation's whatever the march found)
DONE, REFERENCE, NO_STATIC, SCALAR = 0, 1, 2, 3


def pack(P: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(parameters (N, NPAR), spring deflections (N,3,K), spring forces (N,3,K)) of rollmodel.ModelArrays P."""
    n = P.W.shape[0]  # type: ignore[attr-defined]
    prm = np.empty((n, NPAR))
    for name, off in (("W", W), ("WU", WU), ("SW", SW), ("Q", Q), ("HR", HR), ("R", R), ("d0t", D0T),
                      ("kyt", KYT), ("kovt", KOVT), ("krs", KRS), ("S", S), ("d0s", D0S)):  # fmt: skip
        prm[:, off : off + 3] = getattr(P, name)
    prm[:, TP : TP + 12] = P.tyre_p.reshape(n, 12)  # type: ignore[attr-defined]
    prm[:, TK : TK + 12] = P.tyre_k.reshape(n, 12)  # type: ignore[attr-defined]
    for name, off in (("kfr", KFR), ("coul", COUL), ("frame_slips", SLIPS), ("kstick", KSTICK), ("m5", M5),
                      ("lash", LASH), ("msep", MSEP), ("load_scale", LS)):  # fmt: skip
        prm[:, off] = getattr(P, name)
    dp, fp = P.spring_dp, P.spring_fp  # type: ignore[attr-defined]
    return prm, np.ascontiguousarray(dp, dtype=np.float64), np.ascontiguousarray(fp, dtype=np.float64)


@njit(cache=True, error_model="numpy")
def _sign(x: float) -> float:
    return float((x > 0.0) - (x < 0.0))


@njit(cache=True, error_model="numpy")
def _spring(dp: np.ndarray, fp: np.ndarray, i: int, delta: float) -> tuple[float, float]:
    """Force and stiffness of axle i's piecewise-linear spring at compression delta (segment holding delta)."""
    k = dp.shape[1]
    seg = 0
    for m in range(1, k - 1):
        if delta >= dp[i, m]:
            seg += 1
        else:
            break
    d0 = dp[i, seg]
    f0 = fp[i, seg]
    stiff = (fp[i, seg + 1] - f0) / (dp[i, seg + 1] - d0)
    return f0 + (delta - d0) * stiff, stiff


@njit(cache=True, error_model="numpy")
def equations(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, z: np.ndarray, G: np.ndarray, J: np.ndarray,
              want_j: bool) -> None:  # fmt: skip
    """rollmodel.generic_equations (no regime) of one vehicle: residual into G (15,), Jacobian into J (15,16)."""
    a = z[0]
    ls = prm[LS]
    if want_j:
        J[:, :] = 0.0
    for i in range(3):
        o = 1 + 5 * i
        y, h, u, s, p = z[o], z[o + 1], z[o + 2], z[o + 3], z[o + 4]
        cu, su = math.cos(u), math.sin(u)
        cp, sp = math.cos(p), math.sin(p)
        d0t = prm[D0T + i]
        kyt = prm[KYT + i]
        g_h = 0.0
        g_u = prm[KOVT + i] * u - kyt * y * h
        H_hy = 0.0
        H_hh = 0.0
        H_hu = 0.0
        H_uy = -kyt * h
        H_uh = -kyt * y
        H_uu = prm[KOVT + i]
        for j in range(4):
            tkj = prm[TK + 4 * i + j]
            if not tkj > 0.0:
                continue
            out = j >= 2
            x = prm[TP + 4 * i + j] - y if out else prm[TP + 4 * i + j]
            dlt = d0t * cu + x * su - h
            kon = tkj if dlt > 0.0 else 0.0
            F = kon * dlt
            X = x * cu - d0t * su
            dzz = d0t * cu + x * su
            g_h = g_h - F
            g_u = g_u + F * X
            H_hh = H_hh + kon
            H_hu = H_hu - kon * X
            H_uh = H_uh - kon * X
            H_uu = H_uu + kon * X * X - F * dzz
            if out:
                H_hy = H_hy + kon * su
                H_uy = H_uy - kon * su * X - F * cu
        r = p - u
        cr, sr = math.cos(r), math.sin(r)
        Si = prm[S + i]
        dfo = prm[D0S + i] - s + Si * sr
        dfi = prm[D0S + i] - s - Si * sr
        Fo, Ko = _spring(dp, fp, i, dfo)
        Fi, Ki = _spring(dp, fp, i, dfi)
        couple = (Fo - Fi) * Si * cr
        krs = prm[KRS + i]
        Wi = prm[W + i] * ls
        SWi = prm[SW + i] * ls
        Qi = prm[Q + i] * ls
        lev = SWi * (prm[HR + i] + s) + prm[WU + i] * ls * prm[R + i]
        e = 5 * i
        G[e] = kyt * y - a * Wi
        G[e + 1] = g_h + Wi
        G[e + 2] = g_u - couple - krs * r - lev * (a * cu + su)
        G[e + 3] = SWi * (cu - a * su) - (Fo + Fi)
        G[e + 4] = couple + krs * r - Qi * (a * cp + sp)
        if not want_j:
            continue
        Hrr = (Ko + Ki) * Si * Si * cr * cr - (Fo - Fi) * Si * sr + krs
        H_sp = -(Ko - Ki) * Si * cr
        H_su = -H_sp - SWi * (a * cu + su)
        J[e, o] = kyt
        J[e + 1, o] = H_hy
        J[e + 1, o + 1] = H_hh
        J[e + 1, o + 2] = H_hu
        J[e + 2, o] = H_uy
        J[e + 2, o + 1] = H_uh
        J[e + 2, o + 2] = H_uu + Hrr + lev * (a * su - cu)
        J[e + 3, o + 3] = Ko + Ki
        J[e + 3, o + 4] = H_sp
        J[e + 4, o + 3] = H_sp
        J[e + 3, o + 2] = H_su
        J[e + 2, o + 3] = H_su
        J[e + 4, o + 4] = Hrr + Qi * (a * sp - cp)
        J[e + 4, o + 2] = -Hrr
        J[e + 2, o + 4] = -Hrr
        J[e, 0] = -Wi
        J[e + 3, 0] = -SWi * su
        J[e + 2, 0] = -lev * cu
        J[e + 4, 0] = -Qi * cp
    # frame between p1 and p2 (rollmodel._frame_law), fifth wheel between p2 and p3 (_fifth_wheel_law)
    p1, p2, p3 = z[5], z[10], z[15]
    twist = p2 - p1
    t_break = prm[COUL] / prm[KSTICK]
    sg = _sign(twist)
    slipped = (abs(twist) > t_break) and prm[SLIPS] != 0.0
    if slipped:
        m_fr = sg * prm[COUL] + prm[KFR] * (twist - sg * t_break)
        k_fr = prm[KFR]
    else:
        m_fr = prm[KSTICK] * twist
        k_fr = prm[KSTICK]
    rel = p3 - p2
    mag = abs(rel)
    t_sep = prm[MSEP] / prm[M5]
    stiff_part = (mag if mag < t_sep else t_sep) + max(mag - t_sep - prm[LASH], 0.0)
    m_5 = _sign(rel) * prm[M5] * stiff_part
    k_5 = prm[M5] if (mag <= t_sep or mag > t_sep + prm[LASH]) else 0.0 * prm[M5]
    G[4] = G[4] - m_fr
    G[9] = G[9] + m_fr - m_5
    G[14] = G[14] + m_5
    if want_j:
        J[4, 5] = J[4, 5] + k_fr
        J[4, 10] = -k_fr
        J[9, 5] = -k_fr
        J[9, 10] = J[9, 10] + k_fr + k_5
        J[9, 15] = -k_5
        J[14, 10] = -k_5
        J[14, 15] = J[14, 15] + k_5


@njit(cache=True, error_model="numpy")
def residual_jacobian(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    G = np.empty(15)
    J = np.empty((15, 16))
    equations(prm, dp, fp, z, G, J, True)
    return G, J


@njit(cache=True, error_model="numpy")
def residual(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, z: np.ndarray) -> np.ndarray:
    G = np.empty(15)
    J = np.empty((1, 1))
    equations(prm, dp, fp, z, G, J, False)
    return G


@njit(cache=True, error_model="numpy")
def point_values(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, z: np.ndarray) -> np.ndarray:
    """What rollover._point reports of a state: tyre forces (12, axle-major), the net roll moment of the tyre
    forces about each axle centre (3), fifth wheel and frame moments, the relative residual (18,)."""
    out = np.zeros(18)
    for i in range(3):
        o = 1 + 5 * i
        y, h, u = z[o], z[o + 1], z[o + 2]
        cu, su = math.cos(u), math.sin(u)
        nrm = 0.0
        for j in range(4):
            x = prm[TP + 4 * i + j] - y if j >= 2 else prm[TP + 4 * i + j]
            d = prm[D0T + i] * cu + x * su - h
            F = prm[TK + 4 * i + j] * d if d > 0 else 0.0
            out[4 * i + j] = F
            nrm = nrm + F * x
        out[12 + i] = nrm * cu
    twist = z[10] - z[5]
    t_break = prm[COUL] / prm[KSTICK]
    sg = _sign(twist)
    if (abs(twist) > t_break) and prm[SLIPS] != 0.0:
        out[16] = sg * prm[COUL] + prm[KFR] * (twist - sg * t_break)
    else:
        out[16] = prm[KSTICK] * twist
    rel = z[15] - z[10]
    mag = abs(rel)
    t_sep = prm[MSEP] / prm[M5]
    out[15] = _sign(rel) * prm[M5] * ((mag if mag < t_sep else t_sep) + max(mag - t_sep - prm[LASH], 0.0))
    out[17] = _err(residual(prm, dp, fp, z), _scale(prm))
    return out


@njit(cache=True, error_model="numpy")
def _lu(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, float]:
    """LU with partial pivoting of a copy of A (n,n) (LAPACK getrf's choice of pivots): (LU, pivots, regular,
    sign of the row permutation). Not regular: an exactly zero pivot (where numpy.linalg.solve raises)."""
    n = A.shape[0]
    M = A.copy()
    piv = np.arange(n)
    sgn = 1.0
    for k in range(n):
        pk = k
        best = abs(M[k, k])
        for r in range(k + 1, n):
            v = abs(M[r, k])
            if v > best:
                best = v
                pk = r
        if M[pk, k] == 0.0:
            return M, piv, False, sgn
        if pk != k:
            for c in range(n):
                tmp = M[k, c]
                M[k, c] = M[pk, c]
                M[pk, c] = tmp
            tp = piv[k]
            piv[k] = piv[pk]
            piv[pk] = tp
            sgn = -sgn
        inv = 1.0 / M[k, k]
        for r in range(k + 1, n):
            f = M[r, k] * inv
            if f != 0.0:
                M[r, k] = f
                for c in range(k + 1, n):
                    M[r, c] -= f * M[k, c]
            else:
                M[r, k] = 0.0
    return M, piv, True, sgn


@njit(cache=True, error_model="numpy")
def solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """x with A x = b (n,n), and False where A is exactly singular (numpy.linalg.solve's LinAlgError)."""
    n = A.shape[0]
    M, piv, ok, _ = _lu(A)
    x = np.empty(n)
    if not ok:
        return x, False
    for r in range(n):
        acc = b[piv[r]]
        for c in range(r):
            acc -= M[r, c] * x[c]
        x[r] = acc
    for r in range(n - 1, -1, -1):
        acc = x[r]
        for c in range(r + 1, n):
            acc -= M[r, c] * x[c]
        x[r] = acc / M[r, r]
    return x, True


# the bordered systems [J; row] (16 x 16) in block form: each axle's y h u s (columns) and its y h u s equations
# (rows) touch no other axle's; the border is p1 p2 p3 a (columns) and the three p equations and the extra row
_LOC_COL = np.array([[1, 2, 3, 4], [6, 7, 8, 9], [11, 12, 13, 14]])
_LOC_ROW = np.array([[0, 1, 2, 3], [5, 6, 7, 8], [10, 11, 12, 13]])
_BOR_COL = np.array([5, 10, 15, 0])
_BOR_ROW = np.array([4, 9, 14, 15])


def _perm_sign(order: list[int]) -> float:
    inv = sum(1 for i in range(len(order)) for j in range(i) if order[j] > order[i])
    return -1.0 if inv % 2 else 1.0


_BLOCK_SIGN = _perm_sign([*_LOC_ROW.ravel().tolist(), *_BOR_ROW.tolist()]) * _perm_sign(
    [*_LOC_COL.ravel().tolist(), *_BOR_COL.tolist()]
)
LOCAL_PIVOT = 1e-10  # a local pivot this small relative to its block: the dense LU solves it instead


@njit(cache=True, error_model="numpy")
def _gauss(M: np.ndarray, n: int, rel: float) -> tuple[bool, float]:
    """In place: M (n, n + m) -> [I | M^-1 rhs] by partial pivoting; (pivots all above rel x the block's largest
    entry, determinant of the n x n part)."""
    m = M.shape[1] - n
    big = 0.0
    for r in range(n):
        for c in range(n):
            if abs(M[r, c]) > big:
                big = abs(M[r, c])
    det = 1.0
    for k in range(n):
        pk = k
        best = abs(M[k, k])
        for r in range(k + 1, n):
            if abs(M[r, k]) > best:
                best = abs(M[r, k])
                pk = r
        if not best > rel * big:
            return False, 0.0
        if pk != k:
            det = -det
            for c in range(n + m):
                tmp = M[k, c]
                M[k, c] = M[pk, c]
                M[pk, c] = tmp
        piv = M[k, k]
        det *= piv
        inv = 1.0 / piv
        for c in range(k, n + m):
            M[k, c] *= inv
        for r in range(n):
            if r != k:
                f = M[r, k]
                if f != 0.0:
                    for c in range(k, n + m):
                        M[r, c] -= f * M[k, c]
    return True, det


@njit(cache=True, error_model="numpy")
def _solve_into(A: np.ndarray, b: np.ndarray, x: np.ndarray, Sx: np.ndarray,
                X: np.ndarray) -> tuple[bool, float]:  # fmt: skip
    """x with A x = -b (the Newton step of residual b) for a bordered system [J; row] (16 x 16), by its block
    structure (each axle's local 4 x 4 block, then the 4 x 4 Schur complement on p1 p2 p3 a), with workspaces
    Sx (4,5), X (3,4,9); the dense LU where a local block is near singular or the matrix lacks the structure.
    Returns (regular, sign of det A)."""
    structured = True
    for i in range(3):
        for r in range(4):
            rr = _LOC_ROW[i, r]
            for j in range(3):
                if j != i:
                    for c in range(4):
                        if A[rr, _LOC_COL[j, c]] != 0.0:
                            structured = False
    det = _BLOCK_SIGN
    if structured:
        for r in range(4):
            for c in range(4):
                Sx[r, c] = A[_BOR_ROW[r], _BOR_COL[c]]
            Sx[r, 4] = -b[_BOR_ROW[r]]
        for i in range(3):
            Mi = X[i]
            for r in range(4):
                rr = _LOC_ROW[i, r]
                for c in range(4):
                    Mi[r, c] = A[rr, _LOC_COL[i, c]]
                    Mi[r, 4 + c] = A[rr, _BOR_COL[c]]
                Mi[r, 8] = -b[rr]
            ok, d = _gauss(Mi, 4, LOCAL_PIVOT)
            if not ok:
                structured = False
                break
            det *= d
            # Schur complement: S -= C L^-1 [B | f]
            for r in range(4):
                for k in range(4):
                    ck = A[_BOR_ROW[r], _LOC_COL[i, k]]
                    if ck != 0.0:
                        for c in range(5):
                            Sx[r, c] -= ck * Mi[k, 4 + c]
    if structured:
        ok, d = _gauss(Sx, 4, 0.0)
        if ok:
            det *= d
            for c in range(4):
                x[_BOR_COL[c]] = Sx[c, 4]
            for i in range(3):
                for r in range(4):
                    v = X[i, r, 8]
                    for c in range(4):
                        v -= X[i, r, 4 + c] * Sx[c, 4]
                    x[_LOC_COL[i, r]] = v
            return True, 1.0 if det >= 0.0 else -1.0
    xd, ok = solve(A, -b)
    x[:] = xd
    return ok, det_sign(A)


@njit(cache=True, error_model="numpy")
def solve_bordered(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool, float]:
    """_solve_into with its own arrays: (x, regular, sign of det A)."""
    x = np.empty(16)
    ok, sgn = _solve_into(A, -b, x, np.empty((4, 5)), np.empty((3, 4, 9)))
    return x, ok, sgn


@njit(cache=True, error_model="numpy")
def det_sign(A: np.ndarray) -> float:
    """continuation.orientation's sign of det A: 1 where det >= 0 (a singular matrix included), else -1."""
    M, _, ok, sgn = _lu(A)
    if not ok:
        return 1.0
    d = sgn
    for k in range(A.shape[0]):
        d *= M[k, k]
    return 1.0 if d >= 0.0 else -1.0


@njit(cache=True, error_model="numpy")
def _border_into(B: np.ndarray, J: np.ndarray, row: np.ndarray, w: np.ndarray) -> None:
    """B = [J / w; row] (x / 1.0 is x: only the columns weighted otherwise are divided)."""
    for v in range(16):
        if w[v] == 1.0:
            for e in range(15):
                B[e, v] = J[e, v]
        else:
            for e in range(15):
                B[e, v] = J[e, v] / w[v]
    for v in range(16):
        B[15, v] = row[v]


@njit(cache=True, error_model="numpy")
def _tangent_into(J: np.ndarray, prev: np.ndarray, w: np.ndarray, t: np.ndarray, B: np.ndarray, rhs: np.ndarray,
                  Sx: np.ndarray, X: np.ndarray) -> tuple[bool, float]:  # fmt: skip
    """continuation.tangent into t: the unit tangent (scaled variables) at the Jacobian J, oriented along prev;
    False where the bordered matrix B = [J / w; prev] is singular; and the sign of det [J / w; t], which is that
    of det B: with B v = e_16 (so prev . v = 1) and t = v / |v|, the two matrices differ by e_16 (t - prev) in
    the last row, so det [J / w; t] = det B (1 + (t - prev) . v) = det B |v|."""
    _border_into(B, J, prev, w)
    rhs[:] = 0.0
    rhs[15] = -1.0  # _solve_into solves B t = -rhs
    ok, sgn = _solve_into(B, rhs, t, Sx, X)
    if not ok:
        return False, 1.0
    nn = 0.0
    for v in range(16):
        nn += t[v] * t[v]
    nn = math.sqrt(nn)
    for v in range(16):
        t[v] = t[v] / nn
    return True, sgn


@njit(cache=True, error_model="numpy")
def tangent(J: np.ndarray, prev: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, bool, float]:
    """_tangent_into with its own arrays: (t, regular, sign of det [J / w; t])."""
    t = np.empty(16)
    ok, sgn = _tangent_into(J, prev, w, t, np.empty((16, 16)), np.empty(16), np.empty((4, 5)), np.empty((3, 4, 9)))
    return t, ok, sgn


@njit(cache=True, error_model="numpy")
def orientation(J: np.ndarray, t: np.ndarray, w: np.ndarray) -> float:
    """continuation.orientation: sign of det [J / w; t]."""
    B = np.empty((16, 16))
    _border_into(B, J, t, w)
    return det_sign(B)


@njit(cache=True, error_model="numpy")
def margin(prm: np.ndarray, z: np.ndarray, i: int) -> float:
    """Lift margin of axle i (rollmodel.lift_margins)."""
    d0 = prm[D0T + i]
    u = z[3 + 5 * i]
    return (d0 * math.cos(u) + prm[TP + 4 * i + 1] * math.sin(u) - z[2 + 5 * i]) / d0


@njit(cache=True, error_model="numpy")
def _margin_grad(prm: np.ndarray, z: np.ndarray, i: int) -> tuple[float, float]:
    """The two non-zero entries of the margin's gradient: d/dh, d/du of axle i."""
    d0 = prm[D0T + i]
    u = z[3 + 5 * i]
    return -1.0 / d0, (prm[TP + 4 * i + 1] * math.cos(u) - d0 * math.sin(u)) / d0


@njit(cache=True, error_model="numpy")
def margin_gradient(prm: np.ndarray, z: np.ndarray, i: int) -> np.ndarray:
    g = np.zeros(16)
    g[2 + 5 * i], g[3 + 5 * i] = _margin_grad(prm, z, i)
    return g


@njit(cache=True, error_model="numpy")
def _scale(prm: np.ndarray) -> float:
    return (prm[W] + prm[W + 1] + prm[W + 2]) * prm[LS]


@njit(cache=True, error_model="numpy")
def _err(G: np.ndarray, sc: float) -> float:
    e = 0.0
    for v in G:
        a = abs(v)
        if a > e or a != a:
            e = a
    return e / sc


@njit(cache=True, error_model="numpy")
def newton(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, z0: np.ndarray, unknowns: np.ndarray, tol: float,
           max_iter: int) -> tuple[np.ndarray, bool, bool]:  # fmt: skip
    """ScalarSystem.newton (= rollmodel.newton for one vehicle): damped Newton for the columns `unknowns`.
    Returns (z, converged, regular): regular False where a matrix was exactly singular (the reference then
    stops (ScalarSystem) or takes the least-squares step (rollmodel.newton))."""
    sc = _scale(prm)
    z = z0.copy()
    nu = unknowns.shape[0]
    G = np.empty(15)
    J = np.empty((15, 16))
    Gt = np.empty(15)
    Jt = np.empty((15, 16))
    trial = np.empty(16)
    equations(prm, dp, fp, z, G, J, True)
    err = _err(G, sc)
    A = np.empty((nu, nu))
    for _ in range(max_iter):
        if err < tol:
            return z, True, True
        for e in range(nu):
            for v in range(nu):
                A[e, v] = J[e, unknowns[v]]
        dx, ok = solve(A, -G)
        if not ok:
            return z, False, False
        frac = 1.0
        accepted = False
        for _half in range(6):
            trial[:] = z
            for v in range(nu):
                trial[unknowns[v]] += frac * dx[v]
            equations(prm, dp, fp, trial, Gt, Jt, True)
            et = _err(Gt, sc)
            if et < err:
                z[:] = trial
                G[:] = Gt
                J[:, :] = Jt
                err = et
                accepted = True
                break
            frac *= 0.5
        if not accepted:
            for v in range(nu):
                z[unknowns[v]] += dx[v]
            equations(prm, dp, fp, z, G, J, True)
            err = _err(G, sc)
        if not np.isfinite(err):
            return z, False, True
    return z, err < tol, True


@njit(cache=True, error_model="numpy")
def _ev_aug(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, x: np.ndarray, c: np.ndarray, target: float, axle: int,
            F: np.ndarray, A: np.ndarray, G: np.ndarray, J: np.ndarray, sc: float) -> float:  # fmt: skip
    """[equations; extra] at x into F (16,), A (16,16); extra: c . x - target (axle < 0) or axle's lift margin."""
    equations(prm, dp, fp, x, G, J, True)
    for e in range(15):
        F[e] = G[e]
        for v in range(16):
            A[e, v] = J[e, v]
    if axle < 0:
        r = 0.0
        for v in range(16):
            r += c[v] * x[v]
            A[15, v] = c[v] * sc
        F[15] = (r - target) * sc
    else:
        F[15] = margin(prm, x, axle) * sc
        gh, gu = _margin_grad(prm, x, axle)
        for v in range(16):
            A[15, v] = 0.0
        A[15, 2 + 5 * axle] = gh * sc
        A[15, 3 + 5 * axle] = gu * sc
    return _err(F, sc)


@njit(cache=True, error_model="numpy")
def newton_augmented(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, x0: np.ndarray, c: np.ndarray, target: float,
                     axle: int, max_iter: int) -> tuple[np.ndarray, bool, np.ndarray]:  # fmt: skip
    """continuation.newton_augmented_j on [equations; extra] (extra as _ev_aug): (x, converged, Jacobian (15,16)
    of the equations at x)."""
    sc = _scale(prm)
    x = x0.copy()
    G = np.empty(15)
    J = np.empty((15, 16))
    F = np.empty(16)
    A = np.empty((16, 16))
    Ft = np.empty(16)
    At = np.empty((16, 16))
    Af = np.empty((16, 16))
    dx = np.empty(16)
    dx2 = np.empty(16)
    trial = np.empty(16)
    Sx = np.empty((4, 5))
    X = np.empty((3, 4, 9))
    err = _ev_aug(prm, dp, fp, x, c, target, axle, F, A, G, J, sc)
    for _ in range(max_iter):
        if err < TOL:
            return x, True, A[:15].copy()
        ok, _ = _solve_into(A, F, dx, Sx, X)
        if not ok:
            return x, False, A[:15].copy()
        frac = 1.0
        accepted = False
        for half in range(6):
            for v in range(16):
                trial[v] = x[v] + frac * dx[v]
            et = _ev_aug(prm, dp, fp, trial, c, target, axle, Ft, At, G, J, sc)
            if half == 0:
                Af[:, :] = At
            if et < err:
                x[:] = trial
                F[:] = Ft
                A[:, :] = At
                err = et
                accepted = True
                break
            frac *= 0.5
        if not accepted:
            # a kink of the laws: Newton from here with the full step's Jacobian, else the full step itself
            ok2, _ = _solve_into(Af, F, dx2, Sx, X)
            if ok2:
                for v in range(16):
                    trial[v] = x[v] + dx2[v]
                e2 = _ev_aug(prm, dp, fp, trial, c, target, axle, Ft, At, G, J, sc)
                if e2 < err:
                    x[:] = trial
                    F[:] = Ft
                    A[:, :] = At
                    err = e2
                    accepted = True
        if not accepted:
            for v in range(16):
                x[v] = x[v] + dx[v]
            err = _ev_aug(prm, dp, fp, x, c, target, axle, F, A, G, J, sc)
        if not np.isfinite(err):
            return x, False, A[:15].copy()
    return x, err < TOL, A[:15].copy()


# --- the batch solver's march (rollover.first_lift_many), one vehicle at a time -------------------------------


LSTSQ_RCOND = 16 * 2.220446049250313e-16  # numpy.linalg.lstsq's rcond=None for a 16 x 16 matrix (eps max(M, N))


@njit(cache=True, error_model="numpy")
def _lstsq_step(A: np.ndarray, F: np.ndarray, dx: np.ndarray) -> bool:
    """rollmodel.solve_each's step for a singular A (16,16): the least-squares dx with A dx = -F. Only where the
    reference certainly takes the same: A has exactly zero rows (an axle with no tyre on the ground; numpy's solve
    raises there whatever its rounding), the singular values below the cutoff are those rows' (one each: rounding
    noise of exact zeros) and the others are far above it; False otherwise (the reference decides)."""
    zero_rows = 0
    for r in range(16):
        nz = False
        for c in range(16):
            if A[r, c] != 0.0:
                nz = True
                break
        if not nz:
            zero_rows += 1
    if zero_rows == 0:
        return False
    x, _, _, sv = np.linalg.lstsq(A, -F, rcond=LSTSQ_RCOND)
    cut = LSTSQ_RCOND * sv[0]
    dropped = 0
    for v in sv:
        if v < cut:
            dropped += 1
        elif v <= 100.0 * cut:
            return False
    if dropped != zero_rows:
        return False
    for v in range(16):
        if not np.isfinite(x[v]):
            return False
        dx[v] = x[v]
    return True


@njit(cache=True, error_model="numpy")
def _newton_rows(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, x: np.ndarray, c: np.ndarray, target: float,
                 axle: int, max_iter: int, G: np.ndarray, J: np.ndarray, F: np.ndarray, A: np.ndarray, Ft: np.ndarray,
                 At: np.ndarray, dx: np.ndarray, trial: np.ndarray, Sx: np.ndarray,
                 X: np.ndarray) -> tuple[bool, bool]:  # fmt: skip
    """rollover._newton_rows for one vehicle (damping without extra evaluations), in place on x, with the
    workspaces G ... X; the Jacobian of the equations at the result is left in A[:15]; a singular matrix with an
    axle off the ground takes the least-squares step as the reference does (_lstsq_step). Returns (converged,
    regular: False where a singular matrix was left to the reference)."""
    sc = _scale(prm)
    err = _ev_aug(prm, dp, fp, x, c, target, axle, F, A, G, J, sc)
    done = err < TOL
    lam = 1.0
    fresh = True
    for _ in range(max_iter):
        if done:
            break
        if fresh:
            ok, _ = _solve_into(A, F, dx, Sx, X)
            if not ok and not _lstsq_step(A, F, dx):
                return False, False
        for v in range(16):
            trial[v] = x[v] + lam * dx[v]
        ne = _ev_aug(prm, dp, fp, trial, c, target, axle, Ft, At, G, J, sc)
        if ne < err or lam <= 1.0 / 8:
            x[:] = trial
            F[:] = Ft
            A[:, :] = At
            err = ne
            lam = min(2.0 * lam, 1.0)
            fresh = True
        else:
            lam *= 0.5
            fresh = False
        done = err < TOL
    return done and np.isfinite(err), True


@njit(cache=True, error_model="numpy")
def _dips(m0: float, m1: float, d0: float, d1: float, dip_margin: float) -> bool:
    """continuation.dips."""
    if not (m0 > 0 and m1 > 0 and d0 < 0 < d1):
        return False
    low = np.inf
    for k in range(17):
        t = k / 16.0
        h00 = 2 * t**3 - 3 * t**2 + 1
        h10 = t**3 - 2 * t**2 + t
        h01 = -2 * t**3 + 3 * t**2
        h11 = t**3 - t**2
        v = h00 * m0 + h10 * d0 + h01 * m1 + h11 * d1
        if v < low:
            low = v
    return low < dip_margin


@njit(cache=True, error_model="numpy")
def _wnorm(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """|(a - b) w|."""
    s = 0.0
    for v in range(16):
        d = (a[v] - b[v]) * w[v]
        s += d * d
    return math.sqrt(s)


@njit(cache=True, error_model="numpy")
def _wdot(a: np.ndarray, b: np.ndarray, w: np.ndarray, t: np.ndarray) -> float:
    """((a - b) w) . t."""
    s = 0.0
    for v in range(16):
        s += (a[v] - b[v]) * w[v] * t[v]
    return s


@njit(cache=True, error_model="numpy")
def _slope(prm: np.ndarray, z: np.ndarray, i: int, t: np.ndarray, w: np.ndarray) -> float:
    """margin_gradient(z, i) . (t / w): the margin's rate along the tangent t (scaled variables)."""
    gh, gu = _margin_grad(prm, z, i)
    return gh * (t[2 + 5 * i] / w[2 + 5 * i]) + gu * (t[3 + 5 * i] / w[3 + 5 * i])


@njit(cache=True, error_model="numpy")
def _turn_corner(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, x: np.ndarray, t_in: np.ndarray, ds0: float,
                 w: np.ndarray, min_frac: float, corr_iter: int, retrace_cos: float, x_out: np.ndarray,
                 t_dir: np.ndarray, t_new: np.ndarray, G: np.ndarray, J: np.ndarray, F: np.ndarray, A: np.ndarray,
                 Ft: np.ndarray, At: np.ndarray, dx: np.ndarray, trial: np.ndarray, Sx: np.ndarray, X: np.ndarray,
                 B: np.ndarray, rhs: np.ndarray) -> tuple[int, float, float]:  # fmt: skip
    """rollover._batch_turn for one vehicle (continuation.Follower._turn_corner): where no hyperplane ahead of the
    incoming tangent t_in cuts the path at x, step along the null direction of the Jacobian a little past the kink,
    in the orientation that turns least without retracing the incoming path. Into x_out, t_dir, t_new: the new
    state, the direction taken, the tangent there. Returns (1 turned, 0 no turn found, -1 a singular matrix; the
    step taken; the orientation there)."""
    lin = int(np.int64(-1))
    _, J0 = residual_jacobian(prm, dp, fp, x)
    big0 = 0.0
    for e in range(15):
        for v in range(16):
            if abs(J0[e, v]) > big0:
                big0 = abs(J0[e, v])
    best = -np.inf
    ds_out = 0.0
    h = ds0 * min_frac
    probe = np.empty(16)
    Jw = np.empty((15, 16))
    tc = np.empty(16)
    c = np.empty(16)
    xn = np.empty(16)
    for q in range(3):
        if best > -np.inf:
            break
        reach = 2.0 * 4.0**q  # 2, 8, 32 steps of the shortest length
        for v in range(16):
            probe[v] = x[v] + (reach * h) * t_in[v] / w[v]
        _, J1 = residual_jacobian(prm, dp, fp, probe)
        same = True
        dmax = 0.0
        for e in range(15):
            for v in range(16):
                if (J1[e, v] == 0.0) != (J0[e, v] == 0.0):
                    same = False
                d = abs(J1[e, v] - J0[e, v])
                if d > dmax:
                    dmax = d
        if same and dmax <= 1e-9 * big0:
            continue  # the same regime: no kink within reach
        for e in range(15):
            for v in range(16):
                Jw[e, v] = J1[e, v] / w[v]
        vt = np.linalg.svd(Jw)[2]
        for si in range(2):
            sign = 1.0 if si == 0 else -1.0
            dot = 0.0
            for v in range(16):
                tc[v] = sign * vt[15, v]
                dot += tc[v] * t_in[v]
            if not dot >= -retrace_cos:
                continue  # back along the way we came
            for fi in range(2):
                dsk = ds0 * (1.0 / 8 if fi == 0 else 1.0 / 32)
                target = 0.0
                for v in range(16):
                    c[v] = tc[v] * w[v]
                    target += c[v] * x[v]
                target += dsk
                for v in range(16):
                    xn[v] = x[v] + dsk * tc[v] / w[v]
                ok, reg = _newton_rows(prm, dp, fp, xn, c, target, lin, corr_iter, G, J, F, A, Ft, At, dx, trial,
                                       Sx, X)  # fmt: skip
                if not reg:
                    return -1, 0.0, 1.0
                nd = _wnorm(xn, x, w)
                cos_in = _wdot(xn, x, w, t_in) / max(nd, 1e-300)
                if ok and cos_in >= -retrace_cos and cos_in > best:
                    best = cos_in
                    x_out[:] = xn
                    t_dir[:] = tc
                    ds_out = dsk
                if ok:
                    break
    if not best > -np.inf:
        return 0, 0.0, 1.0
    _, Jn = residual_jacobian(prm, dp, fp, x_out)
    ok, sgn = _tangent_into(Jn, t_dir, w, t_new, B, rhs, Sx, X)
    if not ok:
        return -1, 0.0, 1.0
    return 1, ds_out, sgn


@njit(cache=True, error_model="numpy")
def _first_lift_one(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, step: float, p3_max: float, max_rounds: int,
                    consts: np.ndarray, out: np.ndarray) -> int:  # fmt: skip
    """One vehicle of rollover.first_lift_many; out = (ay, trailer roll, axle 1-3). Where the step cannot be
    shortened further it ends at a wheel on the edge of lifting or turns the corner of the laws as the reference
    does (_lift_at_end, _batch_turn). Returns DONE; SCALAR where the reference gives the vehicle to the
    single-vehicle continuation (a path that ends without a lift or at a corner it cannot turn, a lift not placed
    within its step); REFERENCE where the reference must finish it (a singular matrix it handles otherwise); or
    NO_STATIC."""
    w_a, corr_iter, min_frac, locate_frac, max_dev, lift_tol, dip_margin, max_x0, end_margin, retrace_cos = (
        consts[0], int(consts[1]), consts[2], consts[3], consts[4], consts[5], consts[6], consts[7], consts[8],
        consts[9])  # fmt: skip
    w = np.ones(16)
    w[0] = w_a
    z, ok, reg = newton(prm, dp, fp, np.zeros(16), np.arange(15), TOL, 40)
    if not reg:
        return REFERENCE
    if not ok:
        return NO_STATIC
    G, J, F, A = np.empty(15), np.empty((15, 16)), np.empty(16), np.empty((16, 16))
    Ft, At = np.empty(16), np.empty((16, 16))
    dx, trial, Sx, X = np.empty(16), np.empty(16), np.empty((4, 5)), np.empty((3, 4, 9))
    # int64 variables, not literals: literal arguments would compile a specialisation of every callee each
    lin = int(np.int64(-1))
    loc_iter = int(np.int64(30))
    B = np.empty((16, 16))
    rhs = np.empty(16)
    _, J0 = residual_jacobian(prm, dp, fp, z)
    e = np.zeros(16)
    e[15] = 1.0
    t = np.empty(16)
    ok, _ = _tangent_into(J0, e, w, t, B, rhs, Sx, X)
    if not ok:
        return REFERENCE
    orient = orientation(J0, t, w)
    ds0 = min(step / max(abs(t[15]), 1e-3), max_x0 * w[0] / max(abs(t[0]), 1e-12))
    ds = ds0
    m = np.empty(3)
    mn = np.empty(3)
    for i in range(3):
        m[i] = margin(prm, z, i)
    bracket = False
    zn = np.empty(16)
    pred = np.empty(16)
    c = np.empty(16)
    t_new = np.empty(16)
    t_turn = np.empty(16)
    Jn = np.empty((15, 16))
    lo_z = np.empty(16)
    lo_t = np.empty(16)
    hi_z = np.empty(16)
    br_ds = ds
    for _ in range(max_rounds):
        target = 0.0
        for v in range(16):
            pred[v] = z[v] + ds * t[v] / w[v]
            c[v] = t[v] * w[v]
            target += c[v] * z[v]
        target += ds
        zn[:] = pred
        okn, reg = _newton_rows(prm, dp, fp, zn, c, target, lin, corr_iter, G, J, F, A, Ft, At, dx, trial, Sx, X)
        if not reg:
            return REFERENCE
        at_min = ds <= ds0 * min_frac
        okn = okn and (_wnorm(zn, pred, w) <= max_dev * ds or at_min)
        if okn:
            Jn[:, :] = A[:15]
            ok, sgn = _tangent_into(Jn, t, w, t_new, B, rhs, Sx, X)
            if not ok:
                return REFERENCE
            for v in range(16):
                t_new[v] = t_new[v] * (orient * sgn)
            okn = _wdot(zn, z, w, t_new) > 0.0 or at_min
        if not okn:
            ds *= 0.5
            if ds >= ds0 * min_frac:
                continue
            # the path ends or turns a corner of the laws: a wheel at the edge of lifting lifts right there
            # (rollover._lift_at_end), else the corner is turned (_batch_turn) and that step is the one taken
            ax = 0
            for i in range(1, 3):
                if m[i] < m[ax]:
                    ax = i
            if m[ax] < end_margin:
                ze = z.copy()
                oke, reg = _newton_rows(prm, dp, fp, ze, e, 0.0, ax, loc_iter, G, J, F, A, Ft, At, dx, trial, Sx, X)
                if not reg:
                    return REFERENCE
                if oke:
                    out[0], out[1], out[2] = ze[0], ze[15], ax + 1
                    return DONE
            turned, ds_t, orient_t = _turn_corner(prm, dp, fp, z, t, ds0, w, min_frac, corr_iter, retrace_cos,
                                                  zn, t_turn, t_new, G, J, F, A, Ft, At, dx, trial, Sx, X, B,
                                                  rhs)  # fmt: skip
            if turned != 1:
                return SCALAR if turned == 0 else REFERENCE  # no way round the corner: the single-vehicle follower
            t[:] = t_turn  # the direction the corner was turned in
            ds = ds_t
            orient = orient_t
        for i in range(3):
            mn[i] = margin(prm, zn, i)
        long = ds > ds0 * min_frac
        dip = False
        for i in range(3):
            d0 = _slope(prm, z, i, t, w) * ds
            d1 = _slope(prm, zn, i, t_new, w) * ds
            dip = dip or (long and _dips(m[i], mn[i], d0, d1, dip_margin))
        if dip:
            ds *= 0.5
            continue
        cross = False
        for i in range(3):
            if m[i] > lift_tol and mn[i] <= lift_tol:
                cross = True
        if cross and ds > ds0 * locate_frac:
            ds *= 0.5
            continue
        if cross:
            lo_z[:] = z
            lo_t[:] = t
            hi_z[:] = zn
            br_ds = ds
            bracket = True
            break
        t[:] = t_new
        z[:] = zn
        m[:] = mn
        ds = min(2.0 * ds, ds0)
        if z[15] > p3_max or (z[15] < -step and z[0] < 0):
            return SCALAR
    if not bracket:
        return SCALAR
    best = np.inf
    found = False
    ze = np.empty(16)
    for i in range(3):
        m0 = margin(prm, lo_z, i)
        m1 = margin(prm, hi_z, i)
        if not (m0 > lift_tol and m1 <= lift_tol):
            continue
        f = m0 / (m0 - m1)
        for v in range(16):
            ze[v] = lo_z[v] + f * (hi_z[v] - lo_z[v])
        oke, reg = _newton_rows(prm, dp, fp, ze, e, 0.0, i, loc_iter, G, J, F, A, Ft, At, dx, trial, Sx, X)
        if not reg:
            return REFERENCE
        sigma = _wdot(ze, lo_z, w, lo_t)
        reach = 1.5 * max(br_ds, _wnorm(hi_z, lo_z, w))
        near = _wnorm(ze, lo_z, w) <= reach
        if not (oke and near and sigma >= -1e-9 * br_ds and sigma <= br_ds * (1 + 1e-9)):
            return SCALAR  # not placed within its step
        if sigma < best:
            best = sigma
            out[0], out[1], out[2] = ze[0], ze[15], i + 1
            found = True
    return DONE if found else SCALAR


@njit(cache=True, error_model="numpy")
def first_lift_batch(prm: np.ndarray, dp: np.ndarray, fp: np.ndarray, step: float, p3_max: float, max_rounds: int,
                     consts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """_first_lift_one for every vehicle: (results (N,3): ay, trailer roll, axle; status (N,))."""
    n = prm.shape[0]
    out = np.full((n, 3), np.nan)
    status = np.empty(n, dtype=np.int64)
    for v in range(n):
        status[v] = _first_lift_one(prm[v], dp[v], fp[v], step, p3_max, max_rounds, consts, out[v])
    return out, status
