/* Link: one endpoint's hot frames (PlantMeasurement, ActuatorCommand) in one C call each way.
 *
 * The state stays the Python endpoint's (buscontract/endpoint.py): the session and the receive counters are
 * read from the Endpoint at every frame, the E2E rolling counter of the frame this node sends and the
 * counter monitor of the frame it consumes are the Endpoint's own RollingCounter and CounterMonitor objects.
 * So the compiled and the Python checks can take turns on one endpoint (start-up frames go through Python)
 * and the tests compare both on the same frames.
 *
 * encode: the checks of Codec.encode_measurement/encode_command, the generated codec, E2E profile 5. A value
 *   the C side does not take as it is (out of its DBC range, not a float or int, a numpy scalar, ...) is left
 *   to the Python codec: the call returns the E2E counter it used, and the caller encodes (or raises) with it.
 * accept: Endpoint.accept's checks in its order -- DLC, FD flag, CRC, session (foreign), own kind (ignored),
 *   counter -- and the decode; error, remote, extended and non-hot frames return NotImplemented untouched.
 */
#include "fastpath.h"

#include <math.h>
#include <string.h>

#include "e2e_p5.h"
#include "rotor_frames.h"

#define HOT_LENGTH 20u
#define TX_FLAGS (RB_FLAG_FD | RB_FLAG_BRS)

typedef struct {
    PyObject_HEAD
    PyObject *endpoint; /* session, rx and on_foreign are read from it at every frame */
    PyObject *port;     /* Port for the fused calls, or None (frames then go through the bus object) */
    PyObject *tx;       /* RollingCounter of the hot frame this node sends */
    PyObject *monitor;  /* CounterMonitor of the hot frame it consumes */
    PyObject *meas_type, *cmd_type;
    PyObject *meas_fields[4]; /* member descriptors: sample_index, u_yf, shaft_speed, session */
    PyObject *cmd_fields[5];  /* sample_index, force, saturated, failsafe, session */
    int plant;                /* 1: the PLANT node (sends measurements), 0: CTRL (sends commands) */
} LinkObject;

static PyObject *s_session, *s_rx, *s_on_foreign, *s_received, *s_accepted, *s_ignored, *s_lost, *s_foreign,
    *s_foreign_sessions, *s_rejected, *s_value, *s_last, *r_dlc, *r_crc, *r_counter, *r_format;

static const char *const MEAS_FIELDS[4] = {"sample_index", "u_yf", "shaft_speed", "session"};
static const char *const CMD_FIELDS[5] = {"sample_index", "force", "saturated", "failsafe", "session"};

int link_module_init(void)
{
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {{&s_session, "session"},   {&s_rx, "rx"},         {&s_on_foreign, "on_foreign"},
                 {&s_received, "received"}, {&s_accepted, "accepted"}, {&s_ignored, "ignored"},
                 {&s_lost, "lost"},         {&s_foreign, "foreign"},   {&s_foreign_sessions, "foreign_sessions"},
                 {&s_rejected, "rejected"}, {&s_value, "value"},       {&s_last, "last"},
                 {&r_dlc, "dlc"},           {&r_crc, "crc"},           {&r_counter, "counter"},
                 {&r_format, "format"}};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        *names[i].slot = PyUnicode_InternFromString(names[i].text);
        if (*names[i].slot == NULL) {
            return -1;
        }
    }
    return 0;
}

/* ---------------------------------------------------------------------------------------- helpers */

static int add_attr(PyObject *obj, PyObject *name, long by)
{
    PyObject *v = PyObject_GetAttr(obj, name);
    if (v == NULL) {
        return -1;
    }
    PyObject *inc = PyLong_FromLong(by);
    PyObject *sum = inc != NULL ? PyNumber_Add(v, inc) : NULL;
    Py_XDECREF(inc);
    Py_DECREF(v);
    if (sum == NULL) {
        return -1;
    }
    int rc = PyObject_SetAttr(obj, name, sum);
    Py_DECREF(sum);
    return rc;
}

