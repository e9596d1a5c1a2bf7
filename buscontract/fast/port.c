/* Port: one bus's attachment to a channel's ring, the data path of buscontract/ring.py in C.
 *
 * The file, its layout and its rules are ring.py's (version 2), so compiled and pure-Python buses share a
 * channel: writers append under the header's robust process-shared mutex (no system call when uncontended;
 * if a writer dies mid-frame the next one gets EOWNERDEAD, marks the mutex consistent and overwrites the
 * half-written slot, whose sequence still reads "invalid"), readers copy a slot and then check its
 * sequence, and sleep on a futex on the low 32 bits of the write counter. A Port counts itself in the
 * header's sleepers word around each futex wait, so a writer skips the wake-up system call when nobody
 * sleeps (unless a reader that does not count itself has flagged the ring). Memory ordering relies on
 * x86-64 TSO, as ring.py does: plain stores become visible in program order and loads are not reordered
 * with loads, so the slot code only needs compiler barriers; the sleepers handshake (reader: count, then
 * re-check the counter; writer: publish, then read the count) needs a full fence on both sides
 * (ring.supported() refuses other machines before a Port is made).
 *
 * Threads: appends are serialized by one mutex, receives by another (one read position per bus). The GIL
 * is released while a receive spins or sleeps and while an append waits for another process's lock.
 * close() wakes a sleeping receive and waits for both mutexes before it drops the mapping.
 */
#include "fastpath.h"

#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <sched.h>
#include <string.h>
#include <sys/syscall.h>
#include <unistd.h>

#if !defined(__x86_64__) || !defined(__linux__)
#error "the rotorbus ring needs Linux on x86-64 (futex and TSO ordering)"
#endif

#define BARRIER() __asm__ __volatile__("" ::: "memory")
#define RB_MUTEX_OFFSET 16u
#define RB_SLEEPERS_OFFSET 56u
#define RB_FLAGS_OFFSET 60u
#define RB_FLAG_UNCOUNTED_READERS 0x1u
#define MAX_SLEEP_NS 1000000000LL  /* a sleeping reader re-checks at least this often (rotorbus._MAX_SLEEP_S) */
#define SPIN_WINDOW_NS 10000000LL  /* the spin duty cycle is kept over windows of 10 ms */
#define CAN_ERR_CRTL 0x00000004u   /* linux/can/error.h: controller problem */
#define CAN_ERR_CRTL_RX_OVERFLOW 0x01u

struct PortObject {
    PyObject_HEAD
    Py_buffer view; /* the ring's mmap, held while the port is open */
    uint8_t *base;
    uint64_t slots;
    uint64_t bus_id;
    uint64_t position; /* next sequence this bus reads */
    uint64_t lost;     /* frames jumped over after falling a ring behind */
    PyObject *channel; /* given to received frames */
    PyObject *error;   /* exception class of bus failures */
    PyObject *on_lost; /* callable(count) or None */
    PyObject *held;    /* the frame that followed a loss, delivered after its error frame */
    pthread_mutex_t tx, rx;
    int receive_own;
    int closed; /* read with __atomic_load_n outside the GIL */
    int spin_yield;
    double spin_duty;         /* fraction of each window spins may use (1: unlimited) */
    int64_t busy_poll_ns;     /* spin this long before sleeping */
    int64_t window_start_ns;  /* duty-cycle window */
    int64_t window_spin_ns;
    unsigned long long wakes, wakes_skipped, sleeps, spins, spin_hits, spin_ns, owner_deaths; /* for benchmarks */
};

static inline uint64_t *head_word(PortObject *p)
{
    return (uint64_t *)(p->base + RB_WRITE_OFFSET);
}

static inline uint64_t load_head(PortObject *p)
{
    return __atomic_load_n(head_word(p), __ATOMIC_ACQUIRE);
}

static inline int is_closed(PortObject *p)
{
    return __atomic_load_n(&p->closed, __ATOMIC_ACQUIRE);
}

static void raise_closed(PortObject *p, const char *what)
{
    PyErr_Format(p->error, "%s: ring is closed", what);
}

