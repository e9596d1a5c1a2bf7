"""Low-overhead stepping of the plant FMU from Python (one set + doStep + get per sample).

fmpy's ``FMU2Slave.setReal/doStep/getReal`` build ctypes arrays and check the status in Python on
every call. :class:`PlantStepper` calls the same FMI functions of the same instance through ctypes
with preallocated ctypes arguments and exposes the outputs as a numpy view: the Python overhead of a
sample drops from about 9 us to about 1.5 us (see benchmarks/RESULTS_fmu.md). The slave stays usable
through fmpy.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np

from fmu_export.variables import (
    VR_EPS,
    VR_FB,
    VR_FC,
    VR_GAMMA,
    VR_INIT_AMPLITUDE,
    VR_OMEGA,
    VR_OUTPUTS,
    VR_V0,
    VR_X0,
    VRI_INIT_MODE,
)

DEFAULT_OUTPUTS = (*VR_OUTPUTS, *VR_EPS, *VR_FB)


class FMUStepError(RuntimeError):
    """An FMI call of the plant FMU returned fmi2Error or worse (the FMU logged the reason)."""

    def __init__(self, function: str, status: int, time: float):
        super().__init__(f"{function} returned status {status} at t = {time:.9g} s (see the FMU log)")
        self.function, self.status, self.time = function, status, time


def initialize(slave, speed_rad_s: float, gamma: float, *, state: Sequence[float] | None = None,
               amplitude: float | None = None, reals: dict[int, float] | None = None,
               integers: dict[int, int] | None = None) -> None:
    """Set up and initialize an instantiated ``FMU2Slave`` of the plant FMU.

    The start is the full state ``state = (x, v)`` (init_mode 2), else the equilibrium plus
    ``amplitude`` along the critical mode (init_mode 1), else the static equilibrium (init_mode 0).
    ``reals`` / ``integers`` set further parameters by value reference (max_step, tangent_reuse, ...).
    """
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([VR_OMEGA, VR_GAMMA], [float(speed_rad_s), float(gamma)])
    for vr, value in (reals or {}).items():
        slave.setReal([vr], [float(value)])
    for vr, value in (integers or {}).items():
        slave.setInteger([vr], [int(value)])
    if state is not None:
        n = len(state) // 2
        slave.setInteger([VRI_INIT_MODE], [2])
        slave.setReal([VR_X0 + i for i in range(n)] + [VR_V0 + i for i in range(n)], [float(v) for v in state])
    elif amplitude is not None:
        slave.setInteger([VRI_INIT_MODE], [1])
        slave.setReal([VR_INIT_AMPLITUDE], [float(amplitude)])
    slave.exitInitializationMode()


class PlantStepper:
    """Preallocated set-inputs / doStep / get-outputs loop over an initialized ``FMU2Slave``.

    ``inputs`` and ``outputs`` are value references (default: Fc1, Fc2 in; the 16 journal and
    foundation displacements/velocities, both eccentricity ratios and the four film forces out).
    """

    def __init__(self, slave, inputs: Sequence[int] = VR_FC, outputs: Sequence[int] = DEFAULT_OUTPUTS):
        # The same library (dlopen returns the loaded handle), with its own function objects: no argtypes,
        # so every argument is a prebuilt ctypes object and no per-call conversion runs (about half the
        # cost of a call with argtypes). size_t arguments are c_size_t objects, never bare ints.
        lib = ctypes.CDLL(slave.dll._name)
        self._set, self._get, self._step = lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep
        for fn in (self._set, self._get, self._step):
            fn.restype = ctypes.c_int
        self._slave = slave  # keeps the instance (and its library) alive
        self._component = ctypes.c_void_p(slave.component)
        self._t = ctypes.c_double(0.0)
        self._h = ctypes.c_double(0.0)
        self._no_rollback = ctypes.c_int(1)
        self._in_vr = (ctypes.c_uint * len(inputs))(*inputs)
        self._in = (ctypes.c_double * len(inputs))()
        self._out_vr = (ctypes.c_uint * len(outputs))(*outputs)
        self._out = (ctypes.c_double * len(outputs))()
        self._n_in, self._n_out = ctypes.c_size_t(len(inputs)), ctypes.c_size_t(len(outputs))
        self._has_inputs = len(inputs) > 0
        self.inputs = np.frombuffer(self._in, dtype=np.float64)  # write inputs here (live view)
        self.outputs = np.frombuffer(self._out, dtype=np.float64)  # read outputs here (live view)

    def step(self, t: float, h: float) -> np.ndarray:
        """Set ``self.inputs``, advance from ``t`` by ``h`` s, read into ``self.outputs`` (returned)."""
        c = self._component
        if self._has_inputs and self._set(c, self._in_vr, self._n_in, self._in) > 1:
            raise FMUStepError("fmi2SetReal", 3, t)
        self._t.value = t
        self._h.value = h
        st = self._step(c, self._t, self._h, self._no_rollback)
        if st > 1:
            raise FMUStepError("fmi2DoStep", st, t)
        if self._get(c, self._out_vr, self._n_out, self._out) > 1:
            raise FMUStepError("fmi2GetReal", 3, t)
        return self.outputs

    def read(self) -> np.ndarray:
        """Read the outputs without stepping (after initialization, say) into ``self.outputs``."""
        if self._get(self._component, self._out_vr, self._n_out, self._out) > 1:
            raise FMUStepError("fmi2GetReal", 3, float("nan"))
        return self.outputs
