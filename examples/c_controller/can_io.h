/* Frames in and out: a raw SocketCAN socket (CAN FD), or struct canfd_frame records on stdin/stdout.
 *
 * The stdio form lets the controller run where the kernel has no CAN (a bridge process puts it on
 * any python-can bus: python -m cosim.stdio_bridge). Each record is one struct canfd_frame (72 bytes,
 * <linux/can.h>): can_id with the CAN_EFF/RTR/ERR flags, len, flags (CANFD_BRS, CANFD_ESI, CANFD_FDF
 * marks a CAN FD frame), two reserved bytes, 64 data bytes.
 */
#ifndef CAN_IO_H
#define CAN_IO_H

#include <stddef.h>

#include "rotor_frames.h"

struct can_io {
    int fd_in, fd_out;
    int is_socket;
    unsigned char buffer[72 * 16];
    size_t buffered;
    char description[64];
};

/* Opens a raw CAN socket on `ifname` with CAN FD frames enabled; -1 with a reason in err. */
int can_io_open_socketcan(struct can_io *io, const char *ifname, char *err, size_t err_size);
/* Uses stdin/stdout. */
int can_io_open_stdio(struct can_io *io);
/* Waits up to timeout_s for input: 1 readable, 0 timeout or signal, -1 error. */
int can_io_wait(struct can_io *io, double timeout_s);
/* Reads one frame without blocking: 1 frame, 0 none yet, -1 closed or failed. */
int can_io_read(struct can_io *io, struct rotor_can_frame *frame);
/* Writes one frame: 0 sent, -1 failed. */
int can_io_write(struct can_io *io, const struct rotor_can_frame *frame);
void can_io_close(struct can_io *io);

#endif