/* d[key] = d.get(key, 0) + 1 */
static int count_in(PyObject *d, PyObject *key)
{
    if (!PyDict_Check(d)) {
        PyErr_SetString(PyExc_TypeError, "receive counters: expected a dict");
        return -1;
    }
    PyObject *v = PyDict_GetItemWithError(d, key);
    if (v == NULL && PyErr_Occurred()) {
        return -1;
    }
    long n = 0;
    if (v != NULL) {
        n = PyLong_AsLong(v);
        if (n == -1 && PyErr_Occurred()) {
            return -1;
        }
    }
    PyObject *nv = PyLong_FromLong(n + 1);
    if (nv == NULL) {
        return -1;
    }
    int rc = PyDict_SetItem(d, key, nv);
    Py_DECREF(nv);
    return rc;
}

static int count_rejected(PyObject *rx, PyObject *reason)
{
    PyObject *d = PyObject_GetAttr(rx, s_rejected);
    if (d == NULL) {
        return -1;
    }
    int rc = count_in(d, reason);
    Py_DECREF(d);
    return rc;
}

/* 1 and *out for an exact int (or bool) in [lo, hi], 0 when the C side leaves it to Python, -1 on error. */
static int as_index(PyObject *o, long long lo, long long hi, long long *out)
{
    if (!PyLong_CheckExact(o) && !PyBool_Check(o)) {
        return 0;
    }
    int overflow;
    long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (v == -1 && PyErr_Occurred()) {
        return -1;
    }
    if (overflow || v < lo || v > hi) {
        return 0;
    }
    *out = v;
    return 1;
}

/* 1 and *out for an exact float, or an int a double holds exactly; 0 to leave it to Python; -1 on error. */
static int as_double(PyObject *o, double *out)
{
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return 1;
    }
    long long v;
    int r = as_index(o, -(1LL << 53), 1LL << 53, &v);
    if (r == 1) {
        *out = (double)v;
    }
    return r;
}

/* The two doubles of a 2-tuple; same return convention. */
static int as_pair(PyObject *o, double out[2])
{
    if (!PyTuple_CheckExact(o) || PyTuple_GET_SIZE(o) != 2) {
        return 0;
    }
    int r = as_double(PyTuple_GET_ITEM(o, 0), &out[0]);
    return r == 1 ? as_double(PyTuple_GET_ITEM(o, 1), &out[1]) : r;
}

/* Value in [lo, hi] (the DBC range, NaN outside) whose raw integer fits [raw_lo, raw_hi]. */
static int fits(double v, double lo, double hi, double scale, double offset, double raw_lo, double raw_hi)
{
    if (!(v >= lo && v <= hi)) {
        return 0;
    }
    double raw = rint((v - offset) / scale);
    return raw >= raw_lo && raw <= raw_hi;
}

static long next_counter(LinkObject *l)
{
    PyObject *v = PyObject_GetAttr(l->tx, s_value);
    if (v == NULL) {
        return -1;
    }
    long c = PyLong_AsLong(v);
    Py_DECREF(v);
    if (c == -1 && PyErr_Occurred()) {
        return -1;
    }
    PyObject *nv = PyLong_FromLong((c + 1) % 256);
    if (nv == NULL) {
        return -1;
    }
    int rc = PyObject_SetAttr(l->tx, s_value, nv);
    Py_DECREF(nv);
    return rc == 0 ? c : -1;
}

/* The endpoint's session when it is an int the contract carries: 1, 0 (leave it to Python), -1 error. */
static int endpoint_session(LinkObject *l, long long *out)
{
    PyObject *s = PyObject_GetAttr(l->endpoint, s_session);
    if (s == NULL) {
        return -1;
    }
    int r = as_index(s, 0, 0xFFFF, out);
    Py_DECREF(s);
    return r;
}

