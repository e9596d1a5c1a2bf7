/* SocketCAN raw socket or stdio records: see can_io.h. */
#define _GNU_SOURCE
#include "can_io.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <math.h>
#include <net/if.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#ifndef CANFD_FDF
#define CANFD_FDF 0x04
#endif

int can_io_open_socketcan(struct can_io *io, const char *ifname, char *err, size_t err_size)
{
    memset(io, 0, sizeof *io);
    int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (s < 0) {
        snprintf(err, err_size, "cannot open a CAN socket: %s%s", strerror(errno),
                 errno == EAFNOSUPPORT ? " (this kernel has no CAN support; use --stdio with a bridge)" : "");
        return -1;
    }
    int on = 1;
    if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) != 0) {
        snprintf(err, err_size, "CAN FD frames not supported on %s: %s", ifname, strerror(errno));
        close(s);
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    snprintf(ifr.ifr_name, sizeof ifr.ifr_name, "%s", ifname);
    if (ioctl(s, SIOCGIFINDEX, &ifr) != 0) {
        snprintf(err, err_size, "no CAN interface %s: %s (create it: ip link add dev %s type vcan; "
                 "ip link set %s mtu 72 up)", ifname, strerror(errno), ifname, ifname);
        close(s);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) != 0) {
        snprintf(err, err_size, "cannot bind to %s: %s", ifname, strerror(errno));
        close(s);
        return -1;
    }
    io->fd_in = io->fd_out = s;
    io->is_socket = 1;
    snprintf(io->description, sizeof io->description, "socketcan:%s", ifname);
    return 0;
}

int can_io_open_stdio(struct can_io *io)
{
    memset(io, 0, sizeof *io);
    io->fd_in = STDIN_FILENO;
    io->fd_out = STDOUT_FILENO;
    int flags = fcntl(io->fd_in, F_GETFL);
    if (flags < 0 || fcntl(io->fd_in, F_SETFL, flags | O_NONBLOCK) != 0) {
        return -1;
    }
    snprintf(io->description, sizeof io->description, "stdio (struct canfd_frame records)");
    return 0;
}

int can_io_wait(struct can_io *io, double timeout_s)
{
    if (io->buffered >= sizeof(struct canfd_frame)) {
        return 1;
    }
    int ms = 0;
    if (timeout_s > 0.0) {
        double t = ceil(timeout_s * 1000.0);
        ms = t > 60000.0 ? 60000 : (int)t;
    }
    struct pollfd p = {io->fd_in, POLLIN, 0};
    int n = poll(&p, 1, ms);
    if (n < 0) {
        return errno == EINTR ? 0 : -1;
    }
    return n > 0 ? 1 : 0;
}

static void from_canfd(const struct canfd_frame *cf, int fd, struct rotor_can_frame *frame)
{
    memset(frame, 0, sizeof *frame);
    frame->extended = (cf->can_id & CAN_EFF_FLAG) != 0;
    frame->remote = (cf->can_id & CAN_RTR_FLAG) != 0;
    frame->error = (cf->can_id & CAN_ERR_FLAG) != 0;
    frame->id = cf->can_id & (frame->extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    frame->fd = fd != 0;
    frame->brs = (cf->flags & CANFD_BRS) != 0;
    frame->length = cf->len > ROTOR_MAX_PAYLOAD ? ROTOR_MAX_PAYLOAD : cf->len;
    memcpy(frame->data, cf->data, frame->length);
}

int can_io_read(struct can_io *io, struct rotor_can_frame *frame)
{
    struct canfd_frame cf;
    if (io->is_socket) {
        ssize_t n = read(io->fd_in, &cf, sizeof cf);
        if (n < 0) {
            return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
        }
        if (n != CANFD_MTU && n != CAN_MTU) {
            return 0; /* not a CAN frame */
        }
        from_canfd(&cf, n == CANFD_MTU, frame);
        return 1;
    }
    if (io->buffered < sizeof cf) {
        ssize_t n = read(io->fd_in, io->buffer + io->buffered, sizeof io->buffer - io->buffered);
        if (n == 0) {
            return -1; /* the other end closed */
        }
        if (n < 0) {
            return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
        }
        io->buffered += (size_t)n;
        if (io->buffered < sizeof cf) {
            return 0;
        }
    }
    memcpy(&cf, io->buffer, sizeof cf);
    io->buffered -= sizeof cf;
    memmove(io->buffer, io->buffer + sizeof cf, io->buffered);
    from_canfd(&cf, (cf.flags & CANFD_FDF) != 0, frame);
    return 1;
}

int can_io_write(struct can_io *io, const struct rotor_can_frame *frame)
{
    struct canfd_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = frame->id | (frame->extended ? CAN_EFF_FLAG : 0u);
    cf.len = frame->length;
    cf.flags = (uint8_t)((frame->brs ? CANFD_BRS : 0) | (frame->fd ? CANFD_FDF : 0));
    memcpy(cf.data, frame->data, frame->length);
    size_t size = (io->is_socket && !frame->fd) ? CAN_MTU : CANFD_MTU;
    const unsigned char *p = (const unsigned char *)&cf;
    size_t done = 0;
    while (done < size) {
        ssize_t n = write(io->fd_out, p + done, size - done);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            if (errno == EAGAIN || errno == ENOBUFS) { /* full transmit queue: wait for room */
                struct pollfd w = {io->fd_out, POLLOUT, 0};
                if (poll(&w, 1, 100) <= 0) {
                    return -1;
                }
                continue;
            }
            return -1;
        }
        done += (size_t)n;
    }
    return 0;
}

void can_io_close(struct can_io *io)
{
    if (io->is_socket && io->fd_in >= 0) {
        close(io->fd_in);
    }
    io->fd_in = io->fd_out = -1;
}