/* Lock a mutex, releasing the GIL only if it is contended (another thread of this process holds it). */
static void lock_mutex(pthread_mutex_t *m)
{
    if (pthread_mutex_trylock(m) == 0) {
        return;
    }
    Py_BEGIN_ALLOW_THREADS
    pthread_mutex_lock(m);
    Py_END_ALLOW_THREADS
}

static long futex(uint32_t *addr, int op, uint32_t val, const struct timespec *ts, uint32_t bitset)
{
    return syscall(SYS_futex, addr, op, val, ts, NULL, bitset);
}

static inline uint32_t *header_u32(PortObject *p, size_t off)
{
    return (uint32_t *)(p->base + off);
}

static void wake_all(PortObject *p)
{
    futex((uint32_t *)head_word(p), FUTEX_WAKE, INT_MAX, NULL, 0);
    p->wakes++;
}

/* After publishing: wake the readers unless none can be asleep (the full fence pairs with the reader's
 * count-then-check in sleep_until: either it sees the new counter or we see it counted). */
static void wake_if_asleep(PortObject *p)
{
    __atomic_thread_fence(__ATOMIC_SEQ_CST);
    if (__atomic_load_n(header_u32(p, RB_SLEEPERS_OFFSET), __ATOMIC_RELAXED) != 0 ||
        (__atomic_load_n(header_u32(p, RB_FLAGS_OFFSET), __ATOMIC_RELAXED) & RB_FLAG_UNCOUNTED_READERS)) {
        wake_all(p);
    } else {
        p->wakes_skipped++;
    }
}

/* The writers' lock (ring.py Ring._lock_writers): 0, or -1 with an exception set. */
static int writers_lock(PortObject *p)
{
    pthread_mutex_t *m = (pthread_mutex_t *)(p->base + RB_MUTEX_OFFSET);
    int rc = pthread_mutex_trylock(m);
    if (rc == EBUSY) {
        Py_BEGIN_ALLOW_THREADS
        rc = pthread_mutex_lock(m); /* another writer is appending: wait without the GIL */
        Py_END_ALLOW_THREADS
    }
    if (rc == EOWNERDEAD) { /* its holder died, mid-frame or not: the slot rules make that safe */
        p->owner_deaths++;
        rc = pthread_mutex_consistent(m);
    }
    if (rc != 0) {
        PyErr_Format(p->error, "rotorbus send failed: writers' lock: %s", strerror(rc));
        return -1;
    }
    return 0;
}

int port_append(PortObject *p, uint32_t id, uint8_t flags, uint8_t dlc, const uint8_t *data, size_t n)
{
    if (n > RB_MAX_DATA) {
        PyErr_Format(p->error, "a ring slot cannot carry %zu data bytes", n);
        return -1;
    }
    lock_mutex(&p->tx);
    if (is_closed(p)) {
        pthread_mutex_unlock(&p->tx);
        raise_closed(p, "rotorbus send failed");
        return -1;
    }
    if (writers_lock(p) != 0) {
        pthread_mutex_unlock(&p->tx);
        return -1;
    }
    uint64_t seq = __atomic_load_n(head_word(p), __ATOMIC_RELAXED);
    uint8_t *slot = p->base + RB_HEADER_SIZE + (seq % p->slots) * RB_SLOT_SIZE;
    __atomic_store_n((uint64_t *)slot, RB_INVALID, __ATOMIC_RELAXED);
    BARRIER(); /* the invalid mark is visible before any byte of the new body (TSO) */
    double ts = wall_clock();
    memcpy(slot + 8, &ts, 8);
    memcpy(slot + 16, &p->bus_id, 8);
    memcpy(slot + 24, &id, 4);
    slot[28] = flags;
    slot[29] = dlc;
    slot[30] = (uint8_t)n;
    slot[31] = 0;
    memcpy(slot + 8 + RB_BODY_SIZE, data, n);
    __atomic_store_n((uint64_t *)slot, seq, __ATOMIC_RELEASE);
    __atomic_store_n(head_word(p), seq + 1, __ATOMIC_RELEASE);
    int rc = pthread_mutex_unlock((pthread_mutex_t *)(p->base + RB_MUTEX_OFFSET));
    pthread_mutex_unlock(&p->tx);
    wake_if_asleep(p);
    if (rc != 0) {
        PyErr_Format(p->error, "rotorbus send: writers' unlock: %s", strerror(rc));
        return -1;
    }
    return 0;
}