/* A frozen slotted dataclass instance from its member descriptors (what its __init__ would store). */
static PyObject *build(PyObject *type, PyObject *const *fields, PyObject **values, int n)
{
    PyObject *obj = NULL;
    for (int i = 0; i < n; i++) {
        if (values[i] == NULL) {
            goto done;
        }
    }
    obj = ((PyTypeObject *)type)->tp_alloc((PyTypeObject *)type, 0);
    for (int i = 0; obj != NULL && i < n; i++) {
        if (Py_TYPE(fields[i])->tp_descr_set(fields[i], obj, values[i]) != 0) {
            Py_CLEAR(obj);
        }
    }
done:
    for (int i = 0; i < n; i++) {
        Py_XDECREF(values[i]);
    }
    return obj;
}

static PyObject *pair_of(PyObject *a, PyObject *b)
{
    if (a == NULL || b == NULL) {
        Py_XDECREF(a);
        Py_XDECREF(b);
        return NULL;
    }
    PyObject *t = PyTuple_Pack(2, a, b);
    Py_DECREF(a);
    Py_DECREF(b);
    return t;
}

static PyObject *decode_measurement(LinkObject *l, const uint8_t *data)
{
    struct rotor_measurement m;
    rotor_decode_measurement(data, &m);
    PyObject *v[4] = {PyLong_FromUnsignedLong(m.sample_index),
                      pair_of(PyFloat_FromDouble(m.u_yf[0]), PyFloat_FromDouble(m.u_yf[1])),
                      PyFloat_FromDouble(m.shaft_speed), PyLong_FromLong(m.session)};
    return build(l->meas_type, l->meas_fields, v, 4);
}

static PyObject *decode_command(LinkObject *l, const uint8_t *data)
{
    struct rotor_command c;
    rotor_decode_command(data, &c);
    PyObject *v[5] = {PyLong_FromUnsignedLong(c.sample_index),
                      pair_of(PyFloat_FromDouble(c.force[0]), PyFloat_FromDouble(c.force[1])),
                      pair_of(PyBool_FromLong(c.saturated[0]), PyBool_FromLong(c.saturated[1])),
                      PyBool_FromLong(c.failsafe), PyLong_FromLong(c.session)};
    return build(l->cmd_type, l->cmd_fields, v, 5);
}

/* CounterMonitor.check on the endpoint's own monitor: frames lost, -1 for a repeat, -2 on error. */
static int monitor_check(PyObject *monitor, int counter)
{
    PyObject *last = PyObject_GetAttr(monitor, s_last);
    if (last == NULL) {
        return -2;
    }
    int result = 0;
    if (last != Py_None) {
        long prev = PyLong_AsLong(last);
        if (prev == -1 && PyErr_Occurred()) {
            Py_DECREF(last);
            return -2;
        }
        int delta = (int)((((long)counter - prev) % 256 + 256) % 256);
        if (delta == 0) {
            Py_DECREF(last);
            return -1;
        }
        result = delta - 1;
    }
    Py_DECREF(last);
    PyObject *c = PyLong_FromLong(counter);
    if (c == NULL) {
        return -2;
    }
    int rc = PyObject_SetAttr(monitor, s_last, c);
    Py_DECREF(c);
    return rc == 0 ? result : -2;
}

/* ---------------------------------------------------------------------------------------- encode */

