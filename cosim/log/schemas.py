"""The MCAP channels of a co-simulation run (ros2msg schemas, CDR payloads)."""

from __future__ import annotations

from cosim.log.cdr import MessageType
from fmu_export.sample_layout import SAMPLE_FIELDS


def plant_type(n_bearings: int = 2, n_actuators: int = 2) -> MessageType:
    """/plant of a rotor with ``n_bearings`` bearings and ``n_actuators`` actuators: one float64 block.

    t, the speed, then one plant sample in the layout of :mod:`fmu_export.sample_layout` (the FMU's own
    output order), then the controller's command. The master fills it by field name
    (cosim.run.loop.SampleLog), replay reads it by name; the array sizes are in the schema, and the run's
    metadata records ``n_bearings`` and ``n_actuators``. Without actuators the two force fields keep one
    entry, 0.
    """
    nb, na = int(n_bearings), int(n_actuators)
    fields = [("float64", "t"), ("float64", "speed_rad_s")]
    fields += [(f"float64[{max(f.size(nb, na), 1)}]", f.plant_field) for f in SAMPLE_FIELDS]
    fields.append((f"float64[{max(na, 1)}]", "command_force"))  # actuator command from the controller (N)
    return MessageType("rotor_cosim/msg/PlantStep", tuple(fields))


PLANT = plant_type(2, 2)  # the paper's rotor (and every log written before the general geometry)
PLANT_BLOCK = max(s.stop for s in PLANT.float_slices().values())  # floats per /plant message of PLANT

CAN_FRAME = MessageType("rotor_cosim/msg/CanFrame", (
    ("float64", "t"),
    ("uint32", "id"),
    ("bool", "is_extended_id"),
    ("bool", "is_fd"),
    ("bool", "is_rx"),  # True: received by the master (controller -> plant)
    ("uint8", "dlc"),
    ("uint8[]", "data"),
))

TIMING = MessageType("rotor_cosim/msg/Timing", (
    ("float64", "t"),
    ("float64", "fmu_step_wall_s"),  # fmpy doStep + get/set of this controller cycle
    ("float64", "bus_wall_s"),  # send measurement .. receive command (logging the last sample overlaps it)
    ("float64", "cycle_wall_s"),  # whole controller cycle: exchange + FMU step
    ("float64", "realtime_factor"),  # simulated / wall time so far
    ("float64", "jitter_s"),  # realtime mode: lateness of this cycle's start
    ("uint32", "deadline_misses"),
))

CONTROLLER = MessageType("rotor_cosim/msg/ControllerState", (
    ("float64", "t"),
    ("float64[2]", "command_force"),  # N, as decoded from the command frame
    ("bool", "saturated_1"),
    ("bool", "saturated_2"),
    ("bool", "failsafe"),
    ("uint32", "frames_rejected"),
    ("uint32", "frames_lost"),
))

EVENT = MessageType("rotor_cosim/msg/Event", (
    ("float64", "t"),
    ("string", "kind"),  # run_started, missed_command, controller_failure, open_loop, contact, plant_error,
    #                      sensor_out_of_range, interrupted, controller_exit, run_finished
    ("string", "detail"),
))

REFERENCE = MessageType("rotor_cosim/msg/ReferenceCycle", (
    ("float64", "t"),
    ("float64", "speed_rad_s"),
    ("float64", "gamma"),
    ("float64", "amplitude_rms_bearing1"),
    ("float64", "eccentricity_max_bearing1"),
    ("float64", "frequency_hz"),
    ("bool", "stable"),
    ("float64[]", "orbit_y"),  # bearing 1 relative displacement over one period (m)
    ("float64[]", "orbit_z"),
    ("float64[]", "foundation_y1"),  # foundation 1 horizontal displacement over the period (m)
))

CHANNELS = {
    "/plant": PLANT,
    "/can": CAN_FRAME,
    "/timing": TIMING,
    "/controller": CONTROLLER,
    "/events": EVENT,
    "/reference": REFERENCE,
}


def channels(n_bearings: int = 2, n_actuators: int = 2) -> dict[str, MessageType]:
    """The run log's channels for a rotor of this layout (only /plant depends on it)."""
    return {**CHANNELS, "/plant": plant_type(n_bearings, n_actuators)}