/* Jump to a quarter ring behind the writer, counting what was jumped over as lost (ring.py Ring._skip). */
static void skip(PortObject *p, uint64_t head)
{
    uint64_t fresh = head - (p->slots - p->slots / 4);
    p->lost += fresh - p->position;
    p->position = fresh;
}

/* Copy the next slot's body and data into out; 1 when there was one, 0 when none (ring.py Ring._take). */
static int take_slot(PortObject *p, uint8_t out[RB_SLOT_BYTES])
{
    for (;;) {
        uint64_t head = load_head(p);
        uint64_t pos = p->position;
        if (pos == head) {
            return 0;
        }
        if (head - pos > p->slots) {
            skip(p, head);
            continue;
        }
        const uint8_t *slot = p->base + RB_HEADER_SIZE + (pos % p->slots) * RB_SLOT_SIZE;
        memcpy(out, slot + 8, RB_SLOT_BYTES);
        BARRIER(); /* the sequence is read after the copy (loads are not reordered with loads: TSO) */
        if (__atomic_load_n((const uint64_t *)slot, __ATOMIC_ACQUIRE) != pos) {
            skip(p, load_head(p)); /* overwritten while we looked: we were a ring behind */
            continue;
        }
        p->position = pos + 1;
        return 1;
    }
}

/* The frame in a copied slot; Py_None for this bus's own frame when it does not receive those. */
static PyObject *slot_frame(PortObject *p, const uint8_t *raw)
{
    double ts;
    uint64_t src;
    uint32_t id;
    memcpy(&ts, raw, 8);
    memcpy(&src, raw + 8, 8);
    memcpy(&id, raw + 16, 4);
    int own = src == p->bus_id;
    if (own && !p->receive_own) {
        Py_RETURN_NONE;
    }
    size_t n = raw[22] <= RB_MAX_DATA ? raw[22] : RB_MAX_DATA;
    return (PyObject *)frame_make(ts, id, raw[20], raw[21], raw + RB_BODY_SIZE, n, !own, p->channel);
}

/* The RX-overflow error frame SocketCAN would report (rotorbus.RotorBus._overflow). */
static PyObject *overflow_frame(PortObject *p, uint64_t count)
{
    if (p->on_lost != Py_None) {
        PyObject *r = PyObject_CallFunction(p->on_lost, "K", (unsigned long long)count);
        if (r == NULL) {
            return NULL;
        }
        Py_DECREF(r);
    }
    static const uint8_t data[8] = {0, CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0};
    return (PyObject *)frame_make(wall_clock(), CAN_ERR_CRTL, RB_FLAG_ERROR, 8, data, 8, 1, p->channel);
}

/* The next frame or Py_None, with the held-frame and overflow logic of RotorBus._take (rx mutex held). */
static PyObject *take_frame(PortObject *p)
{
    if (p->held != NULL) {
        PyObject *f = p->held;
        p->held = NULL;
        return f;
    }
    uint8_t raw[RB_SLOT_BYTES];
    for (;;) {
        uint64_t lost_before = p->lost;
        if (!take_slot(p, raw)) {
            Py_RETURN_NONE;
        }
        PyObject *f = slot_frame(p, raw);
        if (f == NULL) {
            return NULL;
        }
        if (p->lost != lost_before) {
            if (f != Py_None) {
                p->held = f;
            } else {
                Py_DECREF(f);
            }
            return overflow_frame(p, p->lost - lost_before);
        }
        if (f != Py_None) {
            return f;
        }
        Py_DECREF(f);
    }
}

/* How long the next spin may last under the duty cycle (ns). */
static int64_t spin_allowance(PortObject *p, int64_t now)
{
    if (p->spin_duty >= 1.0) {
        return INT64_MAX;
    }
    if (now - p->window_start_ns >= SPIN_WINDOW_NS) {
        p->window_start_ns = now;
        p->window_spin_ns = 0;
    }
    int64_t left = (int64_t)(p->spin_duty * (double)SPIN_WINDOW_NS) - p->window_spin_ns;
    return left > 0 ? left : 0;
}