/* Frame (encoded), PyLong (the counter used: encode with the Python codec), NotImplemented, or NULL. */
static PyObject *encode(LinkObject *l, PyObject *payload)
{
    int meas = l->plant;
    if ((PyObject *)Py_TYPE(payload) != (meas ? l->meas_type : l->cmd_type)) {
        Py_RETURN_NOTIMPLEMENTED;
    }
    long counter = next_counter(l); /* advanced first, as Endpoint.encode does before the codec checks */
    if (counter < 0) {
        return NULL;
    }
    PyObject *const *fields = meas ? l->meas_fields : l->cmd_fields;
    PyObject *v[5] = {NULL, NULL, NULL, NULL, NULL};
    int nf = meas ? 4 : 5;
    int ok = 1;
    for (int i = 0; i < nf - 1; i++) { /* the payload's own session is not used: the endpoint's is */
        v[i] = Py_TYPE(fields[i])->tp_descr_get(fields[i], payload, (PyObject *)Py_TYPE(payload));
        if (v[i] == NULL) {
            ok = -1;
            break;
        }
    }
    long long index = 0, session = 0;
    double a[2] = {0.0, 0.0}, speed = 0.0;
    int sat[2] = {0, 0}, failsafe = 0;
    struct rotor_can_frame tx;
    if (ok == 1) {
        ok = as_index(v[0], 0, 0xFFFFFFFFLL, &index);
    }
    if (ok == 1) {
        ok = as_pair(v[1], a);
    }
    if (ok == 1 && meas) {
        ok = as_double(v[2], &speed);
    }
    if (ok == 1 && !meas) {
        if (!PyTuple_CheckExact(v[2]) || PyTuple_GET_SIZE(v[2]) != 2) {
            ok = 0;
        } else if ((sat[0] = PyObject_IsTrue(PyTuple_GET_ITEM(v[2], 0))) < 0 ||
                   (sat[1] = PyObject_IsTrue(PyTuple_GET_ITEM(v[2], 1))) < 0 ||
                   (failsafe = PyObject_IsTrue(v[3])) < 0) {
            ok = -1;
        }
    }
    if (ok == 1) {
        ok = endpoint_session(l, &session);
    }
    for (int i = 0; i < 5; i++) {
        Py_XDECREF(v[i]);
    }
    if (ok < 0) {
        return NULL;
    }
    if (ok == 1 && meas) {
        ok = fits(a[0], ROTOR_PLANT_MEASUREMENT_UYF_BEARING1_MIN, ROTOR_PLANT_MEASUREMENT_UYF_BEARING1_MAX,
                  ROTOR_PLANT_MEASUREMENT_UYF_BEARING1_SCALE, ROTOR_PLANT_MEASUREMENT_UYF_BEARING1_OFFSET,
                  -134217728.0, 134217727.0) &&
             fits(a[1], ROTOR_PLANT_MEASUREMENT_UYF_BEARING2_MIN, ROTOR_PLANT_MEASUREMENT_UYF_BEARING2_MAX,
                  ROTOR_PLANT_MEASUREMENT_UYF_BEARING2_SCALE, ROTOR_PLANT_MEASUREMENT_UYF_BEARING2_OFFSET,
                  -134217728.0, 134217727.0) &&
             fits(speed, ROTOR_PLANT_MEASUREMENT_SHAFT_SPEED_MIN, ROTOR_PLANT_MEASUREMENT_SHAFT_SPEED_MAX,
                  ROTOR_PLANT_MEASUREMENT_SHAFT_SPEED_SCALE, ROTOR_PLANT_MEASUREMENT_SHAFT_SPEED_OFFSET, 0.0,
                  65535.0);
        struct rotor_measurement m = {(uint32_t)index, {a[0], a[1]}, speed, (uint16_t)session};
        if (ok && rotor_encode_measurement(&m, (uint8_t)counter, &tx) != 0) {
            ok = 0;
        }
    } else if (ok == 1) {
        ok = fits(a[0], ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR1_MIN, ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR1_MAX,
                  ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR1_SCALE, ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR1_OFFSET,
                  -134217728.0, 134217727.0) &&
             fits(a[1], ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR2_MIN, ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR2_MAX,
                  ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR2_SCALE, ROTOR_ACTUATOR_COMMAND_FORCE_ACTUATOR2_OFFSET,
                  -134217728.0, 134217727.0);
        struct rotor_command c = {(uint32_t)index, {a[0], a[1]}, {sat[0] != 0, sat[1] != 0}, failsafe != 0,
                                  (uint16_t)session};
        if (ok && rotor_encode_command(&c, (uint8_t)counter, &tx) != 0) {
            ok = 0;
        }
    }
    if (ok != 1) {
        return PyLong_FromLong(counter);
    }
    return (PyObject *)frame_make(0.0, tx.id, TX_FLAGS, tx.length, tx.data, tx.length, 0, NULL);
}

/* ---------------------------------------------------------------------------------------- accept */

