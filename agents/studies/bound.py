"""How fast can ANY drive lift the rod under the driver limits? Evidence on the speed targets.

``python -m agents.studies.bound [--json PATH] [--budget small|full]``

Two pieces of evidence, at the lifting loads L0 = 0, 2, 4, 6 N, under the env's default
driver limits (0-24 V, 100 mA per channel enforced as |dV/dt| <= current_limit /
channel_capacitance, cycle frequency <= 2500 Hz):

(a) An analytic free-tip ceiling. A leg tip's transverse position, driven by its two stack
    voltages alone, is y = g (h * (V_upper - V_lower)), with g the static transverse tip
    stroke per volt of stack difference and h the leg's normalised impulse response (unit
    area). The leg is overdamped ([C] = beta [K], zeta ~ 4.5 on the first bending mode), so
    h >= 0 and its L1 norm is 1 (computed here from the modes, not assumed); hence the
    voltage-driven tip velocity |y'| <= g |d(V_upper - V_lower)/dt| <= 2 g slew, at any
    frequency and waveform. The rod cannot outrun every tip for long (then every contact's
    friction and the weight decelerate it), so 2 g slew ceils its mean speed, up to the
    legs' elastic response to the contact forces: a tip pulled forward by the rod while it
    touches down springs back and can briefly exceed its free velocity. That makes the
    ceiling an ESTIMATE, not a strict bound; ``tip_check`` records by how much the peaks of
    the optimised drives exceed it. Under a load the slip law mu = k v_s needs a slip of
    about L0 / (k N) to carry L0 on the preload N; subtracting it gives a loaded estimate.
    A stroke estimate (it neglects the rod coasting between strokes): two independent tip
    trajectories (pairs A and B) each advance the rod by at most their peak-to-peak stroke
    2 g (V_max - V_min) per cycle, so v <= 4 g span f_max.
(b) A direct numerical optimisation of the most general open-loop periodic drive the
    channels-mode env allows: four INDEPENDENT channel waveforms (no shared shape, no
    imposed phase relations) plus the cycle frequency, played through the same clip and
    rate limiter the env and the baselines use (:func:`piezo_env.physics.driver.rate_limit`),
    evaluated on the batched physics (:func:`agents.openloop.baselines.run_batch`), optimised per
    load with scipy differential evolution then Nelder-Mead, seeded with the tuned
    trapezoid. Two search spaces: ``fourier`` (per channel an offset and ``harmonics``
    harmonics, amplitudes large enough that clipping gives near-square targets) and
    ``table`` (per channel ``table_samples`` samples, linear interpolation, sample values
    beyond the rails so that clipped steep edges fall anywhere). The final choice per load
    is the fastest, at the env's evaluation settings, of every optimum found (at any
    load), of the seeds and of the tuned trapezoid and optimised waveform themselves, so it
    can only match or beat them. A sensitivity row relaxes max_frequency to 5000 Hz: it is
    BEYOND the limits and only shows whether the frequency cap or the slew limit binds.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.openloop import baselines as bl
from agents.openloop.optimise import Method, Search, run_searches
from piezo_env.physics import DEFAULT_DT, LegFEM, MotorParams, reduce_leg
from piezo_env.physics.driver import limit_targets
from piezo_env.physics.friction import DEFAULT_FRICTION, LAWS

__all__ = ["LOADS", "DIRECTION", "TARGET_RATIO", "SENSITIVITY_MAX_FREQUENCY", "FINE_SAMPLES",
    "SLEW_FULL", "FIT_SAMPLES", "default_limits", "default_params", "tip_gain",
    "impulse_response_check", "analytic_bounds", "GeneralDrive", "general_voltages", "evaluate",
    "from_spec", "resample", "Space", "BoundBudget", "METHOD", "optimise", "describe",
    "tip_check", "SWEEP_LOADS", "tuned_baselines", "study", "format_table", "main"]

LOADS = (0.0, 2.0, 4.0, 6.0)
"""Lifting loads of the learned-drive speed targets [N]."""
DIRECTION = "lift"
TARGET_RATIO = 1.2
"""The lifting speed target: 1.2 x the tuned trapezoid."""
SENSITIVITY_MAX_FREQUENCY = 5000.0
"""max_frequency of the sensitivity row [Hz]: beyond the driver limits, informative only."""
FINE_SAMPLES = 512
"""Samples per channel of a fine table reproducing a baseline drive's channel waveforms."""
SLEW_FULL = 0.98
"""|dV/dt| above this fraction of the slew limit counts as at the limit."""
FIT_SAMPLES = 1024
"""Phases per cycle of the least-squares Fourier fits."""


# --------------------------------------------------------------------------- limits