/* Watch the write counter without the GIL until it moves, the port closes or end_ns; 1 when it moved. */
static int spin(PortObject *p, int64_t end_ns)
{
    int moved = 0;
    int64_t start = monotonic_ns();
    Py_BEGIN_ALLOW_THREADS
    for (;;) {
        if (load_head(p) != p->position) {
            moved = 1;
            break;
        }
        if (is_closed(p) || monotonic_ns() >= end_ns) {
            break;
        }
        if (p->spin_yield) {
            sched_yield(); /* a runnable peer on this CPU goes first */
        } else {
            __builtin_ia32_pause();
        }
    }
    Py_END_ALLOW_THREADS
    int64_t spent = monotonic_ns() - start;
    p->spins++;
    p->spin_hits += (unsigned long long)moved;
    p->spin_ns += (unsigned long long)spent;
    p->window_spin_ns += spent;
    return moved;
}

/* Sleep on the futex until the write counter leaves `seen`, a wake-up, a signal or end_ns (absolute,
 * CLOCK_MONOTONIC). -1 with an exception when a signal handler raised. */
static int sleep_until(PortObject *p, uint64_t seen, int64_t end_ns)
{
    struct timespec ts = {.tv_sec = (time_t)(end_ns / 1000000000LL), .tv_nsec = (long)(end_ns % 1000000000LL)};
    long rc;
    int err;
    uint32_t *sleepers = header_u32(p, RB_SLEEPERS_OFFSET);
    p->sleeps++;
    Py_BEGIN_ALLOW_THREADS
    __atomic_fetch_add(sleepers, 1u, __ATOMIC_SEQ_CST); /* counted, then the counter re-checked */
    if (load_head(p) == seen) {
        rc = futex((uint32_t *)head_word(p), FUTEX_WAIT_BITSET, (uint32_t)seen, &ts, FUTEX_BITSET_MATCH_ANY);
        err = errno;
    } else {
        rc = 0;
        err = 0;
    }
    __atomic_fetch_sub(sleepers, 1u, __ATOMIC_SEQ_CST);
    Py_END_ALLOW_THREADS
    if (rc != 0 && err == EINTR && PyErr_CheckSignals() != 0) {
        return -1;
    }
    return 0;
}

static PyObject *receive_locked(PortObject *p, int64_t deadline_ns)
{
    if (is_closed(p)) {
        raise_closed(p, "rotorbus receive failed");
        return NULL;
    }
    PyObject *f = take_frame(p);
    if (f != Py_None) {
        return f;
    }
    int64_t now = monotonic_ns();
    if (now >= deadline_ns) {
        return f;
    }
    if (p->busy_poll_ns > 0) {
        int64_t budget = p->busy_poll_ns;
        int64_t allowed = spin_allowance(p, now);
        if (allowed < budget) {
            budget = allowed;
        }
        int64_t end = deadline_ns - now < budget ? deadline_ns : now + budget;
        while (budget > 0 && spin(p, end)) {
            Py_DECREF(f);
            f = take_frame(p);
            if (f != Py_None) {
                return f;
            }
            if (monotonic_ns() >= end) {
                break; /* only own frames came: the spin's time is up */
            }
        }
    }
    for (;;) {
        if (is_closed(p)) {
            Py_DECREF(f);
            PyErr_Format(p->error, "rotorbus bus was shut down while receiving");
            return NULL;
        }
        now = monotonic_ns();
        if (now >= deadline_ns) {
            return f;
        }
        uint64_t seen = load_head(p);
        if (seen == p->position) {
            int64_t end = deadline_ns - now > MAX_SLEEP_NS ? now + MAX_SLEEP_NS : deadline_ns;
            if (sleep_until(p, seen, end) != 0) {
                Py_DECREF(f);
                return NULL;
            }
        }
        if (is_closed(p)) {
            continue;
        }
        Py_DECREF(f);
        f = take_frame(p);
        if (f != Py_None) {
            return f;
        }
    }
}

