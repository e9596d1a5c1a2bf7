"""The per-sample layout, defined once: what one plant sample holds, in which order, in which units.

The FMU returns its outputs in this order in one getReal per step (:meth:`fmu_export.variables.ValueReferences
.sample_slices`), the run log's /plant channel stores them in the same order behind the time and the speed
(:func:`cosim.log.schemas.plant_type`), and replay reads them back by their /plant names. Sizes are per
bearing (``2``: y and z; ``1``: one value) or per actuator.

Layer: imports nothing (the FMU export, the log schemas and replay all read it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SampleField:
    """One group of a plant sample: its FMU group name, its /plant field name, how many values, the unit."""

    group: str
    plant_field: str
    per: str  # "bearing_yz" (2 per bearing), "bearing" (1 per bearing), "actuator" (1 per actuator)
    unit: str
    description: str

    def size(self, n_bearings: int, n_actuators: int) -> int:
        return {"bearing_yz": 2 * n_bearings, "bearing": n_bearings, "actuator": n_actuators}[self.per]


#: The plant sample's groups, in the FMU's output order and the /plant channel's.
SAMPLE_FIELDS: tuple[SampleField, ...] = (
    SampleField("journal", "journal_displacement", "bearing_yz", "m", "y1, z1, y2, z2, ... per bearing"),
    SampleField("foundation", "foundation_displacement", "bearing_yz", "m", "0 on rigid ground"),
    SampleField("journal_velocity", "journal_velocity", "bearing_yz", "m/s", ""),
    SampleField("foundation_velocity", "foundation_velocity", "bearing_yz", "m/s", ""),
    SampleField("eccentricity", "eccentricity_ratio", "bearing", "1", "e / c_r per bearing"),
    SampleField("bearing_force", "bearing_force", "bearing_yz", "N", "fy1, fz1, ... on the journals"),
    SampleField("control_force", "fmu_control_force", "actuator", "N", "control force the FMU applied"),
)


def sample_slices(n_bearings: int, n_actuators: int) -> dict[str, slice]:
    """Where each group (by FMU group name) sits in one sample."""
    out, at = {}, 0
    for f in SAMPLE_FIELDS:
        n = f.size(n_bearings, n_actuators)
        out[f.group] = slice(at, at + n)
        at += n
    return out


def sample_width(n_bearings: int, n_actuators: int) -> int:
    return sum(f.size(n_bearings, n_actuators) for f in SAMPLE_FIELDS)
