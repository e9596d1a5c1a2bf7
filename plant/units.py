"""Speed units, defined once: SI (rad/s) inside the code, rpm only at the interface (CLI, JSON, sweep files).

Layer 0 (jets): imports nothing.
"""

from __future__ import annotations

import math

#: rad/s per rpm
RAD_S_PER_RPM = math.pi / 30.0
#: rpm per rad/s
RPM_PER_RAD_S = 30.0 / math.pi


def rpm_to_rad_s(rpm: float) -> float:
    return float(rpm) * RAD_S_PER_RPM


def rad_s_to_rpm(rad_s: float) -> float:
    return float(rad_s) / RAD_S_PER_RPM
