/* CPython shim over the C core: checks buffers, releases the GIL, calls furrows.c. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "furrows.h"

static PyObject *py_abi_version(PyObject *self, PyObject *args) {
    (void)self; (void)args;
    return PyLong_FromLong(skv_abi_version());
}

static PyMethodDef methods[] = {
    {"abi_version", py_abi_version, METH_NOARGS, "ABI version of the C core."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_furrows", "skinviz C furrow rasterizer", -1, methods};

PyMODINIT_FUNC PyInit__furrows(void) { return PyModule_Create(&moduledef); }
