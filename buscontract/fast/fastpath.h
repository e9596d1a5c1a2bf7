/* buscontract._fastpath: the compiled per-frame path of the rotorbus interface (see buscontract/fastpath.py).
 *
 * Three types:
 *   Frame -- an immutable CAN (FD) frame with python-can Message's attribute names (frame.c);
 *   Port  -- one bus's attachment to a channel's shared-memory ring: append, take, spin, futex wait (port.c);
 *   Link  -- one endpoint's hot frames (PlantMeasurement, ActuatorCommand): encode + E2E protect (+ append),
 *            (receive +) validate + session/counter checks + decode, on the endpoint's own Python state (link.c).
 * The ring layout and its rules are those of buscontract/ring.py; the codec is the generated one in
 * buscontract/c (held bit for bit to buscontract/codec.py by tests/test_c_codec.py).
 */
#ifndef ROTOR_FASTPATH_H
#define ROTOR_FASTPATH_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <pthread.h>
#include <stdint.h>

/* buscontract/ring.py: header, slot, SLOT_BODY "<dQIBBBx" after the slot's u64 sequence */
#define RB_HEADER_SIZE 128u
#define RB_SLOT_SIZE 96u
#define RB_WRITE_OFFSET 64u
#define RB_BODY_SIZE 24u
#define RB_SLOT_BYTES (RB_SLOT_SIZE - 8u) /* what a reader copies: body and data */
#define RB_MAX_DATA 64u
#define RB_INVALID UINT64_MAX

/* buscontract/rotorbus.py FLAG_* */
enum {
    RB_FLAG_EXTENDED = 0x01,
    RB_FLAG_REMOTE = 0x02,
    RB_FLAG_ERROR = 0x04,
    RB_FLAG_FD = 0x08,
    RB_FLAG_BRS = 0x10,
    RB_FLAG_ESI = 0x20
};

typedef struct {
    PyObject_HEAD
    double timestamp;
    PyObject *data;    /* bytes, at most RB_MAX_DATA */
    PyObject *channel; /* the receiving bus's channel, or None */
    uint32_t arbitration_id;
    uint8_t flags, dlc, is_rx;
} FrameObject;

extern PyTypeObject Frame_Type;
#define Frame_Check(o) Py_IS_TYPE((o), &Frame_Type)

/* A new frame; data is copied. NULL with an exception on failure. */
FrameObject *frame_make(double timestamp, uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, size_t n,
                        int is_rx, PyObject *channel);
double wall_clock(void);       /* time.time() */
int64_t monotonic_ns(void);    /* time.monotonic_ns() */

typedef struct PortObject PortObject;
extern PyTypeObject Port_Type;
#define Port_Check(o) Py_IS_TYPE((o), &Port_Type)

/* Publish one frame on the ring; 0, or -1 with an exception set. */
int port_append(PortObject *port, uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, size_t n);
/* The next frame for this bus: a Frame, Py_None when none came by deadline_ns (INT64_MAX: wait forever;
 * 0 or earlier: only what is there), NULL with an exception. */
PyObject *port_receive(PortObject *port, int64_t deadline_ns);

extern PyTypeObject Link_Type;

#endif