PyObject *port_receive(PortObject *p, int64_t deadline_ns)
{
    lock_mutex(&p->rx);
    PyObject *f = receive_locked(p, deadline_ns);
    pthread_mutex_unlock(&p->rx);
    return f;
}

/* ---------------------------------------------------------------------------------------- Python API */

/* Port(mm, slots, bus_id, position, receive_own=False, channel=None, error=OSError, on_lost=None,
 *      busy_poll_us=0.0, spin_duty=1.0, spin_yield=True) */
static int port_init(PortObject *p, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"mm", "slots", "bus_id", "position", "receive_own", "channel", "error",
                            "on_lost", "busy_poll_us", "spin_duty", "spin_yield", NULL};
    PyObject *mm, *channel = Py_None, *error = PyExc_OSError, *on_lost = Py_None;
    int receive_own = 0, spin_yield = 1;
    unsigned long long slots, bus_id, position;
    double busy_poll_us = 0.0, spin_duty = 1.0;
    if (p->base != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Port is already initialized");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OKKK|pOOOddp", names, &mm, &slots, &bus_id, &position,
                                     &receive_own, &channel, &error, &on_lost, &busy_poll_us, &spin_duty,
                                     &spin_yield)) {
        return -1;
    }
    if (slots < 1 || slots > (1ull << 40)) {
        PyErr_SetString(PyExc_ValueError, "slots out of range");
        return -1;
    }
    if (PyObject_GetBuffer(mm, &p->view, PyBUF_WRITABLE) != 0) {
        return -1;
    }
    if ((unsigned long long)p->view.len < RB_HEADER_SIZE + slots * RB_SLOT_SIZE) {
        PyBuffer_Release(&p->view);
        PyErr_SetString(PyExc_ValueError, "the mapping is smaller than the ring");
        return -1;
    }
    p->base = p->view.buf;
    p->slots = slots;
    p->bus_id = bus_id;
    p->position = position;
    p->receive_own = receive_own;
    p->spin_yield = spin_yield;
    p->channel = Py_NewRef(channel);
    p->error = Py_NewRef(error);
    p->on_lost = Py_NewRef(on_lost);
    p->busy_poll_ns = (int64_t)(busy_poll_us * 1e3);
    p->spin_duty = spin_duty;
    p->window_start_ns = monotonic_ns();
    pthread_mutex_init(&p->tx, NULL);
    pthread_mutex_init(&p->rx, NULL);
    return 0;
}

static void release_mapping(PortObject *p)
{
    if (p->base != NULL) {
        p->base = NULL;
        PyBuffer_Release(&p->view);
    }
}

static int port_traverse(PortObject *p, visitproc visit, void *arg)
{
    Py_VISIT(p->channel);
    Py_VISIT(p->error);
    Py_VISIT(p->on_lost);
    Py_VISIT(p->held);
    return 0;
}

static int port_clear(PortObject *p)
{
    Py_CLEAR(p->channel);
    Py_CLEAR(p->error);
    Py_CLEAR(p->on_lost);
    Py_CLEAR(p->held);
    return 0;
}

static void port_dealloc(PortObject *p)
{
    PyObject_GC_UnTrack(p);
    if (p->base != NULL) {
        __atomic_store_n(&p->closed, 1, __ATOMIC_RELEASE);
        release_mapping(p);
        pthread_mutex_destroy(&p->tx);
        pthread_mutex_destroy(&p->rx);
    }
    port_clear(p);
    Py_TYPE(p)->tp_free((PyObject *)p);
}

static int check_open(PortObject *p)
{
    if (p->base == NULL) {
        if (is_closed(p)) {
            raise_closed(p, "rotorbus");
        } else {
            PyErr_SetString(PyExc_ValueError, "Port is not initialized");
        }
        return -1;
    }
    return 0;
}

/* Absolute CLOCK_MONOTONIC deadline [ns] from timeout (relative s, None: forever) or deadline (absolute
 * time.monotonic() s, None: no limit); the earlier of the two. */