static PyObject *reject(PyObject *rx, PyObject *reason)
{
    int rc = count_rejected(rx, reason);
    Py_DECREF(rx);
    if (rc != 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

/* A payload, None (rejected, foreign or ignored: counted), NotImplemented (not a hot frame), or NULL. */
static PyObject *accept(LinkObject *l, FrameObject *f)
{
    int meas = f->arbitration_id == ROTOR_PLANT_MEASUREMENT_FRAME_ID;
    int cmd = f->arbitration_id == ROTOR_ACTUATOR_COMMAND_FRAME_ID;
    if ((f->flags & (RB_FLAG_ERROR | RB_FLAG_REMOTE | RB_FLAG_EXTENDED)) || !(meas || cmd)) {
        Py_RETURN_NOTIMPLEMENTED;
    }
    long long session;
    int r = endpoint_session(l, &session);
    if (r <= 0) {
        if (r < 0) {
            return NULL;
        }
        Py_RETURN_NOTIMPLEMENTED;
    }
    PyObject *rx = PyObject_GetAttr(l->endpoint, s_rx);
    if (rx == NULL) {
        return NULL;
    }
    if (add_attr(rx, s_received, 1) != 0) {
        Py_DECREF(rx);
        return NULL;
    }
    const uint8_t *data = (const uint8_t *)PyBytes_AS_STRING(f->data);
    size_t n = (size_t)PyBytes_GET_SIZE(f->data);
    const struct rotor_frame_info *info = &rotor_frame_table[meas ? ROTOR_MEASUREMENT : ROTOR_COMMAND];
    if (n != info->length) {
        return reject(rx, r_dlc);
    }
    if (!(f->flags & RB_FLAG_FD)) {
        return reject(rx, r_format);
    }
    if (!e2e_p5_check(data, n, info->data_id)) {
        return reject(rx, r_crc);
    }
    long theirs = (long)data[16] | ((long)data[17] << 8); /* MeasSession / CmdSession: bits 128-143 */
    if (theirs != session) {
        PyObject *sessions = PyObject_GetAttr(rx, s_foreign_sessions);
        PyObject *key = PyLong_FromLong(theirs);
        int rc = (sessions != NULL && key != NULL && add_attr(rx, s_foreign, 1) == 0) ? count_in(sessions, key) : -1;
        Py_XDECREF(sessions);
        Py_XDECREF(key);
        Py_DECREF(rx);
        if (rc != 0) {
            return NULL;
        }
        PyObject *hook = PyObject_GetAttr(l->endpoint, s_on_foreign);
        if (hook == NULL) {
            return NULL;
        }
        if (hook != Py_None) {
            PyObject *payload = meas ? decode_measurement(l, data) : decode_command(l, data);
            PyObject *res = payload != NULL ? PyObject_CallOneArg(hook, payload) : NULL;
            Py_XDECREF(payload);
            if (res == NULL) {
                Py_DECREF(hook);
                return NULL;
            }
            Py_DECREF(res);
        }
        Py_DECREF(hook);
        Py_RETURN_NONE;
    }
    if (meas == l->plant) { /* a frame of this node's own kind */
        int rc = add_attr(rx, s_ignored, 1);
        Py_DECREF(rx);
        if (rc != 0) {
            return NULL;
        }
        Py_RETURN_NONE;
    }
    int lost = monitor_check(l->monitor, data[2]);
    if (lost == -2) {
        Py_DECREF(rx);
        return NULL;
    }
    if (lost == -1) {
        return reject(rx, r_counter);
    }
    PyObject *payload = meas ? decode_measurement(l, data) : decode_command(l, data);
    if (payload == NULL || (lost != 0 && add_attr(rx, s_lost, lost) != 0) || add_attr(rx, s_accepted, 1) != 0) {
        Py_XDECREF(payload);
        Py_DECREF(rx);
        return NULL;
    }
    Py_DECREF(rx);
    return payload;
}

/* ---------------------------------------------------------------------------------------- Python API */

static int load_fields(PyObject *type, const char *const *names, PyObject **out, int n)
{
    if (!PyType_Check(type)) {
        PyErr_SetString(PyExc_TypeError, "payload classes must be types");
        return -1;
    }
    for (int i = 0; i < n; i++) {
        PyObject *d = PyObject_GetAttrString(type, names[i]);
        if (d == NULL) {
            return -1;
        }
        out[i] = d;
        if (strcmp(Py_TYPE(d)->tp_name, "member_descriptor") != 0 || Py_TYPE(d)->tp_descr_set == NULL) {
            PyErr_Format(PyExc_TypeError, "%s.%s is not a slot (the payloads must be slotted dataclasses)",
                         ((PyTypeObject *)type)->tp_name, names[i]);
            return -1;
        }
    }
    return 0;
}

/* Link(endpoint, plant, tx_counter, monitor, measurement_type, command_type, port=None) */
static int link_init(LinkObject *l, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"endpoint", "plant", "tx_counter", "monitor", "measurement_type", "command_type",
                            "port", NULL};
    PyObject *endpoint, *tx, *monitor, *mt, *ct, *port = Py_None;
    int plant;
    if (l->endpoint != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Link is already initialized");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OpOOOO|O", names, &endpoint, &plant, &tx, &monitor, &mt, &ct,
                                     &port)) {
        return -1;
    }
    if (port != Py_None && !Port_Check(port)) {
        PyErr_SetString(PyExc_TypeError, "port must be a Port or None");
        return -1;
    }
    l->endpoint = Py_NewRef(endpoint);
    l->tx = Py_NewRef(tx);
    l->monitor = Py_NewRef(monitor);
    l->meas_type = Py_NewRef(mt);
    l->cmd_type = Py_NewRef(ct);
    l->port = Py_NewRef(port);
    l->plant = plant;
    if (load_fields(mt, MEAS_FIELDS, l->meas_fields, 4) != 0 || load_fields(ct, CMD_FIELDS, l->cmd_fields, 5) != 0) {
        return -1;
    }
    return 0;
}

