/* buscontract._fastpath: module definition, the contract's frame table and digest for the Python side's checks. */
#include "fastpath.h"

#include "e2e_p5.h"
#include "rotor_contract.h"
#include "rotor_frames.h"

int link_module_init(void);

/* crc(payload, data_id) -> int: the E2E profile 5 CRC (bytes 2.. of payload, then the data id). */
static PyObject *py_crc(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer data;
    unsigned int data_id;
    if (!PyArg_ParseTuple(args, "y*I", &data, &data_id)) {
        return NULL;
    }
    unsigned int crc = data.len >= 2 ? e2e_p5_crc(data.buf, (size_t)data.len, (uint16_t)data_id) : 0u;
    Py_ssize_t len = data.len;
    PyBuffer_Release(&data);
    if (len < 2) {
        PyErr_SetString(PyExc_ValueError, "E2E profile 5 needs at least 2 bytes");
        return NULL;
    }
    return PyLong_FromUnsignedLong(crc);
}

/* The frame table: ((name, id, length, data_id, sender), ...) with sender "PLANT" or "CTRL". */
static PyObject *frame_table(void)
{
    PyObject *t = PyTuple_New(ROTOR_FRAME_COUNT);
    for (int i = 0; t != NULL && i < ROTOR_FRAME_COUNT; i++) {
        const struct rotor_frame_info *f = &rotor_frame_table[i];
        PyObject *row = Py_BuildValue("(sIIIs)", f->name, (unsigned)f->id, (unsigned)f->length,
                                      (unsigned)f->data_id, f->sender == ROTOR_NODE_PLANT ? "PLANT" : "CTRL");
        if (row == NULL) {
            Py_CLEAR(t);
            break;
        }
        PyTuple_SET_ITEM(t, i, row);
    }
    return t;
}

static PyMethodDef module_methods[] = {
    {"crc", py_crc, METH_VARARGS, "crc(payload, data_id) -> int: the E2E profile 5 CRC in C."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT,
    .m_name = "buscontract._fastpath",
    .m_doc = "The compiled per-frame path of the rotorbus interface (use it through buscontract.fastpath).",
    .m_size = -1,
    .m_methods = module_methods,
};

PyMODINIT_FUNC PyInit__fastpath(void)
{
    if (link_module_init() != 0 || PyType_Ready(&Frame_Type) < 0 || PyType_Ready(&Port_Type) < 0 ||
        PyType_Ready(&Link_Type) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module_def);
    if (m == NULL) {
        return NULL;
    }
    PyObject *table = frame_table();
    int bad = table == NULL || PyModule_AddObjectRef(m, "FRAMES", table) < 0;
    Py_XDECREF(table);
    if (bad || PyModule_AddType(m, &Frame_Type) < 0 || PyModule_AddType(m, &Port_Type) < 0 ||
        PyModule_AddType(m, &Link_Type) < 0 ||
        PyModule_AddStringConstant(m, "DBC_SHA256", ROTOR_DBC_SHA256) < 0 ||
        PyModule_AddStringConstant(m, "CONTRACT_VERSION", ROTOR_CONTRACT_VERSION) < 0 ||
        PyModule_AddIntConstant(m, "SLOT_SIZE", RB_SLOT_SIZE) < 0 ||
        PyModule_AddIntConstant(m, "HEADER_SIZE", RB_HEADER_SIZE) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