static int parse_deadline(PyObject *timeout, PyObject *deadline, int64_t *out)
{
    int64_t d = INT64_MAX;
    if (timeout != NULL && timeout != Py_None) {
        double t = PyFloat_AsDouble(timeout);
        if (t == -1.0 && PyErr_Occurred()) {
            return -1;
        }
        if (t != t) {
            PyErr_SetString(PyExc_ValueError, "timeout is NaN");
            return -1;
        }
        d = t <= 0.0 ? 0 : (t > 9e9 ? INT64_MAX : monotonic_ns() + (int64_t)(t * 1e9));
    }
    if (deadline != NULL && deadline != Py_None) {
        double a = PyFloat_AsDouble(deadline);
        if (a == -1.0 && PyErr_Occurred()) {
            return -1;
        }
        if (a != a) {
            PyErr_SetString(PyExc_ValueError, "deadline is NaN");
            return -1;
        }
        int64_t ad = a <= 0.0 ? 0 : (a > 9e9 ? INT64_MAX : (int64_t)(a * 1e9));
        if (ad < d) {
            d = ad;
        }
    }
    *out = d;
    return 0;
}

static PyObject *py_recv_frame(PortObject *p, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"timeout", "deadline", NULL};
    PyObject *timeout = Py_None, *deadline = Py_None;
    int64_t d;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "|O$O", names, &timeout, &deadline) || check_open(p) != 0 ||
        parse_deadline(timeout, deadline, &d) != 0) {
        return NULL;
    }
    return port_receive(p, d);
}

