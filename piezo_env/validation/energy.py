"""The motor's energy bookkeeping over steady cycles, and the driver channels' capacitances."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..physics.drives import PAPER_TRAPEZOID
from ..physics.element import LegFEM
from ..physics.friction import DEFAULT_FRICTION
from ..physics.kernel import motor_tables
from ..physics.params import MotorParams
from ..physics.rollout import rollout
from ..physics.simulate import DEFAULT_DT

__all__ = ["LOSS_FIELDS", "energy_balance", "capacitances"]

LOSS_FIELDS = {"electrical": "electrical_power", "damping": "damping_power",
               "friction": "friction_power"}
"""Energy flows integrated over the measured steps: name -> recorded step output [W]."""


def energy_balance(params: MotorParams, loads, *, direction="lift", friction=DEFAULT_FRICTION,
                   dt=DEFAULT_DT, warm_cycles=10, cycles=10, drive=PAPER_TRAPEZOID,
                   backend: str | None = None) -> dict:
    """Energy bookkeeping over ``cycles`` steady cycles (after ``warm_cycles``) [J], (M,).

    electrical in = mechanical out L0 * dx + damping + friction + change of stored energy;
    stored: leg modal energy 0.5 sum(q'^2 + w^2 q^2), capacitive 0.5 V^T C_clamped V per
    leg, rod kinetic 0.5 (m_rod + L0/g) v^2, contact springs n^2/(2 k_c), and the roller
    preload's potential N z (z: the rod's normal position, from any leg in contact,
    z = a - n/k_c). For LuGre the bristle energy is not separated (it is counted in the
    friction term); whole cycles keep it and the other stored terms small.
    ``residual_rel`` = (in - out - losses - stored change) / in. ``backend``: the physics
    backend's name (default: the default backend).

    The warm-up and the measured steps are two :func:`~piezo_env.physics.rollout` runs;
    the second records the power flows of every step.
    """
    model = motor_tables(params, float(dt), friction)
    loads = np.asarray(loads, float)
    m = loads.size
    d = dataclasses.replace(drive, direction=direction)
    cond = model.conditions(m, loads, direction)
    period = 1.0 / d.frequency
    n_warm = int(round(warm_cycles * period / dt))
    n_meas = int(round(cycles * period / dt))
    r = model.r
    w2 = model.disc.stiffness
    cap = model.leg.clamped_capacitance
    kc = params.contact_stiffness

    def stored(st, v, tip_axial, normal):
        q, qd = st.legs[..., :r], st.legs[..., r:]
        e_leg = 0.5 * (qd**2 + w2 * q**2).sum(axis=(1, 2))
        ve = v.reshape(m, 4, 2)
        e_cap = 0.5 * np.einsum("mli,ij,mlj->m", ve, cap, ve)
        e_rod = 0.5 * cond.mass * st.rod_v**2
        e_con = (normal**2).sum(axis=1) / (2.0 * kc)
        j = np.argmax(normal, axis=1)
        rows = np.arange(m)
        z = tip_axial[rows, j] - normal[rows, j] / kc
        return {"leg": e_leg, "capacitive": e_cap, "rod_kinetic": e_rod,
                "contact": e_con, "preload": cond.preload * z}

    # the same drive on every motor, sampled at the step boundaries t = k dt
    e = np.stack([d.electrodes(k * dt) for k in range(n_warm + n_meas + 1)])
    volts = np.broadcast_to(e[:, None, :], (e.shape[0], m, 8))
    warm = rollout(model, model.initial_state(m), volts[:n_warm + 1], cond, backend=backend)
    s0 = stored(warm.state, volts[n_warm], warm.last.tip[..., 0], warm.last.normal)
    x0 = warm.state.rod_x.copy()
    meas = rollout(model, warm.state, volts[n_warm:], cond, backend=backend, record_every=1,
                   fields=tuple(LOSS_FIELDS.values()))
    state = meas.state
    acc = {}
    for name, fld in LOSS_FIELDS.items():
        total = np.zeros(m)
        for p in meas.records[fld]:  # step by step, in time order
            total += p * dt
        acc[name] = total
    s1 = stored(state, volts[-1], meas.last.tip[..., 0], meas.last.normal)
    d_stored = {k: s1[k] - s0[k] for k in s0}
    mech = loads * (state.rod_x - x0)
    d_total = sum(d_stored.values())
    resid = acc["electrical"] - (mech + acc["damping"] + acc["friction"] + d_total)
    return {"electrical": acc["electrical"], "mechanical": mech, "damping": acc["damping"],
            "friction": acc["friction"], "stored_change": d_total, "stored_terms": d_stored,
            "residual_rel": resid / acc["electrical"],
            "speed": (state.rod_x - x0) / (n_meas * dt)}


def capacitances(params: MotorParams) -> dict:
    """Capacitance of one driver channel (two stacks, of two legs, in parallel) [F].

    clamped: FEM clamped electrode capacitance (= eps^S w h / L per stack); free: FEM
    electrode capacitance with the leg free to deform and the other stack at 0 V,
    C_clamped + P^T K^-1 P; free_stack: an isolated free stack, eps^T w h / L."""
    fem = LegFEM(params)
    c_cl = fem.clamped_capacitance
    c_free = c_cl + fem.piezo_load.T @ np.linalg.solve(fem.K, fem.piezo_load)
    return {"clamped": float(2 * c_cl[0, 0]), "free": float(2 * c_free[0, 0]),
            "free_stack": float(2 * params.stack_capacitance_free),
            "k2_effective_bimorph": float(1.0 - c_cl[0, 0] / c_free[0, 0])}