static int link_traverse(LinkObject *l, visitproc visit, void *arg)
{
    Py_VISIT(l->endpoint);
    Py_VISIT(l->port);
    Py_VISIT(l->tx);
    Py_VISIT(l->monitor);
    Py_VISIT(l->meas_type);
    Py_VISIT(l->cmd_type);
    return 0;
}

static int link_clear(LinkObject *l)
{
    Py_CLEAR(l->endpoint);
    Py_CLEAR(l->port);
    Py_CLEAR(l->tx);
    Py_CLEAR(l->monitor);
    Py_CLEAR(l->meas_type);
    Py_CLEAR(l->cmd_type);
    for (int i = 0; i < 4; i++) {
        Py_CLEAR(l->meas_fields[i]);
    }
    for (int i = 0; i < 5; i++) {
        Py_CLEAR(l->cmd_fields[i]);
    }
    return 0;
}

static void link_dealloc(LinkObject *l)
{
    PyObject_GC_UnTrack(l);
    link_clear(l);
    Py_TYPE(l)->tp_free((PyObject *)l);
}

static int check_ready(LinkObject *l)
{
    if (l->endpoint == NULL || l->meas_fields[3] == NULL || l->cmd_fields[4] == NULL) {
        PyErr_SetString(PyExc_ValueError, "Link is not initialized");
        return -1;
    }
    return 0;
}

static PyObject *py_encode(LinkObject *l, PyObject *payload)
{
    return check_ready(l) != 0 ? NULL : encode(l, payload);
}

static PyObject *py_send(LinkObject *l, PyObject *payload)
{
    if (check_ready(l) != 0) {
        return NULL;
    }
    if (l->port == Py_None) {
        PyErr_SetString(PyExc_ValueError, "this Link has no port: encode() and send the frame through the bus");
        return NULL;
    }
    PyObject *r = encode(l, payload);
    if (r != NULL && Frame_Check(r)) {
        FrameObject *f = (FrameObject *)r;
        if (port_append((PortObject *)l->port, f->arbitration_id, f->flags, f->dlc,
                        (const uint8_t *)PyBytes_AS_STRING(f->data), (size_t)PyBytes_GET_SIZE(f->data)) != 0) {
            Py_CLEAR(r);
        }
    }
    return r;
}