static PyObject *py_send_frame(PortObject *p, PyObject *frame)
{
    if (check_open(p) != 0) {
        return NULL;
    }
    if (!Frame_Check(frame)) {
        PyErr_Format(PyExc_TypeError, "send_frame needs a Frame, got %.100s", Py_TYPE(frame)->tp_name);
        return NULL;
    }
    FrameObject *f = (FrameObject *)frame;
    if (port_append(p, f->arbitration_id, f->flags, f->dlc, (const uint8_t *)PyBytes_AS_STRING(f->data),
                    (size_t)PyBytes_GET_SIZE(f->data)) != 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

/* append(arbitration_id, flags, dlc, data): publish one frame given by its fields (RotorBus.send). */
static PyObject *py_append(PortObject *p, PyObject *args)
{
    unsigned long id;
    unsigned char flags, dlc;
    Py_buffer data;
    if (check_open(p) != 0 || !PyArg_ParseTuple(args, "kbby*", &id, &flags, &dlc, &data)) {
        return NULL;
    }
    int rc = port_append(p, (uint32_t)id, flags, dlc, data.buf, (size_t)data.len);
    PyBuffer_Release(&data);
    if (rc != 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *py_pending(PortObject *p, PyObject *unused)
{
    (void)unused;
    if (check_open(p) != 0) {
        return NULL;
    }
    if (is_closed(p)) {
        raise_closed(p, "rotorbus pending");
        return NULL;
    }
    return PyBool_FromLong(p->held != NULL || load_head(p) != p->position);
}

static PyObject *py_close(PortObject *p, PyObject *unused)
{
    (void)unused;
    if (p->base == NULL || is_closed(p)) {
        Py_RETURN_NONE;
    }
    __atomic_store_n(&p->closed, 1, __ATOMIC_RELEASE);
    wake_all(p); /* a receive asleep on the futex sees the flag */
    lock_mutex(&p->tx);
    lock_mutex(&p->rx);
    release_mapping(p);
    Py_CLEAR(p->held);
    pthread_mutex_unlock(&p->rx);
    pthread_mutex_unlock(&p->tx);
    Py_RETURN_NONE;
}

static PyObject *py_stats(PortObject *p, PyObject *unused)
{
    (void)unused;
    return Py_BuildValue("{s:K,s:K,s:K,s:K,s:K,s:d,s:K}", "wakes", p->wakes, "wakes_skipped", p->wakes_skipped,
                         "sleeps", p->sleeps, "spins", p->spins, "spin_hits", p->spin_hits, "spin_s",
                         (double)p->spin_ns * 1e-9, "owner_deaths", p->owner_deaths);
}

static PyMethodDef port_methods[] = {
    {"recv_frame", (PyCFunction)(void (*)(void))py_recv_frame, METH_VARARGS | METH_KEYWORDS,
     "recv_frame(timeout=None, *, deadline=None) -> Frame | None: the next frame for this bus, spinning up to "
     "busy_poll_us, then asleep on the futex until the earlier of timeout (s) and deadline (time.monotonic())."},
    {"send_frame", (PyCFunction)py_send_frame, METH_O, "Publish a Frame on the channel (never blocks on readers)."},
    {"append", (PyCFunction)py_append, METH_VARARGS, "append(arbitration_id, flags, dlc, data): publish a frame."},
    {"pending", (PyCFunction)py_pending, METH_NOARGS, "True when a frame this bus has not read is waiting."},
    {"close", (PyCFunction)py_close, METH_NOARGS, "Wake a sleeping receive, wait for it and drop the mapping."},
    {"stats", (PyCFunction)py_stats, METH_NOARGS,
     "Futex wakes (and those skipped: nobody asleep), sleeps, spins, their hits and time, dead lock holders."},
    {NULL, NULL, 0, NULL},
};

static PyObject *get_position(PortObject *p, void *c)
{
    (void)c;
    return PyLong_FromUnsignedLongLong(p->position);
}

static PyObject *get_lost(PortObject *p, void *c)
{
    (void)c;
    return PyLong_FromUnsignedLongLong(p->lost);
}

static PyObject *get_closed(PortObject *p, void *c)
{
    (void)c;
    return PyBool_FromLong(p->base == NULL || is_closed(p));
}

static PyObject *get_busy_poll_us(PortObject *p, void *c)
{
    (void)c;
    return PyFloat_FromDouble((double)p->busy_poll_ns * 1e-3);
}

static int set_busy_poll_us(PortObject *p, PyObject *v, void *c)
{
    (void)c;
    double us = v != NULL ? PyFloat_AsDouble(v) : -1.0;
    if (us == -1.0 && PyErr_Occurred()) {
        return -1;
    }
    if (!(us >= 0.0 && us <= 1e6)) {
        PyErr_SetString(PyExc_ValueError, "busy_poll_us must be in [0, 1e6]");
        return -1;
    }
    p->busy_poll_ns = (int64_t)(us * 1e3);
    return 0;
}

static PyObject *get_spin_duty(PortObject *p, void *c)
{
    (void)c;
    return PyFloat_FromDouble(p->spin_duty);
}

static int set_spin_duty(PortObject *p, PyObject *v, void *c)
{
    (void)c;
    double d = v != NULL ? PyFloat_AsDouble(v) : -1.0;
    if (d == -1.0 && PyErr_Occurred()) {
        return -1;
    }
    if (!(d >= 0.0 && d <= 1.0)) {
        PyErr_SetString(PyExc_ValueError, "spin_duty must be in [0, 1]");
        return -1;
    }
    p->spin_duty = d;
    return 0;
}

static PyGetSetDef port_getset[] = {
    {"position", (getter)get_position, NULL, "the next sequence number this bus reads", NULL},
    {"lost", (getter)get_lost, NULL, "frames lost to overrun so far", NULL},
    {"closed", (getter)get_closed, NULL, NULL, NULL},
    {"busy_poll_us", (getter)get_busy_poll_us, (setter)set_busy_poll_us, "spin before sleeping [us]", NULL},
    {"spin_duty", (getter)get_spin_duty, (setter)set_spin_duty,
     "fraction of every 10 ms window that spins may take (1: no limit)", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

PyTypeObject Port_Type = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "buscontract._fastpath.Port",
    .tp_basicsize = sizeof(PortObject),
    .tp_dealloc = (destructor)port_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "One bus's attachment to a rotorbus ring: the data path of buscontract.ring.Ring in C.",
    .tp_traverse = (traverseproc)port_traverse,
    .tp_clear = (inquiry)port_clear,
    .tp_methods = port_methods,
    .tp_getset = port_getset,
    .tp_init = (initproc)port_init,
    .tp_new = PyType_GenericNew,
};