def default_limits() -> bl.DriverLimits:
    """The env's default driver limits (from :class:`piezo_env.config.PiezoLegsConfig`)."""
    from piezo_env.config import PiezoLegsConfig

    return PiezoLegsConfig().limits


def default_params() -> MotorParams:
    """The env's default motor parameters (the calibrated set)."""
    from piezo_env.config import PiezoLegsConfig

    return PiezoLegsConfig().motor_params


# --------------------------------------------------------------------------- (a) analytic


def tip_gain(params: MotorParams) -> dict:
    """Static transverse tip stroke per volt of stack difference [m/V], three ways: the
    assembled FEM, the reduced leg the physics steps, and the closed form 3 L^2 d/(8 h L)."""
    fem = LegFEM(params)
    leg = reduce_leg(fem)
    # V_upper - V_lower = 1 V, split symmetrically
    y_fem = float(fem.tip(fem.static([0.5, -0.5]))[1])
    y_red = float(leg.static_tip([0.5, -0.5])[1])
    y_cf = float(params.free_tip_transverse(1.0, 0.0))
    return {"fem": abs(y_fem), "reduced": abs(y_red), "closed_form": abs(y_cf)}


def _impulse_l1_ratio(omega, beta, weights, n_grid: int = 40001) -> dict:
    """For h(t) = sum_j w_j g_j(t), g_j the impulse response of 1/(s^2 + beta w_j^2 s
    + w_j^2): integral |h| / |integral h| (1 when h never changes sign) and the most
    negative excursion of h (relative to its peak) on a log time grid."""
    omega = np.asarray(omega, float)
    w = np.asarray(weights, float)
    zeta = 0.5 * beta * omega
    disc = np.sqrt((zeta**2 - 1.0).astype(complex))
    p1 = omega * (-zeta + disc)
    p2 = omega * (-zeta - disc)
    slow = np.min(np.abs(p1.real))
    t = np.concatenate([[0.0], np.geomspace(1e-14, 60.0 / slow, n_grid)])
    # g_j(t) = (exp(p1 t) - exp(p2 t)) / (p1 - p2); critically damped modes are not met
    g = (np.exp(np.outer(t, p1)) - np.exp(np.outer(t, p2))) / (p1 - p2)
    h = (g.real @ w)
    dc = float(np.sum(w / omega**2))
    sgn = np.sign(dc)
    l1 = float(np.trapezoid(np.abs(h), t))
    area = float(np.trapezoid(h, t))
    return {
        "l1_over_dc": l1 / abs(dc),
        "area_over_dc": area / dc,
        "min_relative": float(np.min(sgn * h) / np.max(np.abs(h))),
        "min_damping_ratio": float(zeta.min()),
    }


def impulse_response_check(params: MotorParams) -> dict:
    """The tip's transverse response to one stack's voltage never changes sign: checked
    on the reduced leg the physics steps and on every mode of the full FEM."""
    fem = LegFEM(params)
    leg = reduce_leg(fem)
    red = _impulse_l1_ratio(leg.omega, leg.beta, leg.c_tip[1] * leg.Pm[:, 0])
    phi = fem.mode_shapes()
    om = 2 * np.pi * fem.natural_frequencies()
    full = _impulse_l1_ratio(om, params.damping_beta,
                             phi[fem.tip_transverse] * (phi.T @ fem.piezo_load[:, 0]))
    return {"reduced": red, "fem_all_modes": full}


def analytic_bounds(params: MotorParams, limits: bl.DriverLimits, loads=LOADS) -> dict:
    """The free-tip ceiling and the slip-corrected and stroke estimates at each load, in
    mm/s (estimates, not strict bounds: see the module docstring)."""
    gains = tip_gain(params)
    g = gains["reduced"]
    imp = impulse_response_check(params)
    amp = max(1.0, imp["reduced"]["l1_over_dc"], imp["fem_all_modes"]["l1_over_dc"])
    slew = limits.slew_rate(params)
    v_kin = amp * g * 2.0 * slew
    k = params.friction_slope(DIRECTION)
    n_pre = params.preload
    v_stroke = 2.0 * (2.0 * g * limits.span) * limits.max_frequency
    rows = []
    for load in loads:
        slip = load / (k * n_pre)
        rows.append({
            "load_n": float(load),
            "free_tip_ceiling_mm_s": v_kin * 1e3,
            "slip_to_carry_load_mm_s": slip * 1e3,
            "slip_corrected_estimate_mm_s": (v_kin - slip) * 1e3,
            "stroke_estimate_mm_s": (min(v_kin, v_stroke) - slip) * 1e3,
        })
    return {
        "tip_gain_m_per_v": gains,
        "impulse_response": imp,
        "amplification": amp,
        "channel_capacitance_f": params.channel_capacitance,
        "slew_rate_v_per_s": slew,
        "friction_slope_s_per_m": k,
        "preload_n": n_pre,
        "free_tip_ceiling_mm_s": v_kin * 1e3,
        "stroke_estimate_unloaded_mm_s": min(v_kin, v_stroke) * 1e3,
        "limits": dataclasses.asdict(limits),
        "rows": rows,
        "notes": (
            "free-tip ceiling: the voltage-driven tip transverse velocity is at most "
            "amplification * g * 2 * slew (amplification = L1 norm of the tip's impulse "
            "response over its DC gain, 1 for the overdamped leg); the rod's mean speed "
            "stays below it up to the legs' elastic response to the contact forces (an "
            "estimate, not a strict bound). slip-corrected estimate: minus L0/(k N), the "
            "slip that carries L0 on the preload. stroke estimate: both pairs' full "
            "transverse strokes every cycle at f_max, 4 g span f_max, minus the same slip "
            "(neglects coasting)."),
    }


