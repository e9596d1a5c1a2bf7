"""The plant FMU as seen by the master: fmpy's FMU2Slave with preallocated ctypes buffers."""

from __future__ import annotations

import contextlib
import ctypes
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmu_export import variables as V
from fmu_export.stepper import FMUStepError, PlantStepper, initialize

_PAPER = V.ValueReferences(2, 2)
_PAPER_SLICES = _PAPER.sample_slices()


class PlantError(RuntimeError):
    """The FMU refused a call (contact with the wall, bad parameter, ...); the FMU's log says why."""


@dataclass(frozen=True)
class PlantSample:
    """Views into one getReal of all outputs (SI units), laid out by the FMU's ``sample_slices()``.

    ``slices`` default: the two-bearing, two-actuator layout of the paper's rotor.
    """

    raw: np.ndarray  # (len(sample_outputs),)
    slices: dict = field(default_factory=lambda: _PAPER_SLICES)

    @property
    def journal(self) -> np.ndarray:  # y1, z1, y2, z2, ... per bearing
        return self.raw[self.slices["journal"]]

    @property
    def foundation(self) -> np.ndarray:  # y, z per bearing (0 on rigid ground)
        return self.raw[self.slices["foundation"]]

    @property
    def journal_velocity(self) -> np.ndarray:
        return self.raw[self.slices["journal_velocity"]]

    @property
    def foundation_velocity(self) -> np.ndarray:
        return self.raw[self.slices["foundation_velocity"]]

    @property
    def eccentricity(self) -> np.ndarray:  # one per bearing
        return self.raw[self.slices["eccentricity"]]

    @property
    def bearing_force(self) -> np.ndarray:
        return self.raw[self.slices["bearing_force"]]

    @property
    def control_force(self) -> np.ndarray:  # one per actuator
        return self.raw[self.slices["control_force"]]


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
        self.layout = V.ValueReferences.of_model_description(self.md)
        self.slices = self.layout.sample_slices()
        self.actuator_bearings = actuator_bearings(self.md)
        self._stepper = PlantStepper(self.fmu, inputs=self.layout.fc, outputs=self.layout.sample_outputs)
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

    @property
    def n_bearings(self) -> int:
        return self.layout.n_bearings

    @property
    def n_actuators(self) -> int:
        return self.layout.n_actuators

    def step(self, t: float, dt: float, force) -> PlantSample:
        """Apply the actuator forces (N, one per actuator) and advance by dt; returns the outputs at t + dt."""
        st = self._stepper
        for a in range(self.layout.n_actuators):
            st.inputs[a] = force[a]
        try:
            return PlantSample(st.step(t, dt).copy(), self.slices)
        except FMUStepError as exc:
            raise PlantError(self._why(exc)) from None

    def read(self) -> PlantSample:
        """The outputs now (one getReal of all of them)."""
        try:
            return PlantSample(self._stepper.read().copy(), self.slices)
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


def actuator_bearings(md) -> tuple[int, ...]:
    """The 0-based bearing under each actuator, in input order (inputs ``Fc<b>``, b the bearing number)."""
    return tuple(int(v.name[2:]) - 1 for v in md.modelVariables if v.causality == "input" and v.name.startswith("Fc"))
