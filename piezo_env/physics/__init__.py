"""Physics core of piezo-env: no gymnasium; batched over a leading motor axis.

Data flow: :mod:`.params` (Table 1, the calibrated set) -> :mod:`.element` (coupled-field
FEM, eqs. 2-19) -> :mod:`.reduction` (modes + static correction) -> :mod:`.kernel`
(precomputed tables of 4 legs + rod, conditions, state) -> :mod:`.backends` (the pure
step, by name: numpy, numba) -> :mod:`.rollout` (the time loop) -> :mod:`.simulate` (the
public entry point). :mod:`.driver` is the driver model every drive goes through;
:mod:`.friction` holds the contact laws; :mod:`.drives` the periodic drives.
"""

from .backends import BACKENDS, DEFAULT_BACKEND, available_backends, get_backend
from .driver import CyclePlayer, DriverLimits, RampPlayer, rate_limit, sample_drives
from .drives import (
    CHANNELS,
    ELECTRODES,
    PAPER_TRAPEZOID,
    PeriodicDrive,
    Sinusoid,
    Trapezoid,
    WaveformTable,
    channels_to_electrodes,
    electrodes_to_channels,
)
from .element import LegFEM, element_matrices
from .friction import LAWS, make_law
from .kernel import Conditions, MotorState, MotorTables, StepOutputs, motor_tables
from .params import GRAVITY, TABLE1, MotorParams, calibrated_params, resolve_params
from .reduction import ReducedLeg, discretise, reduce_leg
from .rollout import rollout
from .simulate import DEFAULT_DT, SimResult, simulate

__all__ = [
    "CHANNELS", "ELECTRODES", "PAPER_TRAPEZOID", "PeriodicDrive", "Sinusoid", "Trapezoid",
    "WaveformTable", "channels_to_electrodes", "electrodes_to_channels", "LegFEM",
    "element_matrices", "LAWS",
    "make_law", "Conditions", "MotorTables", "MotorState", "StepOutputs", "motor_tables",
    "GRAVITY", "TABLE1", "MotorParams", "calibrated_params", "resolve_params", "ReducedLeg",
    "discretise", "reduce_leg", "DEFAULT_DT", "SimResult", "simulate", "rollout", "BACKENDS",
    "DEFAULT_BACKEND", "available_backends", "get_backend", "CyclePlayer", "DriverLimits",
    "RampPlayer", "rate_limit", "sample_drives",
]