# --------------------------------------------------------------------------- (b) general drive


@dataclass(frozen=True)
class GeneralDrive:
    """A periodic drive with four independent channel target waveforms.

    kind 'fourier': coef[c] = (offset, a1, b1, a2, b2, ...): target_c(phase) = offset +
    sum_n a_n cos(2 pi n phase) + b_n sin(2 pi n phase). kind 'table': coef[c] = K
    samples at phases k/K, linear interpolation, periodic. Targets are clipped to the
    voltage range and rate-limited (as the env does) by :func:`general_voltages`.
    Channels: (A upper, A lower, B upper, B lower); legs 1, 3 are pair A, legs 2, 4 B.
    """

    kind: str
    frequency: float
    coef: tuple  # 4 tuples of floats

    def array(self) -> np.ndarray:
        return np.asarray(self.coef, float)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "frequency": float(self.frequency),
                "coef": [[float(v) for v in row] for row in self.coef]}

    @classmethod
    def from_dict(cls, d: dict) -> GeneralDrive:
        return cls(d["kind"], float(d["frequency"]), tuple(tuple(r) for r in d["coef"]))

    def targets_at_phase(self, phase) -> np.ndarray:
        """Unclipped channel targets (..., 4) at cycle phases (...)."""
        ph = np.asarray(phase, float)
        v = _targets_at_phases(self.kind, self.array()[None], ph.reshape(-1, 1))
        return v[:, 0].reshape(ph.shape + (4,))


