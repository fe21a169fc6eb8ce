"""Simulated loads on the four scale cells, from the roll model's tilt mode.

The scale section has two long pads, the high-side pad and the low-side pad, each on a front and a rear cell;
the cells see only the load perpendicular to the deck (report section 4). For the axle groups on the pads,
the tyre loads come from ``model.tilt.tilt_loads`` (ground-normal loads of the whole vehicle on a deck tilted
by theta; high side = the raised side). On top of that this module adds what a real scale shows:

- pad tare: each pad's own weight, whose normal component is ``pad_tare_n * cos(theta)``, split over its cells;
- the longitudinal split: a group whose load centre is ``position_m`` ahead of the rear cell line puts
  ``position_m / cell_spacing_m`` of its pad load on the front cell (a simply supported beam);
- suspension friction hysteresis: the high-side load lags the equilibrium by ``hysteresis_deg`` of load
  transfer, ahead on the way up and behind on the way down, turning over smoothly within ~0.2 deg of travel;
- a cargo shift: a step change of a group's lateral load transfer (``shift_cargo``);
- cell noise (a fraction of full scale, seeded) and slow linear drift (seeded rates).

Deterministic given the seed and the call sequence. ``ideal`` and ``ideal_many`` are pure (no noise, drift,
hysteresis or cargo shift).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from model import rollmodel as rm
from model.inputs import UserInputError
from model.units import DEG, G0
from model.vehicle import Vehicle

GROUPS = ("front", "tractor_rear", "trailer")
_AXLE = {"front": 0, "tractor_rear": 1, "trailer": 2}

Array = NDArray[np.float64]
TiltFn = Callable[[Vehicle, float], Any]  # -> object with .high_n and .low_n (3 floats, N)
TiltManyFn = Callable[[Vehicle, Array], tuple[Array, Array]]
OnPad = Iterable[str] | Mapping[str, float | tuple[float, float]]

RATE_PROBE_DEG = 0.5  # angle step used once to measure each axle's load transfer per degree


class CellLoads(NamedTuple):
    """Loads on the four cells, N, perpendicular to the deck."""

    high_front_n: float
    high_rear_n: float
    low_front_n: float
    low_rear_n: float


class PadLoadError(UserInputError):
    """Impossible pad-load input; the message says which."""


def _default_tilt() -> tuple[TiltFn, TiltManyFn | None, Any]:
    """The roll model's tilt mode (model.tilt): loads at one angle, at many, and its tilting path."""
    from model import tilt

    return tilt.tilt_loads, tilt.tilt_loads_many, tilt.TiltPath


