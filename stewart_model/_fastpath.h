/* The buffer helpers the C fast paths share (stewart_model/_fastpath.c, control/_fastpath.c).
 *
 * Arguments are C-contiguous float64 buffers (numpy arrays), sizes checked on every call;
 * outputs are written into buffers the caller owns. No numpy headers: only the buffer
 * protocol.
 */
#ifndef STEWART_FASTPATH_H
#define STEWART_FASTPATH_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static inline void release(Buf *bufs, int count) {
    for (int i = 0; i < count; ++i) {
        if (bufs[i].held) {
            PyBuffer_Release(&bufs[i].view);
            bufs[i].held = 0;
        }
    }
}

/* A C-contiguous float64 buffer of `n` doubles (n < 0: any length). */
static inline int get(PyObject *obj, Buf *buf, Py_ssize_t n, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &buf->view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: a C-contiguous float64 array%s is required",
                     name, writable ? " (writable)" : "");
        return -1;
    }
    buf->held = 1;
    if (buf->view.itemsize != 8 || buf->view.format == NULL
            || strcmp(buf->view.format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: float64 required (format %s)", name,
                     buf->view.format ? buf->view.format : "?");
        return -1;
    }
    Py_ssize_t len = buf->view.len / 8;
    if (n >= 0 && len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd values, expected %zd", name, len, n);
        return -1;
    }
    return 0;
}

static inline Py_ssize_t length(Buf *buf) { return buf->view.len / 8; }
static inline double *data(Buf *buf) { return (double *)buf->view.buf; }

#endif
