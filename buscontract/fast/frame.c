/* Frame: an immutable CAN (FD) frame that reads like a python-can Message (the attributes the bus contract,
 * the frame log and the fault injector use), at a fraction of its construction cost. */
#include "fastpath.h"

#include <string.h>
#include <time.h>

#include "structmember.h"

double wall_clock(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

int64_t monotonic_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

FrameObject *frame_make(double timestamp, uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, size_t n,
                        int is_rx, PyObject *channel)
{
    FrameObject *f = PyObject_New(FrameObject, &Frame_Type);
    if (f == NULL) {
        return NULL;
    }
    f->data = PyBytes_FromStringAndSize((const char *)data, (Py_ssize_t)n);
    if (f->data == NULL) {
        f->channel = NULL;
        Py_DECREF(f);
        return NULL;
    }
    f->channel = Py_NewRef(channel != NULL ? channel : Py_None);
    f->timestamp = timestamp;
    f->arbitration_id = id;
    f->flags = flags;
    f->dlc = dlc;
    f->is_rx = is_rx ? 1 : 0;
    return f;
}

static void frame_dealloc(FrameObject *f)
{
    Py_XDECREF(f->data);
    Py_XDECREF(f->channel);
    PyObject_Free(f);
}

/* Frame(arbitration_id, data=b"", *, is_extended_id=False, is_remote_frame=False, is_error_frame=False,
 *       is_fd=False, bitrate_switch=False, error_state_indicator=False, dlc=None, timestamp=0.0, is_rx=False,
 *       channel=None) -- validated as RotorBus.send validates a Message. */
static PyObject *frame_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"arbitration_id", "data", "is_extended_id", "is_remote_frame", "is_error_frame",
                            "is_fd", "bitrate_switch", "error_state_indicator", "dlc", "timestamp", "is_rx",
                            "channel", NULL};
    unsigned long id;
    Py_buffer data = {0};
    int ext = 0, rtr = 0, err = 0, fd = 0, brs = 0, esi = 0, is_rx = 0;
    PyObject *dlc_obj = Py_None, *channel = Py_None;
    double ts = 0.0;
    (void)type;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "k|y*$ppppppOdpO", names, &id, &data, &ext, &rtr, &err, &fd, &brs,
                                     &esi, &dlc_obj, &ts, &is_rx, &channel)) {
        return NULL;
    }
    PyObject *result = NULL;
    size_t n = data.buf != NULL ? (size_t)data.len : 0u;
    long dlc = (long)n;
    if (dlc_obj != Py_None) {
        dlc = PyLong_AsLong(dlc_obj);
        if (dlc == -1 && PyErr_Occurred()) {
            goto done;
        }
    }
    if (n > RB_MAX_DATA || (!fd && n > 8u)) {
        PyErr_Format(PyExc_ValueError, "%s frame cannot carry %zu data bytes", fd ? "CAN FD" : "classic CAN", n);
        goto done;
    }
    if (id > (ext ? 0x1FFFFFFFul : 0x7FFul)) {
        PyErr_Format(PyExc_ValueError, "arbitration id 0x%lX out of range", id);
        goto done;
    }
    if (dlc < 0 || dlc > 255) {
        PyErr_Format(PyExc_ValueError, "dlc %ld out of range", dlc);
        goto done;
    }
    uint8_t flags = (uint8_t)((ext ? RB_FLAG_EXTENDED : 0) | (rtr ? RB_FLAG_REMOTE : 0) | (err ? RB_FLAG_ERROR : 0) |
                              (fd ? RB_FLAG_FD : 0) | (brs ? RB_FLAG_BRS : 0) | (esi ? RB_FLAG_ESI : 0));
    result = (PyObject *)frame_make(ts, (uint32_t)id, flags, (uint8_t)dlc, data.buf, n, is_rx, channel);
done:
    if (data.obj != NULL) {
        PyBuffer_Release(&data);
    }
    return result;
}

#define FLAG_GETTER(NAME, FLAG)                                                                                    \
    static PyObject *frame_get_##NAME(FrameObject *f, void *closure)                                              \
    {                                                                                                          \
        (void)closure;                                                                                         \
        return PyBool_FromLong(f->flags & (FLAG));                                                             \
    }
FLAG_GETTER(is_extended_id, RB_FLAG_EXTENDED)
FLAG_GETTER(is_remote_frame, RB_FLAG_REMOTE)
FLAG_GETTER(is_error_frame, RB_FLAG_ERROR)
FLAG_GETTER(is_fd, RB_FLAG_FD)
FLAG_GETTER(bitrate_switch, RB_FLAG_BRS)
FLAG_GETTER(error_state_indicator, RB_FLAG_ESI)

static PyObject *frame_get_is_rx(FrameObject *f, void *closure)
{
    (void)closure;
    return PyBool_FromLong(f->is_rx);
}

static PyObject *frame_get_arbitration_id(FrameObject *f, void *closure)
{
    (void)closure;
    return PyLong_FromUnsignedLong(f->arbitration_id);
}

static PyObject *frame_get_dlc(FrameObject *f, void *closure)
{
    (void)closure;
    return PyLong_FromLong(f->dlc);
}

static PyObject *frame_get_flags(FrameObject *f, void *closure)
{
    (void)closure;
    return PyLong_FromLong(f->flags);
}

static PyObject *frame_get_timestamp(FrameObject *f, void *closure)
{
    (void)closure;
    return PyFloat_FromDouble(f->timestamp);
}

static PyObject *frame_get_data(FrameObject *f, void *closure)
{
    (void)closure;
    return Py_NewRef(f->data);
}