class TiltSolver:
    """``model.tilt.tilt_loads`` for one vehicle, cheaply: the vehicle's tilting path (``model.tilt.TiltPath``) is
    followed once from level and kept (extended when the deck goes higher); at each angle the last answer within the
    same rising step of the path starts the Newton (``warm``), checked to lie on that step, else the path's chord
    across the angle does, as a fresh follow from level gives it. The answer is the branch a deck tilting up from
    level reaches, whatever the order of the angles (no cold start that could land on another branch).

    One path per vehicle, kept for the whole run: no fault changes the vehicle the roll model sees (a cargo shift is
    added to the loads by PadLoadModel). ``usable``: the path's fast scaled system equals the model's own (checked
    at construction). ``kernel``: the fixed-angle Newton and the tyre forces run in the roll model's compiled kernel
    (model.kernel, where numba is installed; checked against the model's own system at construction): the same
    answers to ~1e-15, ~4x cheaper per moving-deck frame."""

    def __init__(self, vehicle: Vehicle, path_cls: Any):
        self.vehicle = vehicle
        self._P = rm.model_arrays([vehicle])
        self.kernel = False  # the warm fixed-angle Newton runs in the roll model's compiled kernel
        cls = _kernel_path_cls(path_cls, self._P)
        if cls is not None:
            self.path = cls(self._P, warm=True, title=vehicle.title)
            self.kernel = self._check()
        if not self.kernel:
            self.path = path_cls(self._P, warm=True, title=vehicle.title)
        self._lock = threading.Lock()  # the physics thread and a reader of the deck's truth may both ask
        self.solves = 0
        self.usable = self._check()

    def _check(self) -> bool:
        try:
            c = np.cos(np.array([3.0 * DEG]))
            ref = rm.ScalarSystem(self._P.scaled_loads(c))
            mine = self.path.scaled_system(float(c[0]))
            if not (mine.C == ref.C and mine.scale == ref.scale):
                return False
            if getattr(mine, "_kp", None) is None:
                return True
            # the kernel's system at cos(3 deg) must be the model's own: same residual and Jacobian
            z = rm.ScalarSystem(self._P).newton(np.zeros(rm.N_Z), rm.TILT_UNKNOWNS)[0]
            z[rm.IDX_A] = math.tan(3.0 * DEG)
            g_ref, j_ref = ref.residual_jacobian(z)
            g, j = mine.residual_jacobian(z)
            tol = 1e-9 * ref.scale
            return bool(np.allclose(g, g_ref, rtol=0.0, atol=tol) and np.allclose(j, j_ref, rtol=1e-9, atol=tol))
        except (AttributeError, TypeError, ValueError, IndexError):
            return False

    def axle_loads(self, theta_rad: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(high, low) deck-normal loads per axle group (N) at deck angle theta_rad, on the vehicle's tilting path.
        Raises model.tilt.TiltError beyond the path's highest angle (the vehicle tips)."""
        with self._lock:
            self.solves += 1
            if self.kernel:  # the state on the path, its tyre forces by the kernel (the same sums, ~1e-15)
                f = self.path.tyre_forces(self.path.state(theta_rad))
                return (f[0] + f[1], f[4] + f[5], f[8] + f[9]), (f[2] + f[3], f[6] + f[7], f[10] + f[11])
            r = self.path.loads(theta_rad)
        return tuple(r.high_n), tuple(r.low_n)


def _kernel_path_cls(path_cls: Any, P: rm.ModelArrays) -> Any:
    """``path_cls`` (model.tilt.TiltPath) with its fixed-angle systems on the roll model's compiled kernel (the
    kernel's parameters of the level vehicle with the load scale set to cos theta), or None without a kernel. The
    same equations and tolerance as the pure-Python system (the same answers to ~1e-15), ~5x cheaper per frame."""
    try:
        base = rm.ScalarSystem(P)
        kp = getattr(base, "_kp", None)
        if kp is None or getattr(path_cls, "scaled_system", None) is None:
            return None
        from model import kernel as kmod

        prm0, dp, fp = kp
        k = base._k
        ls = int(kmod.LS)
    except (AttributeError, ImportError, TypeError, ValueError):
        return None

    class KernelTiltPath(path_cls):  # type: ignore[misc,valid-type]
        def scaled_system(self, cos_t: float) -> rm.ScalarSystem:
            sysm = super().scaled_system(cos_t)
            prm = prm0.copy()
            prm[ls] = cos_t
            sysm._kp = (prm, dp, fp)
            sysm._k = k
            return sysm

        @staticmethod
        def tyre_forces(z: Array) -> list[float]:
            """Deck-normal tyre forces (N, 12, axle-major as ScalarSystem.tyre_forces) of state z: the tyres'
            deflections alone (no load scale)."""
            return k.point_values(prm0, dp, fp, np.ascontiguousarray(z, dtype=np.float64))[:12].tolist()  # type: ignore[no-any-return]

    return KernelTiltPath


def smooth_direction(u: float | Array) -> Any:
    """Friction state in -1..1 from the play variable u in -1..1: a cubic with zero slope at both ends."""
    return u * (3.0 - u * u) / 2.0


class PadLoadModel:
    """Cell loads for a vehicle on the scale.

    pad_tare_n: weight of ONE pad resting on its two cells (N, level deck).
    cell_spacing_m: distance between a pad's front and rear cell lines (m).
    full_scale_n, noise_fraction: cell noise is noise_fraction * full_scale_n (N, 1 sigma) per cell.
    drift_n_per_s: 1 sigma of each cell's (random, constant) drift rate (N/s).
    hysteresis_deg: friction band as an angle of load transfer (deg); 0 disables it.
    hysteresis_band_deg: deck travel over which the friction turns over after a reversal (deg).
    tilt_fn / tilt_many_fn: the tilt mode (default: model.tilt.tilt_loads / tilt_loads_many).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        pad_tare_n: float = 4000.0,
        cell_spacing_m: float = 3.6,
        full_scale_n: float = 100_000.0,
        noise_fraction: float = 2e-5,
        drift_n_per_s: float = 0.0,
        hysteresis_deg: float = 0.0,
        hysteresis_band_deg: float = 0.2,
        seed: int = 0,
        tilt_fn: TiltFn | None = None,
        tilt_many_fn: TiltManyFn | None = None,
    ):
        for name, val in (
            ("pad_tare_n", pad_tare_n),
            ("noise_fraction", noise_fraction),
            ("drift_n_per_s", drift_n_per_s),
            ("hysteresis_deg", hysteresis_deg),
        ):
            if not (math.isfinite(val) and val >= 0):
                raise PadLoadError(f"{name} = {val!r} must be a number >= 0")
        for name, val in (
            ("cell_spacing_m", cell_spacing_m),
            ("full_scale_n", full_scale_n),
            ("hysteresis_band_deg", hysteresis_band_deg),
        ):
            if not (math.isfinite(val) and val > 0):
                raise PadLoadError(f"{name} = {val!r} must be a positive number")
        solver: TiltSolver | None = None
        if tilt_fn is None:
            tilt_fn, default_many, path_cls = _default_tilt()
            tilt_many_fn = tilt_many_fn or default_many
            try:
                solver = TiltSolver(vehicle, path_cls) if path_cls is not None else None
            except Exception:  # noqa: BLE001 - the plain tilt mode then runs, and says what is wrong at its first angle
                solver = None
        self.solver = solver if solver is not None and solver.usable else None
        self._memo: tuple[float, tuple[tuple[float, ...], tuple[float, ...]]] | None = None
        self.vehicle = vehicle
        self.tilt_fn = tilt_fn
        self.tilt_many_fn = tilt_many_fn
        self.pad_tare_n = float(pad_tare_n)
        self.cell_spacing_m = float(cell_spacing_m)
        self.noise_n = noise_fraction * full_scale_n
        self.hysteresis_deg = float(hysteresis_deg)
        self.band_rad = hysteresis_band_deg * DEG
        seeds = np.random.SeedSequence(seed).spawn(2)
        self._noise_rng = np.random.default_rng(seeds[0])
        self.drift_rates_n_per_s = np.random.default_rng(seeds[1]).normal(0.0, 1.0, 4) * drift_n_per_s
        self._cargo_n = [0.0, 0.0, 0.0]  # high-side transfer at level per axle, N
        self._u = 0.0  # play variable of the friction, -1 (last moved down) .. +1 (last moved up)
        self._theta_prev: float | None = None
        self._rate_n_per_deg: tuple[float, float, float] | None = None

    # --- inputs -------------------------------------------------------------------------
    def _placements(self, on_pad: OnPad) -> list[tuple[int, float, float]]:
        """(axle index, front-cell share, load share) per group on the pads."""
        items: Iterable[tuple[str, Any]]
        if isinstance(on_pad, Mapping):
            items = on_pad.items()
        elif isinstance(on_pad, str):
            raise PadLoadError(f"on_pad must be a set of group names, not the string {on_pad!r}")
        else:
            items = ((g, None) for g in on_pad)
        out: list[tuple[int, float, float]] = []
        for group, where in items:
            if group not in _AXLE:
                raise PadLoadError(f"unknown axle group {group!r} on the pads (known: {', '.join(GROUPS)})")
            share = 1.0
            if where is None:
                pos = self.cell_spacing_m / 2
            elif isinstance(where, tuple):
                pos, share = float(where[0]), float(where[1])
            else:
                pos = float(where)
            if not (math.isfinite(pos) and 0.0 <= pos <= self.cell_spacing_m):
                raise PadLoadError(
                    f"group {group!r} load centre {pos!r} m is off the pads (0..{self.cell_spacing_m:g} m "
                    "ahead of the rear cell line)"
                )
            if not (math.isfinite(share) and 0.0 <= share <= 1.0):
                raise PadLoadError(f"group {group!r} load share {share!r} must be within 0..1")
            out.append((_AXLE[group], pos / self.cell_spacing_m, share))
        return out

    # --- tilt mode ------------------------------------------------------------------------
    def _axle_loads(self, theta_rad: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Per axle group, (high, low) loads (N) at deck angle theta_rad; the last angle's answer is kept (a deck
        at rest, or a vehicle driving on a level deck, asks for the same angle at every emission)."""
        if not math.isfinite(theta_rad):
            raise PadLoadError(f"deck angle {theta_rad!r} rad is not a number")
        memo = self._memo
        if memo is not None and memo[0] == theta_rad:
            return memo[1]
        if self.solver is not None:
            out = self.solver.axle_loads(theta_rad)
        else:
            r = self.tilt_fn(self.vehicle, theta_rad)
            out = tuple(r.high_n), tuple(r.low_n)
        self._memo = (theta_rad, out)
        return out

    def transfer_rate_n_per_deg(self) -> tuple[float, float, float]:
        """Per axle, the high-side load lost per degree of tilt near level (N/deg), measured once."""
        if self._rate_n_per_deg is None:
            h0, _ = self._axle_loads(0.0)
            h1, _ = self._axle_loads(RATE_PROBE_DEG * DEG)
            r = tuple(max(0.0, (a - b) / RATE_PROBE_DEG) for a, b in zip(h0, h1, strict=True))
            self._rate_n_per_deg = (r[0], r[1], r[2])
        return self._rate_n_per_deg

    def _tare(self, cos_t: Any) -> Any:
        return self.pad_tare_n * cos_t / 2.0  # per cell

    def ideal(self, theta_rad: float, on_pad: OnPad) -> CellLoads:
        """Noise-free cell loads (N) for the groups on the pads at deck angle theta_rad: tyre loads + tare."""
        high, low = self._axle_loads(theta_rad)
        return self._assemble(theta_rad, high, low, self._placements(on_pad))

    def _assemble(
        self, theta_rad: float, high: Iterable[float], low: Iterable[float], places: list[tuple[int, float, float]]
    ) -> CellLoads:
        hi, lo = list(high), list(low)
        tare = self._tare(math.cos(theta_rad))
        hf = hr = lf = lr = tare
        for axle, front, share in places:
            h, l = hi[axle] * share, lo[axle] * share
            hf += h * front
            hr += h * (1.0 - front)
            lf += l * front
            lr += l * (1.0 - front)
        return CellLoads(hf, hr, lf, lr)

    def ideal_many(self, thetas_rad: Array, on_pad: OnPad) -> Array:
        """Vectorised ideal(): (N, 4) cell loads for an array of deck angles (rad)."""
        th = np.asarray(thetas_rad, dtype=float)
        if not np.all(np.isfinite(th)):
            raise PadLoadError("deck angles must be finite numbers")
        if self.tilt_many_fn is not None:
            high, low = self.tilt_many_fn(self.vehicle, th)
        else:
            rows = [self._axle_loads(float(t)) for t in th]
            high = np.array([r[0] for r in rows], dtype=float).reshape(len(th), 3)
            low = np.array([r[1] for r in rows], dtype=float).reshape(len(th), 3)
        return self._assemble_many(th, np.asarray(high), np.asarray(low), self._placements(on_pad))

    def _assemble_many(self, th: Array, high: Array, low: Array, places: list[tuple[int, float, float]]) -> Array:
        out = np.empty((len(th), 4))
        out[:] = self._tare(np.cos(th))[:, None]
        for axle, front, share in places:
            h, l = high[:, axle] * share, low[:, axle] * share
            out[:, 0] += h * front
            out[:, 1] += h * (1.0 - front)
            out[:, 2] += l * front
            out[:, 3] += l * (1.0 - front)
        return out

    # --- disturbances ---------------------------------------------------------------------
    def shift_cargo(self, group: str, lateral_shift_m: float) -> float:
        """Shift the group's sprung load sideways by lateral_shift_m (m, + toward the high side), as a step.

        The group's high side gains (sprung mass) * g * shift / (track between dual centres) at level, scaled by
        cos(theta); the low side loses the same. Shifts add up. Returns the level transfer added (N).
        """
        if group not in _AXLE:
            raise PadLoadError(f"unknown axle group {group!r} (known: {', '.join(GROUPS)})")
        if not math.isfinite(lateral_shift_m):
            raise PadLoadError(f"cargo shift {lateral_shift_m!r} m is not a number")
        i = _AXLE[group]
        v = self.vehicle
        sprung_kg = getattr(v, f"WAXL{i + 1}") - getattr(v, f"WU{i + 1}")
        track_m = 2.0 * getattr(v, f"T{i + 1}") + getattr(v, f"A{i + 1}")
        transfer = sprung_kg * G0 * lateral_shift_m / track_m
        self._cargo_n[i] += transfer
        return transfer

    def clear_cargo_shift(self) -> None:
        self._cargo_n = [0.0, 0.0, 0.0]

    def _advance_friction(self, theta_rad: float) -> float:
        if self._theta_prev is not None:
            self._u = min(1.0, max(-1.0, self._u + 2.0 * (theta_rad - self._theta_prev) / self.band_rad))
        self._theta_prev = theta_rad
        return float(smooth_direction(self._u))

    def _offsets(self, s: float, cos_t: float) -> list[float]:
        """High-side load offset per axle (N): friction lag plus cargo shift."""
        rate = self.transfer_rate_n_per_deg() if self.hysteresis_deg > 0 else (0.0, 0.0, 0.0)
        return [s * self.hysteresis_deg * rate[i] + self._cargo_n[i] * cos_t for i in range(3)]

    # --- the full model -------------------------------------------------------------------
    def loads(self, theta_rad: float, on_pad: OnPad, t_s: float = 0.0) -> CellLoads:
        """Cell loads (N) at data time t_s (s): ideal + hysteresis + cargo shift + drift + noise.

        Call it along the deck's angle history (it remembers the direction of travel for the friction).
        """
        places = self._placements(on_pad)
        high, low = self._axle_loads(theta_rad)
        s = self._advance_friction(theta_rad)
        hi, lo = _apply_offsets(high, low, self._offsets(s, math.cos(theta_rad)))
        base = self._assemble(theta_rad, hi, lo, places)
        noise = self._noise_rng.standard_normal(4) * self.noise_n
        drift = self.drift_rates_n_per_s * t_s
        return CellLoads(*(float(b + d + n) for b, d, n in zip(base, drift, noise, strict=True)))

    def loads_many(self, thetas_rad: Array, t_s: Array, on_pad: OnPad) -> Array:
        """loads() along a trajectory of deck angles (rad) at data times (s): (N, 4) in N."""
        th = np.asarray(thetas_rad, dtype=float)
        ts = np.asarray(t_s, dtype=float)
        if th.shape != ts.shape or th.ndim != 1:
            raise PadLoadError("thetas_rad and t_s must be 1-D arrays of the same length")
        places = self._placements(on_pad)
        if self.tilt_many_fn is not None:
            high, low = (np.array(a, dtype=float) for a in self.tilt_many_fn(self.vehicle, th))
        else:
            rows = [self._axle_loads(float(t)) for t in th]
            high = np.array([r[0] for r in rows], dtype=float).reshape(len(th), 3)
            low = np.array([r[1] for r in rows], dtype=float).reshape(len(th), 3)
        cos_t = np.cos(th)
        s = np.array([self._advance_friction(float(t)) for t in th])
        rate = np.array(self.transfer_rate_n_per_deg() if self.hysteresis_deg > 0 else (0.0, 0.0, 0.0))
        off = s[:, None] * self.hysteresis_deg * rate[None, :] + np.array(self._cargo_n)[None, :] * cos_t[:, None]
        total = high + low
        hi = np.where(high <= 0.0, 0.0, np.clip(high + off, 0.0, total))
        lo = total - hi
        out = self._assemble_many(th, hi, lo, places)
        out += self.drift_rates_n_per_s[None, :] * ts[:, None]
        out += self._noise_rng.standard_normal((len(th), 4)) * self.noise_n
        return out

    def channel_source(
        self, state: Callable[[float], tuple[float, OnPad]], channel_of_cell: tuple[int, int, int, int] = (0, 1, 2, 3)
    ) -> Callable[[float], tuple[float, float, float, float]]:
        """A load_source for sim.indicator.SimIndicator: `state(t_s) -> (theta_rad, on_pad)`;
        channel_of_cell[k] is the indicator channel wired to cell k (high_front, high_rear, low_front, low_rear)."""
        if sorted(channel_of_cell) != [0, 1, 2, 3]:
            raise PadLoadError(f"channel_of_cell {channel_of_cell!r} must be a permutation of 0, 1, 2, 3")

        def source(t_s: float) -> tuple[float, float, float, float]:
            theta, on_pad = state(t_s)
            cells = self.loads(theta, on_pad, t_s)
            ch = [0.0] * 4
            for k, c in enumerate(channel_of_cell):
                ch[c] = cells[k]
            return (ch[0], ch[1], ch[2], ch[3])

        return source


def _apply_offsets(
    high: Iterable[float], low: Iterable[float], offsets: list[float]
) -> tuple[list[float], list[float]]:
    """Move `offsets` (N) from low to high side per axle, keeping each side >= 0, the axle total, and lift-off."""
    hi: list[float] = []
    lo: list[float] = []
    for h, l, o in zip(high, low, offsets, strict=True):
        total = h + l
        nh = 0.0 if h <= 0.0 else min(total, max(0.0, h + o))  # a lifted tyre carries nothing
        hi.append(nh)
        lo.append(total - nh)
    return hi, lo
