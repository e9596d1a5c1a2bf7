"""The plant FMU as seen by the master: fmpy's FMU2Slave with preallocated ctypes buffers."""

from __future__ import annotations

import contextlib
import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu_export import variables as V
from fmu_export.stepper import FMUStepError, PlantStepper, initialize

# every real output, in one getReal call: 16 motions, 2 eccentricities, 4 bearing forces, 2 control forces
OUT_VRS = (*V.VR_OUTPUTS, *V.VR_EPS, *V.VR_FB, *V.VR_FCTL)
N_OUT = len(OUT_VRS)


class PlantError(RuntimeError):
    """The FMU refused a call (contact with the wall, bad parameter, ...); the FMU's log says why."""


@dataclass(frozen=True)
class PlantSample:
    """Views into one getReal of all outputs (SI units)."""

    raw: np.ndarray  # (N_OUT,)

    @property
    def journal(self) -> np.ndarray:  # y1, z1, y2, z2
        return self.raw[0:4]

    @property
    def foundation(self) -> np.ndarray:
        return self.raw[4:8]

    @property
    def journal_velocity(self) -> np.ndarray:
        return self.raw[8:12]

    @property
    def foundation_velocity(self) -> np.ndarray:
        return self.raw[12:16]

    @property
    def eccentricity(self) -> np.ndarray:
        return self.raw[16:18]

    @property
    def bearing_force(self) -> np.ndarray:
        return self.raw[18:22]

    @property
    def control_force(self) -> np.ndarray:
        return self.raw[22:24]


class PlantFMU:
    """One instance of the plant FMU, stepped by the master."""

    def __init__(self, fmu_path: str | Path, instance_name: str = "plant"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(fmu_path)
        self.md = read_model_description(str(self.path))
        self.unzipdir = extract(str(self.path))
        self.messages: list[str] = []

        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._callbacks = self._make_callbacks()  # kept alive as long as the instance
        self.fmu.instantiate(loggingOn=True, callbacks=self._callbacks)
        self._stepper = PlantStepper(self.fmu, inputs=V.VR_FC, outputs=OUT_VRS)
        self._contact_vr = (ctypes.c_uint * 1)(V.VRB_CONTACT)
        self._contact = (ctypes.c_int * 1)()
        self.guid = self.md.guid

    def _make_callbacks(self):
        """fmi2 callbacks whose logger keeps the FMU's messages (fmpy's proxy formats the varargs)."""
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        def logger(_env, _instance, _status, category, message):
            cat = category.decode(errors="replace") if category else ""
            self.messages.append(f"[{cat}] {message.decode(errors='replace') if message else ''}")

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(cb))
        except Exception:  # noqa: BLE001 - without the proxy, messages are logged unformatted
            pass
        return cb

    @property
    def n_dof(self) -> int:
        return sum(1 for v in self.md.modelVariables if v.name.startswith("x0["))

    def initialize(self, speed_rad_s: float, x0: np.ndarray | None = None, v0: np.ndarray | None = None,
                   gamma: float = 0.0) -> PlantSample:
        """Set speed, the plant's own gamma (0: the actuator is outside) and a full initial state."""
        state = None if x0 is None else np.concatenate([x0, v0 if v0 is not None else np.zeros(len(x0))])
        try:
            initialize(self.fmu, speed_rad_s, gamma, state=state)
        except Exception as exc:  # fmpy raises FMICallException on fmi2Error
            raise PlantError(self._why(exc)) from None
        return self.read()

    def step(self, t: float, dt: float, force: tuple[float, float]) -> PlantSample:
        """Apply the actuator forces (N) and advance by dt; returns the outputs at t + dt."""
        st = self._stepper
        st.inputs[0], st.inputs[1] = force
        try:
            return PlantSample(st.step(t, dt).copy())
        except FMUStepError as exc:
            raise PlantError(self._why(exc)) from None

    def read(self) -> PlantSample:
        """The outputs now (one getReal of all of them)."""
        try:
            return PlantSample(self._stepper.read().copy())
        except FMUStepError as exc:
            raise PlantError(self._why(exc)) from None

    def contact(self) -> bool:
        f = self.fmu
        f.fmi2GetBoolean(f.component, self._contact_vr, 1, self._contact)
        return bool(self._contact[0])

    def _why(self, exc: Exception | None) -> str:
        tail = self.messages[-1] if self.messages else ""
        return f"{tail or exc or 'FMU call failed'}"

    def close(self) -> None:
        import shutil

        with contextlib.suppress(Exception):  # terminating after an error may itself report an error
            self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)
