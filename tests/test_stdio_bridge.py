"""cosim.conformance.stdio_bridge's records are struct canfd_frame of <linux/can.h>, and survive a round trip.

Oracle: the kernel's layout (can_id with CAN_EFF_FLAG 0x80000000, CAN_RTR_FLAG 0x40000000, CAN_ERR_FLAG
0x20000000; len; flags CANFD_BRS 0x01, CANFD_ESI 0x02, CANFD_FDF 0x04; 2 reserved bytes; 64 data bytes),
written out by hand for one frame.
"""

from __future__ import annotations

import can
import numpy as np

from cosim.conformance.stdio_bridge import RECORD, from_record, to_record


def test_record_layout_is_struct_canfd_frame():
    msg = can.Message(arbitration_id=0x12345, is_extended_id=True, is_fd=True, bitrate_switch=True,
                      data=bytes(range(12)))
    rec = to_record(msg)
    assert RECORD.size == 72 and len(rec) == 72
    assert rec[:8] == bytes((0x45, 0x23, 0x01, 0x80, 12, 0x05, 0, 0)) and rec[8:20] == bytes(range(12))
    assert rec[20:] == bytes(52)


def test_round_trip_keeps_id_flags_and_data():
    rng = np.random.default_rng(3)
    for _ in range(300):
        ext, fd = bool(rng.integers(0, 2)), bool(rng.integers(0, 2))
        n = int(rng.choice([0, 8, 12, 16, 64])) if fd else int(rng.integers(0, 9))
        msg = can.Message(arbitration_id=int(rng.integers(0, 2**29 if ext else 2**11)), is_extended_id=ext,
                          is_fd=fd, bitrate_switch=fd and bool(rng.integers(0, 2)),
                          error_state_indicator=fd and bool(rng.integers(0, 2)),
                          is_remote_frame=not fd and bool(rng.integers(0, 2)),
                          data=bytes(rng.integers(0, 256, n, dtype=np.uint8)), check=False)
        back = from_record(to_record(msg))
        assert back.equals(msg, timestamp_delta=None, check_channel=False), (msg, back)