static PyObject *py_accept(LinkObject *l, PyObject *frame)
{
    if (check_ready(l) != 0) {
        return NULL;
    }
    if (!Frame_Check(frame)) {
        Py_RETURN_NOTIMPLEMENTED;
    }
    return accept(l, (FrameObject *)frame);
}

/* receive(timeout=None, *, deadline=None): the next accepted hot payload, the next other frame (a Frame for
 * the Python checks), or None once the deadline passed -- Endpoint.receive's loop, in one call. */
static PyObject *py_receive(LinkObject *l, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"timeout", "deadline", NULL};
    PyObject *timeout = Py_None, *deadline = Py_None;
    if (check_ready(l) != 0 || !PyArg_ParseTupleAndKeywords(args, kwds, "|O$O", names, &timeout, &deadline)) {
        return NULL;
    }
    if (l->port == Py_None) {
        PyErr_SetString(PyExc_ValueError, "this Link has no port: receive frames through the bus");
        return NULL;
    }
    int64_t d = INT64_MAX;
    if (timeout != Py_None) {
        double t = PyFloat_AsDouble(timeout);
        if (t == -1.0 && PyErr_Occurred()) {
            return NULL;
        }
        d = !(t > 0.0) ? 0 : (t > 9e9 ? INT64_MAX : monotonic_ns() + (int64_t)(t * 1e9));
    }
    if (deadline != Py_None) {
        double a = PyFloat_AsDouble(deadline);
        if (a == -1.0 && PyErr_Occurred()) {
            return NULL;
        }
        int64_t ad = !(a > 0.0) ? 0 : (a > 9e9 ? INT64_MAX : (int64_t)(a * 1e9));
        d = ad < d ? ad : d;
    }
    for (;;) {
        PyObject *f = port_receive((PortObject *)l->port, d);
        if (f == NULL || f == Py_None) {
            return f;
        }
        PyObject *r = accept(l, (FrameObject *)f);
        if (r == Py_NotImplemented) {
            Py_DECREF(r);
            return f;
        }
        Py_DECREF(f);
        if (r != Py_None) {
            return r; /* a payload, or NULL */
        }
        Py_DECREF(r);
        if (d != INT64_MAX && monotonic_ns() >= d) {
            Py_RETURN_NONE;
        }
    }
}

static PyObject *get_fused(LinkObject *l, void *c)
{
    (void)c;
    return PyBool_FromLong(l->port != NULL && l->port != Py_None);
}

static PyMethodDef link_methods[] = {
    {"encode", (PyCFunction)py_encode, METH_O,
     "encode(payload) -> Frame | int | NotImplemented: the hot frame this node sends, encoded with the next "
     "E2E counter and the endpoint's session; an int is that counter, left for the Python codec to encode "
     "or refuse; NotImplemented for any other payload (nothing consumed)."},
    {"send", (PyCFunction)py_send, METH_O, "send(payload): encode() and, for a Frame, append it to the port."},
    {"accept", (PyCFunction)py_accept, METH_O,
     "accept(frame) -> payload | None | NotImplemented: Endpoint.accept's checks on a hot Frame."},
    {"receive", (PyCFunction)(void (*)(void))py_receive, METH_VARARGS | METH_KEYWORDS,
     "receive(timeout=None, *, deadline=None) -> payload | Frame | None: receive and accept in one call; a "
     "Frame that is not a hot frame is returned for the Python checks."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef link_getset[] = {
    {"fused", (getter)get_fused, NULL, "True when send/receive go straight to a Port", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyTypeObject Link_Type = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "buscontract._fastpath.Link",
    .tp_basicsize = sizeof(LinkObject),
    .tp_dealloc = (destructor)link_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One endpoint's hot frames in C, on the endpoint's own Python state.",
    .tp_traverse = (traverseproc)link_traverse,
    .tp_clear = (inquiry)link_clear,
    .tp_methods = link_methods,
    .tp_getset = link_getset,
    .tp_init = (initproc)link_init,
    .tp_new = PyType_GenericNew,
};