static PyObject *frame_get_channel(FrameObject *f, void *closure)
{
    (void)closure;
    return Py_NewRef(f->channel);
}

static PyGetSetDef frame_getset[] = {
    {"arbitration_id", (getter)frame_get_arbitration_id, NULL, "11- or 29-bit identifier", NULL},
    {"data", (getter)frame_get_data, NULL, "payload (bytes)", NULL},
    {"dlc", (getter)frame_get_dlc, NULL, "data length code as python-can counts it (bytes for CAN FD)", NULL},
    {"timestamp", (getter)frame_get_timestamp, NULL, "send time, time.time() seconds (0.0 before sending)", NULL},
    {"is_extended_id", (getter)frame_get_is_extended_id, NULL, NULL, NULL},
    {"is_remote_frame", (getter)frame_get_is_remote_frame, NULL, NULL, NULL},
    {"is_error_frame", (getter)frame_get_is_error_frame, NULL, NULL, NULL},
    {"is_fd", (getter)frame_get_is_fd, NULL, NULL, NULL},
    {"bitrate_switch", (getter)frame_get_bitrate_switch, NULL, NULL, NULL},
    {"error_state_indicator", (getter)frame_get_error_state_indicator, NULL, NULL, NULL},
    {"is_rx", (getter)frame_get_is_rx, NULL, "received from another bus (False: sent, or this bus's own copy)", NULL},
    {"channel", (getter)frame_get_channel, NULL, "the receiving bus's channel (None for a frame to send)", NULL},
    {"flags", (getter)frame_get_flags, NULL, "the ring slot's flag byte (buscontract.rotorbus.FLAG_*)", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

/* frame.with_data(data): the same frame with another payload (the fault injector's corrupted copy). */
static PyObject *frame_with_data(FrameObject *f, PyObject *arg)
{
    Py_buffer data;
    if (PyObject_GetBuffer(arg, &data, PyBUF_SIMPLE) != 0) {
        return NULL;
    }
    PyObject *out = NULL;
    if ((size_t)data.len > ((f->flags & RB_FLAG_FD) ? RB_MAX_DATA : 8u)) {
        PyErr_Format(PyExc_ValueError, "this frame cannot carry %zd data bytes", data.len);
    } else {
        uint8_t dlc = (size_t)data.len == (size_t)PyBytes_GET_SIZE(f->data) ? f->dlc : (uint8_t)data.len;
        out = (PyObject *)frame_make(f->timestamp, f->arbitration_id, f->flags, dlc, data.buf, (size_t)data.len,
                                     f->is_rx, f->channel);
    }
    PyBuffer_Release(&data);
    return out;
}

/* frame.to_message(): the python-can Message RotorBus.recv returns for this frame. */
static PyObject *frame_to_message(FrameObject *f, PyObject *unused)
{
    (void)unused;
    PyObject *can = PyImport_ImportModule("can");
    if (can == NULL) {
        return NULL;
    }
    PyObject *cls = PyObject_GetAttrString(can, "Message");
    Py_DECREF(can);
    if (cls == NULL) {
        return NULL;
    }
    PyObject *kw = Py_BuildValue(
        "{s:d,s:k,s:O,s:O,s:O,s:O,s:O,s:O,s:i,s:O,s:O,s:O,s:O}", "timestamp", f->timestamp, "arbitration_id",
        (unsigned long)f->arbitration_id, "is_extended_id", (f->flags & RB_FLAG_EXTENDED) ? Py_True : Py_False,
        "is_remote_frame", (f->flags & RB_FLAG_REMOTE) ? Py_True : Py_False, "is_error_frame",
        (f->flags & RB_FLAG_ERROR) ? Py_True : Py_False, "is_fd", (f->flags & RB_FLAG_FD) ? Py_True : Py_False,
        "bitrate_switch", (f->flags & RB_FLAG_BRS) ? Py_True : Py_False, "error_state_indicator",
        (f->flags & RB_FLAG_ESI) ? Py_True : Py_False, "dlc", (int)f->dlc, "data", f->data, "channel", f->channel,
        "is_rx", f->is_rx ? Py_True : Py_False, "check", Py_False);
    if (kw == NULL) {
        Py_DECREF(cls);
        return NULL;
    }
    PyObject *empty = PyTuple_New(0);
    PyObject *msg = empty != NULL ? PyObject_Call(cls, empty, kw) : NULL;
    Py_XDECREF(empty);
    Py_DECREF(kw);
    Py_DECREF(cls);
    return msg;
}

static PyObject *frame_repr(FrameObject *f)
{
    return PyUnicode_FromFormat("Frame(arbitration_id=0x%x, flags=0x%x, dlc=%d, data=%R, is_rx=%s)",
                                (unsigned)f->arbitration_id, (unsigned)f->flags, (int)f->dlc, f->data,
                                f->is_rx ? "True" : "False");
}

static PyMethodDef frame_methods[] = {
    {"with_data", (PyCFunction)frame_with_data, METH_O, "The same frame carrying another payload."},
    {"to_message", (PyCFunction)frame_to_message, METH_NOARGS, "This frame as a python-can Message."},
    {NULL, NULL, 0, NULL},
};

PyTypeObject Frame_Type = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "buscontract._fastpath.Frame",
    .tp_basicsize = sizeof(FrameObject),
    .tp_dealloc = (destructor)frame_dealloc,
    .tp_repr = (reprfunc)frame_repr,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "An immutable CAN (FD) frame with python-can Message's attribute names.",
    .tp_methods = frame_methods,
    .tp_getset = frame_getset,
    .tp_new = frame_new,
};