def _targets_at_phases(kind: str, c: np.ndarray, ph: np.ndarray) -> np.ndarray:
    """Unclipped channel targets (T, G, 4) of G drives of one kind with coefficients
    c (G, 4, n) at cycle phases ph (T, G)."""
    n = c.shape[2]
    if kind == "fourier":
        v = np.broadcast_to(c[None, :, :, 0], ph.shape + (4,)).copy()
        for h in range(1, (n - 1) // 2 + 1):
            cs = np.cos(2 * np.pi * h * ph)[..., None]
            sn = np.sin(2 * np.pi * h * ph)[..., None]
            v += cs * c[None, :, :, 2 * h - 1] + sn * c[None, :, :, 2 * h]
        return v
    if kind == "table":
        x = np.mod(ph, 1.0) * n
        i0 = np.floor(x).astype(int) % n
        fr = (x - np.floor(x))[..., None]
        g = np.arange(c.shape[0])[None, :, None]
        ch = np.arange(4)[None, None, :]
        return (c[g, ch, i0[..., None]] * (1.0 - fr)
                + c[g, ch, ((i0 + 1) % n)[..., None]] * fr)
    raise ValueError(f"unknown general drive kind {kind!r}")


def _targets(drives: list[GeneralDrive], t: np.ndarray) -> np.ndarray:
    """Unclipped channel targets (T, M, 4) of M drives at times t (T,), vectorised per
    group of drives with the same kind and coefficient count."""
    out = np.empty((t.size, len(drives), 4))
    groups: dict[tuple, list[int]] = {}
    for i, d in enumerate(drives):
        groups.setdefault((d.kind, len(d.coef[0])), []).append(i)
    for (kind, _n), idx in groups.items():
        f = np.array([drives[i].frequency for i in idx])
        c = np.stack([drives[i].array() for i in idx])  # (G, 4, n)
        out[:, idx] = _targets_at_phases(kind, c, np.mod(np.outer(t, f), 1.0))
    return out


def general_voltages(drives: list[GeneralDrive], limits: bl.DriverLimits,
                     params: MotorParams, n_steps: int, dt: float = DEFAULT_DT) -> np.ndarray:
    """Applied channel voltages (n_steps + 1, M, 4) [V] at t = k dt: targets clipped to the
    voltage range and rate-limited to the slew limit from 0 V, exactly as
    :func:`agents.openloop.baselines.drive_voltages` does for the baselines."""
    t = np.arange(n_steps + 1) * dt
    return limit_targets(_targets(drives, t), limits, params, dt)


def evaluate(params: MotorParams, drives: list[GeneralDrive], loads, limits: bl.DriverLimits,
             *, duration: float = 0.02, measure_from: float = 0.5, dt: float = DEFAULT_DT,
             friction: str = DEFAULT_FRICTION, record: bool = False) -> bl.BatchResult:
    """Lifting speed etc. of M general drives at loads (M,) (the baselines' measurement:
    the last whole cycles within the second half of the run)."""
    n_steps = int(round(duration / dt))
    volts = general_voltages(drives, limits, params, n_steps, dt)
    w0 = bl.periodic_window([d.frequency for d in drives], n_steps * dt, measure_from)
    return bl.run_batch(params, volts, loads, DIRECTION, w0, dt=dt, friction=friction,
                        record=record)


def from_spec(spec: bl.DriveSpec, limits: bl.DriverLimits, kind: str = "table",
              n: int = FINE_SAMPLES, gain: float = 1.0) -> GeneralDrive:
    """A baseline drive's four channel waveforms as a general drive. kind 'table' with n
    samples (gain 1, large n: the same waveforms); 'fourier' with n harmonics (a least-
    squares fit). gain > 1 scales the waveform about mid-range before the fit, so that
    clipping restores steep edges (a start point for the optimisers)."""
    drv = spec.to_drive(DIRECTION, limits)
    mid = 0.5 * (limits.voltage_min + limits.voltage_max)
    m = n if kind == "table" else FIT_SAMPLES
    ph = np.arange(m) / m
    v = mid + gain * (drv.channels(ph / spec.frequency) - mid)  # (m, 4)
    table = GeneralDrive("table", spec.frequency, tuple(map(tuple, v.T)))
    return table if kind == "table" else resample(table, "fourier", n)


def resample(drive: GeneralDrive, kind: str, n: int) -> GeneralDrive:
    """The same targets in another space: a table of n samples or a least-squares fit of
    n harmonics (on FIT_SAMPLES phases)."""
    if kind == "table":
        v = drive.targets_at_phase(np.arange(n) / n)
        return GeneralDrive("table", drive.frequency, tuple(map(tuple, v.T)))
    ph = np.arange(FIT_SAMPLES) / FIT_SAMPLES
    v = drive.targets_at_phase(ph)
    cols = [np.ones_like(ph)]
    for h in range(1, n + 1):
        cols += [np.cos(2 * np.pi * h * ph), np.sin(2 * np.pi * h * ph)]
    coef, *_ = np.linalg.lstsq(np.stack(cols, 1), v, rcond=None)  # (2n+1, 4)
    return GeneralDrive("fourier", drive.frequency, tuple(map(tuple, coef.T)))


# --------------------------------------------------------------------------- search spaces


@dataclass(frozen=True)
class Space:
    """x = (frequency, channel coefficients row by row) <-> GeneralDrive."""

    kind: str
    n: int
    """Harmonics (fourier) or samples (table) per channel."""
    limits: bl.DriverLimits
    min_frequency: float

    @property
    def per_channel(self) -> int:
        return 2 * self.n + 1 if self.kind == "fourier" else self.n

    @property
    def dim(self) -> int:
        return 1 + 4 * self.per_channel

    def bounds(self) -> list[tuple[float, float]]:
        lim = self.limits
        s = lim.span
        b = [(self.min_frequency, lim.max_frequency)]
        if self.kind == "fourier":
            ch = [(lim.voltage_min - 0.5 * s, lim.voltage_max + 0.5 * s)]
            for h in range(1, self.n + 1):
                ch += [(-2.0 * s / h, 2.0 * s / h)] * 2
        else:
            ch = [(lim.voltage_min - 0.5 * s, lim.voltage_max + 0.5 * s)] * self.n
        return b + ch * 4

    def to_drive(self, x) -> GeneralDrive:
        x = np.asarray(x, float)
        c = x[1:].reshape(4, self.per_channel)
        return GeneralDrive(self.kind, float(x[0]), tuple(map(tuple, c)))

    def to_x(self, d: GeneralDrive) -> np.ndarray:
        if d.kind != self.kind or len(d.coef[0]) != self.per_channel:
            d = resample(d, self.kind, self.n)
        x = np.concatenate([[d.frequency], d.array().ravel()])
        b = np.array(self.bounds())
        return np.clip(x, b[:, 0], b[:, 1])


# --------------------------------------------------------------------------- budget


@dataclass(frozen=True)
class BoundBudget:
    """Optimisation budget of the general-drive search."""

    opt_duration: float = 0.008
    """Simulated time per candidate during optimisation [s] (steady state after ~3 ms)."""
    opt_measure_from: float = 0.5
    harmonics: int = 3
    table_samples: int = 16
    """Samples per channel of the table space (16 = one channels-mode action per 25 us
    control period at 2500 Hz)."""
    fourier_pop: int = 40
    fourier_maxiter: int = 100
    fourier_nm_iter: int = 800
    table_pop: int = 48
    table_maxiter: int = 40
    table_nm_iter: int = 800
    sens_maxiter: int = 60
    sens_nm_iter: int = 400
    min_frequency: float = 800.0
    seed: int = 0

    @classmethod
    def named(cls, name: str) -> BoundBudget:
        if name == "small":
            return cls()
        if name == "full":
            return cls(opt_duration=0.01, harmonics=4, fourier_pop=80, fourier_maxiter=300,
                       fourier_nm_iter=3000, table_pop=96, table_maxiter=150,
                       table_nm_iter=3000, sens_maxiter=200, sens_nm_iter=1500)
        if name == "tiny":  # for tests
            return cls(opt_duration=0.004, fourier_pop=6, fourier_maxiter=1,
                       fourier_nm_iter=4, table_pop=6, table_maxiter=1, table_nm_iter=4,
                       sens_maxiter=1, sens_nm_iter=4)
        raise ValueError(f"unknown budget {name!r}")


# --------------------------------------------------------------------------- optimisation


METHOD = Method(recombination=0.9, xatol=1e-4, fatol=1e-4, adaptive=True,
                maxfev_per_iter=2, clip_nm_start=True, evaluate_starts=True)
"""The general-drive search's differential evolution + Nelder-Mead settings."""


def optimise(params: MotorParams, problems: list[dict], budget: BoundBudget, log=print,
             tag: str = "", friction: str = DEFAULT_FRICTION) -> list[dict]:
    """Maximise the lifting speed for several problems in lock-step (one batched physics
    run per round). Each problem: {'space': Space, 'load': L0, 'seeds': [GeneralDrive],
    'popsize', 'maxiter', 'nm_iter'}. Returns per problem {'drive', 'value' (mm/s at the
    optimisation settings), 'de_value', 'seed_value'}."""
    b = budget
    lims = [p["space"].limits for p in problems]
    los = [np.array([bb[0] for bb in p["space"].bounds()]) for p in problems]
    his = [np.array([bb[1] for bb in p["space"].bounds()]) for p in problems]

    def batch_fn(batch):
        drives, loads, owner = [], [], []
        for i, X in batch.items():
            for j, x in enumerate(X):
                drives.append(problems[i]["space"].to_drive(np.clip(x, los[i], his[i])))
                loads.append(problems[i]["load"])
                owner.append((i, j))
        # the problems differ only in their frequency bounds: voltage range and slew are
        # the same, so one evaluation serves them all
        res = evaluate(params, drives, np.array(loads), lims[0], duration=b.opt_duration,
                       measure_from=b.opt_measure_from, friction=friction)
        out = {i: np.zeros(len(X)) for i, X in batch.items()}
        for (i, j), v in zip(owner, res.speed * 1e3, strict=True):
            out[i][j] = -v
        return out

    if any(lm.voltage_min != lims[0].voltage_min or lm.voltage_max != lims[0].voltage_max
           or lm.current_limit != lims[0].current_limit for lm in lims):
        raise ValueError("problems optimised together must share voltage range and slew")
    searches = [Search(p["space"].bounds(), [p["space"].to_x(d) for d in p["seeds"]],
                       int(p["popsize"]), int(p["maxiter"]), int(p["nm_iter"]))
                for p in problems]
    t0 = time.time()
    found, ls = run_searches(batch_fn, searches, METHOD, b.seed)
    log(f"  {tag}: {len(problems)} problems, {ls.rounds} rounds, {ls.evaluations} "
        f"candidates, {time.time() - t0:.1f} s")
    return [{"drive": p["space"].to_drive(r["x"]), "value": r["value"],
             "de_value": r["de_value"], "seed_value": r["seed_value"], "nfev": r["nfev"]}
            for p, r in zip(problems, found, strict=True)]


# --------------------------------------------------------------------------- description


def describe(params: MotorParams, drive: GeneralDrive, limits: bl.DriverLimits,
             duration: float = 0.02, dt: float = DEFAULT_DT) -> dict:
    """Shape of the applied (clipped, rate-limited) voltages over the last cycle
    (:func:`agents.evaluation.analysis.voltage_features`), and the fraction of the cycle where a
    pair's stack difference moves at the full 2 x slew."""
    from agents.evaluation.analysis import voltage_features

    n_steps = int(round(duration / dt))
    v = general_voltages([drive], limits, params, n_steps, dt)[:, 0]  # (T+1, 4)
    per = max(2, int(round(1.0 / (drive.frequency * dt))))
    cyc = v[-per - 1:]
    slew = limits.slew_rate(params)
    out = voltage_features(cyc, drive.frequency, dt, slew, limits.voltage_min,
                           limits.voltage_max)
    dv = np.diff(cyc, axis=0) / dt
    for pair, (u, lo) in (("a", (0, 1)), ("b", (2, 3))):
        out[f"fraction_full_difference_rate_{pair}"] = float(
            (np.abs(dv[:, u] - dv[:, lo]) >= 2 * SLEW_FULL * slew).mean())
    return out


def tip_check(params: MotorParams, drives: list[GeneralDrive], loads, limits, v_kin: float,
              duration: float = 0.02, dt: float = DEFAULT_DT,
              friction: str = DEFAULT_FRICTION) -> list[dict]:
    """Recorded runs: peak tip transverse velocity and peak rod velocity over the second
    half, against the free-tip ceiling (mm/s)."""
    res = evaluate(params, drives, loads, limits, duration=duration, dt=dt, record=True,
                   friction=friction)
    half = res.t.size // 2
    vt = np.diff(res.tip[half:, :, :, 1], axis=0) / dt  # (T, M, 4)
    vr = np.diff(res.rod_x[half:], axis=0) / dt  # (T, M)
    return [{"peak_tip_velocity_mm_s": float(np.abs(vt[:, i]).max() * 1e3),
             "peak_rod_velocity_mm_s": float(vr[:, i].max() * 1e3),
             "free_tip_ceiling_mm_s": v_kin * 1e3}
            for i in range(len(drives))]


# --------------------------------------------------------------------------- the study


SWEEP_LOADS = tuple(float(x) for x in range(8))
"""Loads of the baselines' sweep [N]: piezo-eval's default 0:7:8, so that its cache serves."""


def tuned_baselines(params: MotorParams, loads=LOADS, log=print,
                    friction: str = DEFAULT_FRICTION) -> dict:
    """The baselines' lifting sweep (at SWEEP_LOADS when every load is among them, so that
    piezo-eval's cache under runs/baseline_cache serves), rows restricted to ``loads``."""
    loads = [float(x) for x in loads]
    grid = SWEEP_LOADS if all(x in SWEEP_LOADS for x in loads) else tuple(loads)
    settings = bl.SweepSettings(loads=grid, direction=DIRECTION, friction=friction)
    data = bl.baseline_sweep(params, settings, log=log)
    idx = [grid.index(x) for x in loads]
    return {**data, "baselines": {name: [rows[i] for i in idx]
                                  for name, rows in data["baselines"].items()}}


def study(budget: BoundBudget, params: MotorParams | None = None,
          limits: bl.DriverLimits | None = None, loads=LOADS, log=print,
          sensitivity: bool = True, friction: str = DEFAULT_FRICTION) -> dict:
    """Analytic bounds, the general-drive optimisation per load, the sensitivity row."""
    t_start = time.time()
    params = params or default_params()
    limits = limits or default_limits()
    loads = [float(x) for x in loads]
    analytic = analytic_bounds(params, limits, loads)
    v_kin = analytic["free_tip_ceiling_mm_s"] * 1e-3
    base = tuned_baselines(params, loads, log=log, friction=friction)
    specs = {name: [bl.DriveSpec.from_dict(r["drive"]) for r in rows]
             for name, rows in base["baselines"].items()}
    base_speed = {name: [r["speed_mm_s"] for r in rows] for name, rows in base["baselines"].items()}
    lim_hi = dataclasses.replace(limits, max_frequency=SENSITIVITY_MAX_FREQUENCY)
    b = budget
    H, K = b.harmonics, b.table_samples
    f_space = Space("fourier", H, limits, b.min_frequency)
    f_space_hi = Space("fourier", H, lim_hi, b.min_frequency)
    t_space = Space("table", K, limits, b.min_frequency)
    tuned = specs["tuned"]
    # seeds: the tuned trapezoid of every load (fits, and steep-edged fits whose clipping
    # restores the slew-limited edges), the optimised table of this load
    def seeds_for(i, kind, n):
        own = [from_spec(tuned[i], limits, kind, n, g) for g in (4.0, 2.0, 8.0)]
        others = [from_spec(tuned[j], limits, kind, n, 4.0) for j in range(len(loads)) if j != i]
        return own + [from_spec(specs["optimised"][i], limits, kind, n, 1.0)] + others

    log(f"general drive search: loads {loads}, budget {b}")
    probs = [{"space": f_space, "load": L, "seeds": seeds_for(i, "fourier", H),
              "popsize": b.fourier_pop, "maxiter": b.fourier_maxiter,
              "nm_iter": b.fourier_nm_iter} for i, L in enumerate(loads)]
    if sensitivity:
        probs += [{"space": f_space_hi, "load": L, "seeds": seeds_for(i, "fourier", H),
                   "popsize": b.fourier_pop, "maxiter": b.sens_maxiter,
                   "nm_iter": b.sens_nm_iter} for i, L in enumerate(loads)]
    four = optimise(params, probs, b, log, "fourier", friction=friction)
    f_main, f_hi = four[:len(loads)], four[len(loads):]
    # table stage: started from the Fourier optima (every load's) and the tuned seeds
    probs_t = []
    for i, L in enumerate(loads):
        sd = [resample(f_main[i]["drive"], "table", K)]
        sd += seeds_for(i, "table", K)[:3]
        sd += [resample(f_main[j]["drive"], "table", K) for j in range(len(loads)) if j != i]
        probs_t.append({"space": t_space, "load": L, "seeds": sd, "popsize": b.table_pop,
                        "maxiter": b.table_maxiter, "nm_iter": b.table_nm_iter})
    tab = optimise(params, probs_t, b, log, "table", friction=friction)
    # final choice per load at the env's evaluation settings
    exact = {name: [from_spec(s, limits) for s in specs[name]]
             for name in ("paper", "tuned", "optimised")}
    cands = ([r["drive"] for r in f_main] + [r["drive"] for r in tab]
             + exact["tuned"] + exact["optimised"]
             + [d for i in range(len(loads)) for d in seeds_for(i, "fourier", H)[:2]])
    origin = ([f"fourier opt @{L:g} N" for L in loads] + [f"table opt @{L:g} N" for L in loads]
              + [f"tuned trapezoid @{L:g} N" for L in loads]
              + [f"optimised table @{L:g} N" for L in loads]
              + [f"fourier seed g{g:g} @{L:g} N" for L in loads for g in (4.0, 2.0)])
    hi_cands = [r["drive"] for r in f_hi]
    all_c = cands + hi_cands + exact["paper"][:1]
    flat = [(i, c) for i in range(len(loads)) for c in range(len(all_c))]
    res = evaluate(params, [all_c[c] for _, c in flat],
                   np.array([loads[i] for i, _ in flat]), limits, friction=friction)
    sp = res.speed.reshape(len(loads), len(all_c)) * 1e3
    use = (res.peak_slew / limits.slew_rate(params)).reshape(len(loads), len(all_c))
    nc = len(cands)
    rows = []
    best_drives, best_hi_drives = [], []
    for i, L in enumerate(loads):
        j = int(np.argmax(sp[i, :nc]))
        jh = int(np.argmax(sp[i, :nc + len(hi_cands)]))
        best_drives.append(all_c[j])
        best_hi_drives.append(all_c[jh])
        row = {
            "load_n": L,
            "paper_mm_s": base_speed["paper"][i],
            "tuned_mm_s": base_speed["tuned"][i],
            "optimised_table_mm_s": base_speed["optimised"][i],
            "tuned_general_path_mm_s": float(sp[i, 2 * len(loads) + i]),
            "paper_general_path_mm_s": float(sp[i, -1]),
            "target_mm_s": TARGET_RATIO * base_speed["tuned"][i],
            "general_best_mm_s": float(sp[i, j]),
            "general_best_origin": origin[j],
            "general_best_ratio_to_tuned": float(sp[i, j] / base_speed["tuned"][i]),
            "general_best_current_limit_use": float(use[i, j]),
            "fourier_opt_mm_s": float(sp[i, i]),
            "table_opt_mm_s": float(sp[i, len(loads) + i]),
            "sensitivity_5000hz_mm_s": float(sp[i, jh]),
            "sensitivity_5000hz_ratio_to_tuned": float(sp[i, jh] / base_speed["tuned"][i]),
            "sensitivity_5000hz_origin": (origin + [f"fourier opt f<=5000 @{x:g} N"
                                                    for x in loads])[jh],
            **{k: v for k, v in analytic["rows"][i].items() if k != "load_n"},
        }
        rows.append(row)
    checks = tip_check(params, best_drives + best_hi_drives, np.array(loads * 2), limits, v_kin,
                       friction=friction)
    for i, row in enumerate(rows):
        row["tip_check"] = checks[i]
        row["tip_check_5000hz"] = checks[len(loads) + i]
    out = {
        "direction": DIRECTION,
        "loads": loads,
        "limits": dataclasses.asdict(limits),
        "sensitivity_limits": dataclasses.asdict(lim_hi),
        "params": params.name,
        "budget": dataclasses.asdict(b),
        "analytic": analytic,
        "rows": rows,
        "best_drives": [d.to_dict() for d in best_drives],
        "best_drives_5000hz": [d.to_dict() for d in best_hi_drives],
        "descriptions": [describe(params, d, limits) for d in best_drives],
        "descriptions_5000hz": [describe(params, d, lim_hi) for d in best_hi_drives],
        "optimiser": {
            "fourier": [{k: v for k, v in r.items() if k != "drive"} for r in f_main],
            "fourier_5000hz": [{k: v for k, v in r.items() if k != "drive"} for r in f_hi],
            "table": [{k: v for k, v in r.items() if k != "drive"} for r in tab],
        },
        "seconds": time.time() - t_start,
    }
    return out


def format_table(out: dict) -> str:
    """The report table (mm/s)."""
    lines = [
        f"lifting speed [mm/s] under the driver limits "
        f"(0-{out['limits']['voltage_max']:g} V, {out['limits']['current_limit'] * 1e3:g} mA "
        f"-> slew {out['analytic']['slew_rate_v_per_s'] / 1e3:.1f} V/ms, "
        f"f <= {out['limits']['max_frequency']:g} Hz)",
        f"{'L0 N':>5} {'paper':>6} {'tuned':>6} {'1.2x':>6} {'general':>8} {'ratio':>6} "
        f"{'f Hz':>6} {'lagA':>5} {'lagB':>5} {'pair':>5} {'ceiling':>7} {'est.slip':>8} "
        f"{'est.strk':>8} | {'5 kHz*':>6} {'ratio':>5} {'f Hz':>6}",
    ]
    for r, d, dh in zip(out["rows"], out["descriptions"], out["descriptions_5000hz"],
                        strict=True):
        lines.append(
            f"{r['load_n']:5.1f} {r['paper_mm_s']:6.2f} {r['tuned_mm_s']:6.2f} "
            f"{r['target_mm_s']:6.2f} {r['general_best_mm_s']:8.2f} "
            f"{r['general_best_ratio_to_tuned']:6.3f} {d['frequency_hz']:6.0f} "
            f"{d['stack_lag_a_deg']:5.0f} {d['stack_lag_b_deg']:5.0f} {d['pair_lag_deg']:5.0f} "
            f"{r['free_tip_ceiling_mm_s']:7.2f} {r['slip_corrected_estimate_mm_s']:8.2f} "
            f"{r['stroke_estimate_mm_s']:8.2f} | {r['sensitivity_5000hz_mm_s']:6.2f} "
            f"{r['sensitivity_5000hz_ratio_to_tuned']:5.3f} {dh['frequency_hz']:6.0f}")
    lines.append("general: best of four independent channel waveforms (Fourier and 16-sample "
                 "tables, DE + Nelder-Mead, seeded with the tuned trapezoid); lagA/lagB: "
                 "fundamental lag of the lower stack behind the upper in pair A/B, pair: B "
                 "behind A [deg]; ceiling: free-tip ceiling 2 g slew; est.slip / est.strk: "
                 "ceiling minus L0/(k N); stroke 4 g span f_max minus L0/(k N) (all three "
                 "ESTIMATES, not strict bounds); "
                 "* 5 kHz: max_frequency relaxed to 5000 Hz, BEYOND the driver limits.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--budget", default="small", choices=["small", "full", "tiny"])
    ap.add_argument("--friction", default=DEFAULT_FRICTION, choices=sorted(LAWS),
                    help="contact friction law (default: %(default)s)")
    a = ap.parse_args(argv)
    out = study(BoundBudget.named(a.budget), friction=a.friction)
    print(format_table(out))
    for L, d in zip(out["loads"], out["descriptions"], strict=True):
        slew = np.round(d["fraction_at_slew_limit"], 2)
        rails = np.round(d["fraction_at_rails"], 2)
        print(f"  {L:g} N: f {d['frequency_hz']:.0f} Hz, lags "
              f"{np.round(d['fundamental_lag_deg'], 1)}, at slew {slew}, at rails {rails}, "
              f"full dV rate A/B {d['fraction_full_difference_rate_a']:.2f}/"
              f"{d['fraction_full_difference_rate_b']:.2f}")
    print(f"done in {out['seconds']:.0f} s")
    if a.json:
        from agents.studies import write_json

        write_json(a.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
