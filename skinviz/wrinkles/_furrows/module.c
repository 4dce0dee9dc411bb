/* CPython shim over the C core: checks buffers (buffer protocol, no numpy C API), releases the GIL,
 * calls furrows.c. The public, validating API is skinviz/furrows.py and skinviz/normalmap.py; this
 * layer only guarantees that every buffer has the dtype, contiguity and size the core will touch. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>
#include <stddef.h>
#include "furrows.h"
#include "surface.h"
#include "skeleton.h"
#include "gauss.h"

/* Kind: 'f' float, 'i' signed int, 'u' unsigned int; 0 for anything else, including a byte order
 * other than the machine's (a big-endian array on a little-endian machine must not be read as native). */
static int host_little(void) { const uint16_t one = 1; return *(const uint8_t *)&one == 1; }

static int format_kind(const char *fmt) {
    if (!fmt) return 'u'; /* plain bytes */
    for (; *fmt == '@' || *fmt == '=' || *fmt == '<' || *fmt == '>' || *fmt == '!'; fmt++) {
        if ((*fmt == '<' && !host_little()) || ((*fmt == '>' || *fmt == '!') && host_little())) return 0;
    }
    switch (*fmt) {
    case 'f': case 'd': return 'f';
    case 'b': case 'h': case 'i': case 'l': case 'q': case 'n': return 'i';
    case 'B': case 'H': case 'I': case 'L': case 'Q': case 'N': case 'c': return 'u';
    default: return 0;
    }
}

/* Get a C-contiguous buffer of `count` items of (kind, itemsize); obj None allowed when optional. */
static int get_buf(PyObject *obj, Py_buffer *view, int kind, Py_ssize_t itemsize, int writable,
                   Py_ssize_t count, const char *name, int optional) {
    memset(view, 0, sizeof *view);
    if (obj == Py_None) {
        if (optional) return 0;
        PyErr_Format(PyExc_TypeError, "%s: a buffer is required", name);
        return -1;
    }
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (view->itemsize != itemsize || format_kind(view->format) != kind) {
        PyErr_Format(PyExc_TypeError, "%s: expected items of kind '%c' and size %zd, got format '%s' size %zd",
                     name, kind, itemsize, view->format ? view->format : "B", view->itemsize);
        PyBuffer_Release(view);
        view->obj = NULL; view->buf = NULL;
        return -1;
    }
    if (view->len != count * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd items, got %zd", name, count, view->len / itemsize);
        PyBuffer_Release(view);
        view->obj = NULL; view->buf = NULL;
        return -1;
    }
    return 0;
}

#define NBUF 32
typedef struct { Py_buffer b[NBUF]; int n; } bufset;

static void release_all(bufset *s) {
    for (int i = 0; i < s->n; i++)
        if (s->b[i].obj) PyBuffer_Release(&s->b[i]);
    s->n = 0;
}

static void *take(bufset *s, PyObject *obj, int kind, Py_ssize_t itemsize, int writable, Py_ssize_t count,
                  const char *name, int optional, int *err) {
    if (*err) return NULL;
    Py_buffer *v = &s->b[s->n++];
    if (get_buf(obj, v, kind, itemsize, writable, count, name, optional) < 0) { *err = 1; return NULL; }
    return v->buf;
}

static PyObject *Cancelled; /* _furrows.Cancelled: a run stopped by its cancel flag (both methods) */

/* Copy a parameter record: `obj` must expose exactly `size` bytes (a NumPy record of the matching
 * dtype, checked against the C layout by tests/test_furrows.py and tests/test_surface.py). */
static int read_record(PyObject *obj, void *dst, size_t size, const char *name) {
    Py_buffer pb;
    if (PyObject_GetBuffer(obj, &pb, PyBUF_C_CONTIGUOUS) < 0) return -1;
    if (pb.len != (Py_ssize_t)size) {
        PyErr_Format(PyExc_ValueError, "%s: record of %zd bytes; expected %zu", name, pb.len, size);
        PyBuffer_Release(&pb);
        return -1;
    }
    memcpy(dst, pb.buf, size);
    PyBuffer_Release(&pb);
    return 0;
}

static int raise_rc(int rc) {
    if (rc == SKV_ENOMEM) { PyErr_NoMemory(); return -1; }
    if (rc == SKV_ECANCELED) { PyErr_SetString(Cancelled, "furrow generation cancelled"); return -1; }
    if (rc != SKV_OK) { PyErr_Format(PyExc_ValueError, "furrow core rejected its arguments (code %d)", rc); return -1; }
    return 0;
}

static int parse_mesh(PyObject *uv, PyObject *faces, int width, int height, int periodic, bufset *s, skv_mesh *m,
                      int *err) {
    if (width <= 0 || height <= 0 || width > SKV_MAX_SIDE || height > SKV_MAX_SIDE) {
        PyErr_Format(PyExc_ValueError, "grid %d x %d is out of range [1, %d]", width, height, SKV_MAX_SIDE);
        *err = 1;
        return -1;
    }
    Py_buffer tmp;
    if (PyObject_GetBuffer(uv, &tmp, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) { *err = 1; return -1; }
    Py_ssize_t nuv = tmp.len / 16;
    PyBuffer_Release(&tmp);
    if (PyObject_GetBuffer(faces, &tmp, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) { *err = 1; return -1; }
    Py_ssize_t nfc = tmp.len / 12;
    PyBuffer_Release(&tmp);
    if (nuv > INT32_MAX || nfc > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "mesh too large for int32 indices");
        *err = 1;
        return -1;
    }
    m->nv = (int32_t)nuv; m->nf = (int32_t)nfc;
    m->uv = (const double *)take(s, uv, 'f', 8, 0, 2 * nuv, "uv", 0, err);
    m->faces = (const int32_t *)take(s, faces, 'i', 4, 0, 3 * nfc, "faces", 0, err);
    m->width = width; m->height = height; m->periodic = periodic != 0;
    return *err ? -1 : 0;
}

static PyObject *py_abi_version(PyObject *self, PyObject *args) {
    (void)self; (void)args;
    return PyLong_FromLong(skv_abi_version());
}

static PyObject *py_face_ids(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces, *out;
    int width, height, periodic;
    if (!PyArg_ParseTuple(args, "OOiipO", &uv, &faces, &width, &height, &periodic, &out)) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    int32_t *fid = (int32_t *)take(&s, out, 'i', 4, 1, (Py_ssize_t)width * height, "faceid", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_face_ids(&m, fid);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyObject *stats_dict(const skv_stats *st) {
    return Py_BuildValue("{s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L}" /* (cancelled runs raise) */, "furrows", (long long)st->furrows, "segments",
                         (long long)st->segments, "end_furrow", (long long)st->end_furrow, "end_border",
                         (long long)st->end_border, "end_limit", (long long)st->end_limit, "end_nodir",
                         (long long)st->end_nodir, "seeds_tested", (long long)st->seeds_tested, "covered",
                         (long long)st->covered, "inside", (long long)st->inside);
}

#define LOC_NAME "skinviz._furrows.locator"

static void loc_destructor(PyObject *cap) {
    skv_locator *loc = (skv_locator *)PyCapsule_GetPointer(cap, LOC_NAME);
    if (loc) skv_locator_free(loc);
    else PyErr_Clear();
}

static skv_locator *get_loc(PyObject *cap) {
    return (skv_locator *)PyCapsule_GetPointer(cap, LOC_NAME); /* sets TypeError/ValueError when not one */
}

static PyObject *py_locator(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces;
    int width, height, periodic;
    if (!PyArg_ParseTuple(args, "OOiip", &uv, &faces, &width, &height, &periodic)) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    if (err) { release_all(&s); return NULL; }
    skv_locator *loc = NULL;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_locator_new(&m, &loc);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    PyObject *cap = PyCapsule_New(loc, LOC_NAME, loc_destructor);
    if (!cap) skv_locator_free(loc);
    return cap;
}

static PyObject *py_locator_face_ids(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *out;
    if (!PyArg_ParseTuple(args, "OO", &cap, &out)) return NULL;
    skv_locator *loc = get_loc(cap);
    if (!loc) return NULL;
    const skv_mesh *m = skv_locator_mesh(loc);
    bufset s = {.n = 0};
    int err = 0;
    int32_t *fid = (int32_t *)take(&s, out, 'i', 4, 1, (Py_ssize_t)m->width * m->height, "faceid", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_locator_face_ids(loc, fid);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

/* rasterize(locator, faceid, compute_faceid, params, h0, fields, threads); params: a buffer of
 * exactly sizeof(skv_params) bytes holding one skv_params (a NumPy record of PARAMS_DTYPE)
 * fields: tuple of 1 or 2 tuples (dir, mag|None, face_scale|None, seed, img, ids, mark, seeds|None,
 * segs|None). */
static PyObject *py_rasterize(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *faceid, *h0, *flist;
    int compute, threads = 1;
    PyObject *prec, *cancel = Py_None;
    skv_params p;
    memset(&p, 0, sizeof p);
    if (!PyArg_ParseTuple(args, "OOpOOO|iO", &cap, &faceid, &compute, &prec, &h0, &flist, &threads, &cancel))
        return NULL;
    if (!PyTuple_Check(flist) || PyTuple_GET_SIZE(flist) < 1 || PyTuple_GET_SIZE(flist) > 2) {
        PyErr_SetString(PyExc_TypeError, "fields: expected a tuple of 1 or 2 field tuples");
        return NULL;
    }
    /* the parameters: one record laid out as skv_params (skinviz.wrinkles.furrows.PARAMS_DTYPE) */
    if (read_record(prec, &p, sizeof p, "params (skv_params)") < 0) return NULL;
    int nfields = (int)PyTuple_GET_SIZE(flist);
    skv_locator *loc = get_loc(cap);
    if (!loc) return NULL;
    const skv_mesh m = *skv_locator_mesh(loc);
    bufset s = {.n = 0};
    int err = 0;
    Py_ssize_t n = (Py_ssize_t)m.width * m.height;
    int32_t *fid = (int32_t *)take(&s, faceid, 'i', 4, compute, n, "faceid", 0, &err);
    float *ph0 = (float *)take(&s, h0, 'f', 4, 1, n, "h0", 0, &err);
    /* cancel: None or a writable int32 buffer of one element that another thread may set */
    const volatile int32_t *pcancel = (const volatile int32_t *)take(&s, cancel, 'i', 4, 1, 1, "cancel", 1, &err);
    skv_field fd[2];
    memset(fd, 0, sizeof fd);
    for (int k = 0; k < nfields && !err; k++) {
        PyObject *dir, *mag, *fsc, *img, *ids, *mark, *seeds, *segs;
        unsigned long long seed;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(flist, k), "OOOKOOOOO", &dir, &mag, &fsc, &seed, &img, &ids, &mark,
                              &seeds, &segs)) { err = 1; break; }
        fd[k].seed = (uint64_t)seed;
        fd[k].cancel = pcancel;
        fd[k].dir = (const double *)take(&s, dir, 'f', 8, 0, 2 * (Py_ssize_t)m.nv, "dir", 0, &err);
        fd[k].mag = (const double *)take(&s, mag, 'f', 8, 0, (Py_ssize_t)m.nv, "mag", 1, &err);
        fd[k].face_scale = (const double *)take(&s, fsc, 'f', 8, 0, (Py_ssize_t)m.nf, "face_scale", 1, &err);
        fd[k].img = (float *)take(&s, img, 'f', 4, 1, n, "img", 1, &err); /* None: drawn into h0 */
        fd[k].ids = (int32_t *)take(&s, ids, 'i', 4, 1, n, "ids", 0, &err);
        fd[k].mark = (uint8_t *)take(&s, mark, 'u', 1, 1, n, "mark", 0, &err);
        if (!err && seeds != Py_None) {
            Py_buffer *v = &s.b[s.n++];
            if (PyObject_GetBuffer(seeds, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
                v->obj = NULL;
                err = 1;
            } else if (v->itemsize != 8 || format_kind(v->format) != 'f' || (v->len / 8) % 2) {
                PyErr_SetString(PyExc_TypeError, "seeds: expected a writable float64 buffer of shape (k, 2)");
                err = 1;
            } else {
                fd[k].seeds = (double *)v->buf;
                fd[k].seeds_cap = (int64_t)(v->len / 16);
            }
        }
        if (!err && segs != Py_None) {
            Py_buffer *v = &s.b[s.n++];
            if (PyObject_GetBuffer(segs, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
                v->obj = NULL;
                err = 1;
            } else if (v->itemsize != 8 || format_kind(v->format) != 'f' || (v->len / 8) % 6) {
                PyErr_SetString(PyExc_TypeError, "segs: expected a writable float64 buffer of shape (k, 6)");
                err = 1;
            } else {
                fd[k].segs = (double *)v->buf;
                fd[k].segs_cap = (int64_t)(v->len / 48);
            }
        }
        if (!err && p.compensate && !fd[k].mag) {
            PyErr_SetString(PyExc_ValueError, "mag is required when compensating");
            err = 1;
        }
        if (!err && k > 0 && fd[k].img == (float *)ph0) {
            PyErr_SetString(PyExc_ValueError, "the second field's image must not be h0");
            err = 1;
        }
    }
    if (err) { release_all(&s); return NULL; }
    skv_stats st[2];
    memset(st, 0, sizeof st);
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_rasterize_loc(loc, &p, fid, compute, fd, nfields, ph0, st, threads);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    PyObject *out = PyTuple_New(nfields);
    if (!out) return NULL;
    for (int k = 0; k < nfields; k++) {
        PyObject *d = stats_dict(&st[k]);
        if (!d) { Py_DECREF(out); return NULL; }
        PyTuple_SET_ITEM(out, k, d);
    }
    return out;
}

static PyObject *py_min_merge(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *h, *img;
    if (!PyArg_ParseTuple(args, "OO", &h, &img)) return NULL;
    Py_buffer vh;
    if (PyObject_GetBuffer(h, &vh, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) return NULL;
    Py_ssize_t n = vh.len / 4;
    PyBuffer_Release(&vh);
    bufset s = {.n = 0};
    int err = 0;
    float *ph = (float *)take(&s, h, 'f', 4, 1, n, "h", 0, &err);
    const float *pi = (const float *)take(&s, img, 'f', 4, 0, n, "img", 0, &err);
    if (err) { release_all(&s); return NULL; }
    Py_BEGIN_ALLOW_THREADS
    skv_min_merge(ph, pi, (size_t)n);
    Py_END_ALLOW_THREADS
    release_all(&s);
    Py_RETURN_NONE;
}

static Py_ssize_t buf_items(PyObject *obj, int kind, Py_ssize_t itemsize, const char *name);

/* gather_texels(img, k, dst, src): img (n x k float32, in place) texel dst[j] = texel src[j], in order. */
static PyObject *py_gather_texels(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *img, *dst, *src;
    int k;
    if (!PyArg_ParseTuple(args, "OiOO", &img, &k, &dst, &src)) return NULL;
    if (k < 1) { PyErr_SetString(PyExc_ValueError, "gather_texels: k must be >= 1"); return NULL; }
    Py_ssize_t nf = buf_items(img, 'f', 4, "img"), m = buf_items(dst, 'i', 8, "dst");
    if (nf < 0 || m < 0) return NULL;
    if (nf % k) { PyErr_Format(PyExc_ValueError, "gather_texels: %zd floats are not texels of %d", nf, k); return NULL; }
    bufset s = {.n = 0};
    int err = 0;
    float *pi = (float *)take(&s, img, 'f', 4, 1, nf, "img", 0, &err);
    const int64_t *pd = (const int64_t *)take(&s, dst, 'i', 8, 0, m, "dst", 0, &err);
    const int64_t *ps = (const int64_t *)take(&s, src, 'i', 8, 0, m, "src", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_gather_texels(pi, (int64_t)(nf / k), k, (int64_t)m, pd, ps);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (rc) { PyErr_SetString(PyExc_ValueError, "gather_texels: bad arguments"); return NULL; }
    Py_RETURN_NONE;
}

/* The number of 4-byte items in obj's buffer (-1 with the Python error set when it has none). */
static Py_ssize_t count_items4(PyObject *obj) {
    Py_buffer vh;
    if (PyObject_GetBuffer(obj, &vh, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t n = vh.len / 4;
    PyBuffer_Release(&vh);
    return n;
}

static PyObject *py_apply_noise(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *h0, *out, *faceid;
    double k;
    unsigned long long seed;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "OOOdK|i", &h0, &out, &faceid, &k, &seed, &threads)) return NULL;
    Py_ssize_t n = count_items4(h0);
    if (n < 0) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const float *ph = (const float *)take(&s, h0, 'f', 4, 0, n, "h0", 0, &err);
    float *po = (float *)take(&s, out, 'f', 4, 1, n, "out", 0, &err);
    const int32_t *pf = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    if (err) { release_all(&s); return NULL; }
    Py_BEGIN_ALLOW_THREADS
    skv_apply_noise(ph, po, pf, (size_t)n, k, (uint64_t)seed, threads);
    Py_END_ALLOW_THREADS
    release_all(&s);
    Py_RETURN_NONE;
}

static PyObject *py_min_noise(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ha, *hb, *h0, *out, *faceid;
    double k;
    unsigned long long seed;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "OOOOOdK|i", &ha, &hb, &h0, &out, &faceid, &k, &seed, &threads)) return NULL;
    Py_ssize_t n = count_items4(ha);
    if (n < 0) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const float *pa = (const float *)take(&s, ha, 'f', 4, 0, n, "ha", 0, &err);
    const float *pb = (const float *)take(&s, hb, 'f', 4, 0, n, "hb", 0, &err);
    float *p0 = (float *)take(&s, h0, 'f', 4, 1, n, "h0", 0, &err);
    float *po = (float *)take(&s, out, 'f', 4, 1, n, "out", 0, &err);
    const int32_t *pf = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    if (!err && (p0 == po || (const float *)p0 == pa || (const float *)p0 == pb || (const float *)po == pa ||
                 (const float *)po == pb)) {
        PyErr_SetString(PyExc_ValueError, "min_noise: h0 and out must be distinct arrays, and distinct from ha and hb");
        err = 1;
    }
    if (err) { release_all(&s); return NULL; }
    int64_t below;
    Py_BEGIN_ALLOW_THREADS
    below = skv_min_noise(pa, pb, p0, po, pf, (size_t)n, k, (uint64_t)seed, threads);
    Py_END_ALLOW_THREADS
    release_all(&s);
    return PyLong_FromLongLong((long long)below);
}

static PyObject *py_interpolate_vertices(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces, *faceid, *values, *out;
    int width, height, periodic, k;
    if (!PyArg_ParseTuple(args, "OOiipOOiO", &uv, &faces, &width, &height, &periodic, &faceid, &values, &k, &out))
        return NULL;
    if (k < 1 || k > 16) { PyErr_Format(PyExc_ValueError, "interpolate_vertices: k = %d; expected 1 to 16", k); return NULL; }
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    const double *val = (const double *)take(&s, values, 'f', 8, 0, (Py_ssize_t)k * m.nv, "values", 0, &err);
    double *po = (double *)take(&s, out, 'f', 8, 1, (Py_ssize_t)k * n, "out", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_interpolate_vertices(&m, fid, val, k, 0, NULL, po, NULL);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyObject *py_base_normals(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces, *faceid, *normals, *out, *cancel = Py_None;
    int width, height, periodic;
    if (!PyArg_ParseTuple(args, "OOiipOOO|O", &uv, &faces, &width, &height, &periodic, &faceid, &normals, &out,
                          &cancel))
        return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    const double *nrm = (const double *)take(&s, normals, 'f', 8, 0, 3 * (Py_ssize_t)m.nv, "normals", 0, &err);
    float *pb = (float *)take(&s, out, 'f', 4, 1, 3 * n, "out_base", 0, &err);
    volatile int *pc = (volatile int *)take(&s, cancel, 'i', 4, 1, 1, "cancel", 1, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_base_normals(&m, fid, nrm, pb, pc);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyObject *py_frame_normals(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces, *faceid, *frames, *in, *out, *cancel = Py_None;
    int width, height, periodic, threads = 1;
    if (!PyArg_ParseTuple(args, "OOiipOOOO|iO", &uv, &faces, &width, &height, &periodic, &faceid, &frames, &in, &out,
                          &threads, &cancel))
        return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    const double *fr = (const double *)take(&s, frames, 'f', 8, 0, 9 * (Py_ssize_t)m.nv, "frames", 0, &err);
    const float *pi = (const float *)take(&s, in, 'f', 4, 0, 3 * n, "in", 0, &err);
    float *po = (float *)take(&s, out, 'f', 4, 1, 3 * n, "out", 0, &err);
    volatile int *pc = (volatile int *)take(&s, cancel, 'i', 4, 1, 1, "cancel", 1, &err);
    if (err) { release_all(&s); return NULL; }
    if ((const void *)pi == (const void *)po) {
        release_all(&s);
        PyErr_SetString(PyExc_ValueError, "frame_normals: in and out must be distinct arrays");
        return NULL;
    }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_frame_normals(&m, fid, fr, pi, po, threads, pc);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyObject *py_gutter_sources(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *faceid, *src, *cancel = Py_None;
    int width, height, radius;
    if (!PyArg_ParseTuple(args, "iiOiO|O", &width, &height, &faceid, &radius, &src, &cancel)) return NULL;
    if (width <= 0 || height <= 0 || width > SKV_MAX_SIDE || height > SKV_MAX_SIDE ||
        (long long)width * height > INT32_MAX || radius < 0 || radius > SKV_MAX_SIDE) {
        PyErr_Format(PyExc_ValueError, "gutter_sources: grid %d x %d or radius %d out of range", width, height, radius);
        return NULL;
    }
    bufset s = {.n = 0};
    int err = 0;
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    int32_t *po = (int32_t *)take(&s, src, 'i', 4, 1, n, "src", 0, &err);
    volatile int *pc = (volatile int *)take(&s, cancel, 'i', 4, 1, 1, "cancel", 1, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_gutter_sources(width, height, fid, radius, pc, po);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyObject *py_perturb_normals(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *faceid, *base, *h, *ow, *ot, *cancel = Py_None;
    int width, height, periodic, threads = 1;
    double ks, kt;
    if (!PyArg_ParseTuple(args, "iipOOOddOO|iO", &width, &height, &periodic, &faceid, &base, &h, &ks, &kt, &ow, &ot,
                          &threads, &cancel))
        return NULL;
    if (width <= 0 || height <= 0 || width > SKV_MAX_SIDE || height > SKV_MAX_SIDE) {
        PyErr_Format(PyExc_ValueError, "grid %d x %d is out of range [1, %d]", width, height, SKV_MAX_SIDE);
        return NULL;
    }
    bufset s = {.n = 0};
    int err = 0;
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    const float *pb = (const float *)take(&s, base, 'f', 4, 0, 3 * n, "base", 0, &err);
    const float *ph = (const float *)take(&s, h, 'f', 4, 0, n, "h", 0, &err);
    float *pw = (float *)take(&s, ow, 'f', 4, 1, 3 * n, "out_world", 1, &err);
    float *pt = (float *)take(&s, ot, 'f', 4, 1, 3 * n, "out_tangent", 1, &err);
    volatile int *pc = (volatile int *)take(&s, cancel, 'i', 4, 1, 1, "cancel", 1, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_perturb_normals(width, height, periodic, fid, pb, ph, ks, kt, pw, pt, threads, pc);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ surface furrows ------ */

#define SURF_NAME "skinviz._furrows.surface_mesh"

static void surf_destructor(PyObject *cap) {
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (m) skv_surf_mesh_free(m);
    else PyErr_Clear();
}

static int raise_surf(int rc) {
    switch (rc) {
    case SKV_SURF_OK: return 0;
    case SKV_SURF_ENOMEM: PyErr_NoMemory(); return -1;
    case SKV_SURF_ECANCEL: PyErr_SetString(Cancelled, "surface furrows: cancelled"); return -1;
    case SKV_SURF_ELIMIT:
        PyErr_SetString(PyExc_ValueError, "surface furrow core refused the parameters: they exceed a work limit "
                                          "(length <= 0 or tiny, density <= 0, width > density, too many seeds)");
        return -1;
    default: PyErr_Format(PyExc_ValueError, "surface furrow core rejected its arguments (code %d)", rc); return -1;
    }
}

/* Item count of a C-contiguous buffer of (kind, itemsize), or -1 with an exception. */
static Py_ssize_t buf_items(PyObject *obj, int kind, Py_ssize_t itemsize, const char *name) {
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    Py_ssize_t n = v.len / itemsize;
    int ok = v.itemsize == itemsize && format_kind(v.format) == kind;
    PyBuffer_Release(&v);
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected items of kind '%c' and size %zd", name, kind, itemsize);
        return -1;
    }
    return n;
}

static PyObject *py_surface_mesh(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *V, *F;
    if (!PyArg_ParseTuple(args, "OO", &V, &F)) return NULL;
    Py_ssize_t nv3 = buf_items(V, 'f', 8, "V"), nf3 = buf_items(F, 'i', 4, "F");
    if (nv3 < 0 || nf3 < 0) return NULL;
    if (nv3 % 3 || nf3 % 3 || nv3 / 3 > INT32_MAX || nf3 / 3 > SKV_SURF_MAX_FACES) {
        PyErr_SetString(PyExc_ValueError, "V must be (nv, 3) float64 and F (nf, 3) int32 within the core's limits");
        return NULL;
    }
    bufset s = {.n = 0};
    int err = 0;
    const double *pv = (const double *)take(&s, V, 'f', 8, 0, nv3, "V", 0, &err);
    const int32_t *pf = (const int32_t *)take(&s, F, 'i', 4, 0, nf3, "F", 0, &err);
    if (err) { release_all(&s); return NULL; }
    skv_surf_mesh *m = NULL;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_mesh_new((int32_t)(nv3 / 3), (int32_t)(nf3 / 3), pv, pf, &m);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    PyObject *cap = PyCapsule_New(m, SURF_NAME, surf_destructor);
    if (!cap) skv_surf_mesh_free(m);
    return cap;
}

static PyObject *py_surface_adjacency(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *out;
    if (!PyArg_ParseTuple(args, "OO", &cap, &out)) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    int32_t *po = (int32_t *)take(&s, out, 'i', 4, 1, 3 * (Py_ssize_t)skv_surf_mesh_faces(m), "out", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc = skv_surf_mesh_adjacency(m, po);
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    Py_RETURN_NONE;
}


static skv_surf_mesh *surf_or_none(PyObject *cap, int *err) {
    if (cap == Py_None) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) *err = 1;
    return m;
}

static volatile int *cancel_ptr(bufset *s, PyObject *cancel, int *err) {
    if (sizeof(int) != 4) { PyErr_SetString(PyExc_RuntimeError, "int is not 32-bit"); *err = 1; return NULL; }
    return (volatile int *)take(s, cancel, 'i', 4, 1, 1, "cancel", 1, err);
}

/* surface_check(mesh|None, params) -> int: 0, or the core's refusal code. */
static PyObject *py_surface_check(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *prec;
    skv_surf_params p;
    if (!PyArg_ParseTuple(args, "OO", &cap, &prec)) return NULL;
    if (read_record(prec, &p, sizeof p, "params (skv_surf_params)") < 0) return NULL;
    int err = 0;
    skv_surf_mesh *m = surf_or_none(cap, &err);
    if (err) return NULL;
    return PyLong_FromLong(skv_surf_check_params(m, &p));
}

/* surface_search_work(mesh, params) -> float: the core's estimate of a trace's face reads. */
static PyObject *py_surface_search_work(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *prec;
    skv_surf_params p;
    if (!PyArg_ParseTuple(args, "OO", &cap, &prec)) return NULL;
    if (read_record(prec, &p, sizeof p, "params (skv_surf_params)") < 0) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    return PyFloat_FromDouble(skv_surf_search_work(m, &p));
}

static PyObject *ba(const void *p, Py_ssize_t n) { return PyByteArray_FromStringAndSize((const char *)p, n); }

/* The records of r as a dict of bytearrays + stats; r is freed. */
static PyObject *records_dict(skv_surf_furrows *r) {
    Py_ssize_t nf = (Py_ssize_t)r->n_furrows, np = (Py_ssize_t)r->n_points;
    const skv_surf_stats *st = &r->stats;
    PyObject *out = Py_BuildValue(
        "{s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:N,s:{s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L}}", "start",
        ba(r->start, 8 * (nf + 1)), "ends", ba(r->ends, 8 * nf), "seed_point", ba(r->seed_point, 8 * nf), "face",
        ba(r->face, 4 * np), "bary", ba(r->bary, 24 * np), "pos", ba(r->pos, 24 * np), "width", ba(r->width, 8 * np),
        "depth", ba(r->depth, 8 * np), "stats", "furrows", (long long)st->furrows, "points", (long long)st->points,
        "steps", (long long)st->steps, "end_limit", (long long)st->end_limit, "end_furrow", (long long)st->end_furrow,
        "end_border", (long long)st->end_border, "end_nodir", (long long)st->end_nodir, "seeds_tested",
        (long long)st->seeds_tested, "seeds_blocked", (long long)st->seeds_blocked);
    skv_surf_furrows_free(r);
    return out;
}

/* surface_trace(mesh, d, seed, params, cancel|None) -> dict of bytearrays + stats. */
static PyObject *py_surface_trace(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *d, *prec, *cancel;
    unsigned long long seed;
    skv_surf_params p;
    if (!PyArg_ParseTuple(args, "OOKOO", &cap, &d, &seed, &prec, &cancel)) return NULL;
    if (read_record(prec, &p, sizeof p, "params (skv_surf_params)") < 0) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const double *pd = (const double *)take(&s, d, 'f', 8, 0, 3 * (Py_ssize_t)skv_surf_mesh_vertices(m), "d", 0, &err);
    volatile int *pc = cancel_ptr(&s, cancel, &err);
    if (err) { release_all(&s); return NULL; }
    skv_surf_furrows *r = NULL;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_trace(m, pd, (uint64_t)seed, &p, pc, &r);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    return records_dict(r);
}

#define LAYIX_NAME "skinviz._furrows.surface_layout_index"

static void layix_destructor(PyObject *cap) {
    skv_surf_layout_index *ix = (skv_surf_layout_index *)PyCapsule_GetPointer(cap, LAYIX_NAME);
    if (ix) skv_surf_layout_index_free(ix);
    else PyErr_Clear();
}

/* The layout arguments (lay_face, lay_bary, footprint|None, footprint_scalar, width) into lay. */
static int parse_layout(bufset *s, PyObject *lface, PyObject *lbary, PyObject *fp, double fps, Py_ssize_t width,
                        skv_surf_layout *lay, int *err) {
    Py_ssize_t n = buf_items(lface, 'i', 4, "layout face");
    if (n < 0) { *err = 1; return -1; }
    if (width < 1 || n % width) {
        PyErr_Format(PyExc_ValueError, "layout width %zd does not divide its %zd texels", width, n);
        *err = 1;
        return -1;
    }
    *lay = (skv_surf_layout){n, NULL, NULL, NULL, fps, (int64_t)width, NULL};
    lay->face = (const int32_t *)take(s, lface, 'i', 4, 0, n, "layout face", 0, err);
    lay->bary = (const float *)take(s, lbary, 'f', 4, 0, 3 * n, "layout bary", 0, err);
    lay->footprint = (const float *)take(s, fp, 'f', 4, 0, n, "footprint", 1, err);
    return *err ? -1 : 0;
}

/* surface_layout_index(mesh, lay_face, lay_bary, footprint|None, footprint_scalar, width, cancel|None,
 * store=-1) -> capsule: where the layout's texels lie, per face (build once per layout; pass to
 * surface_rasterize). store: how many texels' surface points it may keep (-1: SKV_SURF_POINT_STORE). */
static PyObject *py_surface_layout_index(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *lface, *lbary, *fp, *cancel = Py_None;
    double fps;
    Py_ssize_t width;
    long long store = -1;
    if (!PyArg_ParseTuple(args, "OOOOdn|OL", &cap, &lface, &lbary, &fp, &fps, &width, &cancel, &store)) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_surf_layout lay;
    if (parse_layout(&s, lface, lbary, fp, fps, width, &lay, &err) < 0) { release_all(&s); return NULL; }
    volatile int *pc = cancel_ptr(&s, cancel, &err);
    if (err) { release_all(&s); return NULL; }
    skv_surf_layout_index *ix = NULL;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_layout_index_new(m, &lay, store < 0 ? SKV_SURF_POINT_STORE : (int64_t)store, pc, &ix);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    PyObject *out = PyCapsule_New(ix, LAYIX_NAME, layix_destructor);
    if (!out) skv_surf_layout_index_free(ix);
    return out;
}

/* What surface_rasterize and surface_trace_draw draw into: the layout (with its index), the cancel
 * flag and the height buffer (nothing is parsed after an earlier error). */
static void parse_target(bufset *s, PyObject *lface, PyObject *lbary, PyObject *fp, double fps, Py_ssize_t lwidth,
                         const skv_surf_layout_index *ix, PyObject *cancel, PyObject *out, skv_surf_layout *lay,
                         volatile int **pc, float **ph, int *err) {
    if (!*err) parse_layout(s, lface, lbary, fp, fps, lwidth, lay, err);
    lay->index = ix;
    *pc = cancel_ptr(s, cancel, err);
    *ph = (float *)take(s, out, 'f', 4, 1, lay->n, "out", 0, err);
}

/* surface_rasterize(mesh, start, face, pos, width, depth, lay_face, lay_bary, footprint|None,
 *                   footprint_scalar, lay_width, lay_index|None, profile, threads, cancel|None, out) */
static PyObject *py_surface_rasterize(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *start, *face, *pos, *width, *depth, *lface, *lbary, *fp, *icap, *cancel, *out;
    double fps;
    Py_ssize_t lwidth;
    int profile, threads;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOdnOiiOO", &cap, &start, &face, &pos, &width, &depth, &lface, &lbary, &fp,
                          &fps, &lwidth, &icap, &profile, &threads, &cancel, &out))
        return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    const skv_surf_layout_index *ix = NULL;
    if (icap != Py_None && !(ix = (const skv_surf_layout_index *)PyCapsule_GetPointer(icap, LAYIX_NAME))) return NULL;
    Py_ssize_t ns = buf_items(start, 'i', 8, "start"), np = buf_items(face, 'i', 4, "face");
    if (ns < 0 || np < 0) return NULL;
    if (ns < 1) { PyErr_SetString(PyExc_ValueError, "start: expected n_furrows + 1 >= 1 items"); return NULL; }
    bufset s = {.n = 0};
    int err = 0;
    skv_surf_records r = {ns - 1, np, NULL, NULL, NULL, NULL, NULL};
    r.start = (const int64_t *)take(&s, start, 'i', 8, 0, ns, "start", 0, &err);
    r.face = (const int32_t *)take(&s, face, 'i', 4, 0, np, "face", 0, &err);
    r.pos = (const double *)take(&s, pos, 'f', 8, 0, 3 * np, "pos", 0, &err);
    r.width = (const double *)take(&s, width, 'f', 8, 0, np, "width", 0, &err);
    r.depth = (const double *)take(&s, depth, 'f', 8, 0, np, "depth", 0, &err);
    skv_surf_layout lay = {0, NULL, NULL, NULL, fps, 0, NULL};
    volatile int *pc = NULL;
    float *ph = NULL;
    parse_target(&s, lface, lbary, fp, fps, lwidth, ix, cancel, out, &lay, &pc, &ph, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_rasterize(m, &r, &lay, profile, threads, pc, ph);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    Py_RETURN_NONE;
}

/* surface_trace_draw(mesh, d, seed, params, lay_face, lay_bary, footprint|None, footprint_scalar, lay_width,
 *                    lay_index|None, profile, threads, cancel|None, out) -> surface_trace's dict; out holds
 * surface_rasterize's height of those records. */
static PyObject *py_surface_trace_draw(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *cap, *d, *prec, *lface, *lbary, *fp, *icap, *cancel, *out;
    unsigned long long seed;
    double fps;
    Py_ssize_t lwidth;
    int profile, threads;
    skv_surf_params p;
    if (!PyArg_ParseTuple(args, "OOKOOOOdnOiiOO", &cap, &d, &seed, &prec, &lface, &lbary, &fp, &fps, &lwidth, &icap,
                          &profile, &threads, &cancel, &out))
        return NULL;
    if (read_record(prec, &p, sizeof p, "params (skv_surf_params)") < 0) return NULL;
    skv_surf_mesh *m = (skv_surf_mesh *)PyCapsule_GetPointer(cap, SURF_NAME);
    if (!m) return NULL;
    const skv_surf_layout_index *ix = NULL;
    if (icap != Py_None && !(ix = (const skv_surf_layout_index *)PyCapsule_GetPointer(icap, LAYIX_NAME))) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const double *pd = (const double *)take(&s, d, 'f', 8, 0, 3 * (Py_ssize_t)skv_surf_mesh_vertices(m), "d", 0, &err);
    skv_surf_layout lay = {0, NULL, NULL, NULL, fps, 0, NULL};
    volatile int *pc = NULL;
    float *ph = NULL;
    parse_target(&s, lface, lbary, fp, fps, lwidth, ix, cancel, out, &lay, &pc, &ph, &err);
    if (err) { release_all(&s); return NULL; }
    skv_surf_furrows *r = NULL;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_trace_draw(m, pd, (uint64_t)seed, &p, &lay, profile, threads, pc, &r, ph);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    return records_dict(r);
}

/* surface_layout_bary(uv, faces, width, height, periodic, faceid, out) */
static PyObject *py_surface_layout_bary(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *uv, *faces, *faceid, *out, *cancel = Py_None;
    int width, height, periodic;
    if (!PyArg_ParseTuple(args, "OOiipOO|O", &uv, &faces, &width, &height, &periodic, &faceid, &out, &cancel))
        return NULL;
    bufset s = {.n = 0};
    int err = 0;
    skv_mesh m;
    parse_mesh(uv, faces, width, height, periodic, &s, &m, &err);
    Py_ssize_t n = (Py_ssize_t)width * height;
    const int32_t *fid = (const int32_t *)take(&s, faceid, 'i', 4, 0, n, "faceid", 0, &err);
    float *po = (float *)take(&s, out, 'f', 4, 1, 3 * n, "out", 0, &err);
    volatile int *pc = cancel_ptr(&s, cancel, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_surf_layout_bary(m.nv, m.uv, m.nf, m.faces, width, height, periodic, fid, po, pc);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_surf(rc)) return NULL;
    Py_RETURN_NONE;
}

/* The pixel count of an H x W grid (-1 with the Python error set when a side is out of range). */
static Py_ssize_t grid_items(int height, int width, const char *name) {
    if (height < 0 || width < 0 || height > SKV_MAX_SIDE || width > SKV_MAX_SIDE) {
        PyErr_Format(PyExc_ValueError, "%s: grid %d x %d is out of range [0, %d]", name, height, width, SKV_MAX_SIDE);
        return -1;
    }
    return (Py_ssize_t)height * width;
}

/* neighbour_codes(img, height, width, out): img, out H x W uint8. */
static PyObject *py_neighbour_codes(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *img, *out;
    int height, width;
    if (!PyArg_ParseTuple(args, "OiiO", &img, &height, &width, &out)) return NULL;
    Py_ssize_t n = grid_items(height, width, "neighbour_codes");
    if (n < 0) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const uint8_t *pi = (const uint8_t *)take(&s, img, 'u', 1, 0, n, "img", 0, &err);
    uint8_t *po = (uint8_t *)take(&s, out, 'u', 1, 1, n, "out", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_neighbour_codes(pi, (int32_t)height, (int32_t)width, po);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

/* thin(img, height, width, lut, max_iter) -> rounds: img H x W uint8 in place, lut 4 x 256 uint8. */
static PyObject *py_thin(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *img, *lut;
    int height, width, max_iter;
    if (!PyArg_ParseTuple(args, "OiiOi", &img, &height, &width, &lut, &max_iter)) return NULL;
    Py_ssize_t n = grid_items(height, width, "thin");
    if (n < 0) return NULL;
    if (max_iter < 0) { PyErr_SetString(PyExc_ValueError, "thin: max_iter must be >= 0"); return NULL; }
    bufset s = {.n = 0};
    int err = 0;
    uint8_t *pi = (uint8_t *)take(&s, img, 'u', 1, 1, n, "img", 0, &err);
    const uint8_t *pl = (const uint8_t *)take(&s, lut, 'u', 1, 0, 4 * 256, "lut", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_thin(pi, (int32_t)height, (int32_t)width, pl, (int32_t)max_iter);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (rc < 0 && raise_rc(rc)) return NULL;
    return PyLong_FromLong(rc);
}

/* neighbour_labels(lab, at, height, width, hi, lo): lab H x W int32, at H x W uint8; hi, lo: one
 * int32 per on pixel of at. */
static PyObject *py_neighbour_labels(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *lab, *at, *hi, *lo;
    int height, width;
    if (!PyArg_ParseTuple(args, "OOiiOO", &lab, &at, &height, &width, &hi, &lo)) return NULL;
    Py_ssize_t n = grid_items(height, width, "neighbour_labels");
    if (n < 0) return NULL;
    Py_ssize_t m = buf_items(hi, 'i', 4, "hi");
    if (m < 0) return NULL;
    bufset s = {.n = 0};
    int err = 0;
    const int32_t *pl = (const int32_t *)take(&s, lab, 'i', 4, 0, n, "lab", 0, &err);
    const uint8_t *pa = (const uint8_t *)take(&s, at, 'u', 1, 0, n, "at", 0, &err);
    int32_t *ph = (int32_t *)take(&s, hi, 'i', 4, 1, m, "hi", 0, &err);
    int32_t *po = (int32_t *)take(&s, lo, 'i', 4, 1, m, "lo", 0, &err);
    if (err) { release_all(&s); return NULL; }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_neighbour_labels(pl, pa, (int32_t)height, (int32_t)width, ph, po, (size_t)m);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (rc == SKV_EINVAL) {
        PyErr_SetString(PyExc_ValueError, "neighbour_labels: hi and lo must have one entry per on pixel of at");
        return NULL;
    }
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

/* correlate_axis(img, height, width, axis, w, sym, out): img, out H x W float64; w 2 r + 1 float64. */
static PyObject *py_correlate_axis(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *img, *w, *out;
    int height, width, axis, sym;
    if (!PyArg_ParseTuple(args, "OiiiOiO", &img, &height, &width, &axis, &w, &sym, &out)) return NULL;
    Py_ssize_t n = grid_items(height, width, "correlate_axis");
    if (n < 0) return NULL;
    if (axis != 0 && axis != 1) { PyErr_SetString(PyExc_ValueError, "correlate_axis: axis must be 0 or 1"); return NULL; }
    Py_ssize_t nw = buf_items(w, 'f', 8, "w");
    if (nw < 0) return NULL;
    if (nw % 2 == 0 || nw > 2 * (Py_ssize_t)SKV_MAX_SIDE + 1) {
        PyErr_Format(PyExc_ValueError, "correlate_axis: %zd weights; expected an odd number", nw);
        return NULL;
    }
    if (img == out) { PyErr_SetString(PyExc_ValueError, "correlate_axis: out must not be img"); return NULL; }
    bufset s = {.n = 0};
    int err = 0;
    const double *pi = (const double *)take(&s, img, 'f', 8, 0, n, "img", 0, &err);
    const double *pw = (const double *)take(&s, w, 'f', 8, 0, nw, "w", 0, &err);
    double *po = (double *)take(&s, out, 'f', 8, 1, n, "out", 0, &err);
    if (err) { release_all(&s); return NULL; }
    if (n > 0 && (const void *)po < (const void *)(pi + n) && (const void *)pi < (const void *)(po + n)) {
        release_all(&s);
        PyErr_SetString(PyExc_ValueError, "correlate_axis: out must not overlap img");
        return NULL;
    }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = skv_correlate_axis(pi, (int32_t)height, (int32_t)width, axis, pw, (int32_t)(nw / 2), sym, po);
    Py_END_ALLOW_THREADS
    release_all(&s);
    if (raise_rc(rc)) return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"abi_version", py_abi_version, METH_NOARGS, "ABI version of the C core."},
    {"face_ids", py_face_ids, METH_VARARGS,
     "face_ids(uv, faces, width, height, periodic, out_faceid): painter's-order face-id image."},
    {"locator", py_locator, METH_VARARGS,
     "locator(uv, faces, width, height, periodic) -> capsule: point-location structure of a projected mesh."},
    {"locator_face_ids", py_locator_face_ids, METH_VARARGS, "locator_face_ids(locator, out_faceid)."},
    {"rasterize", py_rasterize, METH_VARARGS,
     "rasterize(locator, faceid, compute_faceid, params, h0, fields, threads=1) -> stats: "
     "steps 1-8 of thesis sec. 3.3; fields = ((dir, mag, face_scale, seed, img, ids, mark, seeds), ...)."},
    {"min_merge", py_min_merge, METH_VARARGS, "min_merge(h, img): h = min(h, img) in place."},
    {"gather_texels", py_gather_texels, METH_VARARGS,
     "gather_texels(img, k, dst, src): texel dst[j] of img (texels of k float32) = texel src[j], in order."},
    {"apply_noise", py_apply_noise, METH_VARARGS, "apply_noise(h0, out, faceid, k_noise, seed, threads=1): step 9."},
    {"min_noise", py_min_noise, METH_VARARGS,
     "min_noise(ha, hb, h0, out, faceid, k_noise, seed, threads=1): h0 = minimum(ha, hb), out = its step 9; "
     "returns the count of h0 below 1."},
    {"interpolate_vertices", py_interpolate_vertices, METH_VARARGS,
     "interpolate_vertices(uv, faces, W, H, periodic, faceid, values, k, out): per-vertex values at texel centres"},
    {"gutter_sources", py_gutter_sources, METH_VARARGS,
     "gutter_sources(W, H, faceid, radius, src[, cancel]): nearest inside texel of each outside one within radius"},
    {"frame_normals", py_frame_normals, METH_VARARGS,
     "frame_normals(uv, faces, W, H, periodic, faceid, frames, in, out[, threads]): texture-frame normals to object space"},
    {"base_normals", py_base_normals, METH_VARARGS,
     "base_normals(uv, faces, width, height, periodic, faceid, normals, out): unperturbed n(s, t), sec. 4.1."},
    {"perturb_normals", py_perturb_normals, METH_VARARGS,
     "perturb_normals(width, height, periodic, faceid, base, h, k_s, k_t, out_world, out_tangent, threads=1): "
     "eq. 4.10."},
    {"surface_mesh", py_surface_mesh, METH_VARARGS, "surface_mesh(V, F) -> capsule: adjacency and face frames."},
    {"surface_adjacency", py_surface_adjacency, METH_VARARGS, "surface_adjacency(mesh, out): (nf, 3) int32."},
    {"surface_check", py_surface_check, METH_VARARGS, "surface_check(mesh|None, params) -> core code (0: ok)."},
    {"surface_search_work", py_surface_search_work, METH_VARARGS,
     "surface_search_work(mesh, params) -> the core's estimate of a trace's face reads (SKV_SURF_MAX_SEARCH_WORK)."},
    {"surface_trace", py_surface_trace, METH_VARARGS,
     "surface_trace(mesh, d, seed, params, cancel|None) -> dict of record buffers and stats."},
    {"surface_trace_draw", py_surface_trace_draw, METH_VARARGS,
     "surface_trace_draw(mesh, d, seed, params, lay_face, lay_bary, footprint|None, footprint_scalar, lay_width, "
     "lay_index|None, profile, threads, cancel|None, out) -> surface_trace's dict; out: their height."},
    {"surface_rasterize", py_surface_rasterize, METH_VARARGS,
     "surface_rasterize(mesh, start, face, pos, width, depth, lay_face, lay_bary, footprint|None, footprint_scalar, "
     "lay_width, lay_index|None, "
     "profile, threads, cancel|None, out)."},
    {"surface_layout_index", py_surface_layout_index, METH_VARARGS,
     "surface_layout_index(mesh, lay_face, lay_bary, footprint|None, footprint_scalar, width, cancel=None) -> "
     "capsule: the layout's texels per face, for surface_rasterize."},
    {"surface_layout_bary", py_surface_layout_bary, METH_VARARGS,
     "surface_layout_bary(uv, faces, width, height, periodic, faceid, out): texel-centre barycentrics."},
    {"neighbour_codes", py_neighbour_codes, METH_VARARGS,
     "neighbour_codes(img, height, width, out): 8-neighbourhood codes of a uint8 image (skeleton.h)."},
    {"thin", py_thin, METH_VARARGS,
     "thin(img, height, width, lut, max_iter) -> rounds: parallel thinning of a uint8 image in place "
     "with 4 x 256 deletion tables (skeleton.h)."},
    {"neighbour_labels", py_neighbour_labels, METH_VARARGS,
     "neighbour_labels(lab, at, height, width, hi, lo): largest and smallest positive label around each "
     "on pixel of at (skeleton.h)."},
    {"correlate_axis", py_correlate_axis, METH_VARARGS,
     "correlate_axis(img, height, width, axis, w, sym, out): correlation of a float64 image with 2 r + 1 "
     "weights along one axis, edge values extended (gauss.h)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "_furrows", "skinviz C furrow rasterizer", -1, methods, NULL, NULL, NULL, NULL};

/* The layouts of the parameter records (name -> (offset, size)): the Python record types are
 * checked against them. */
static int layout_put(PyObject *d, const char *name, size_t offset, size_t size) {
    PyObject *v = Py_BuildValue("(nn)", (Py_ssize_t)offset, (Py_ssize_t)size);
    int rc = v ? PyDict_SetItemString(d, name, v) : -1;
    Py_XDECREF(v);
    return rc;
}
#define SKV_FIELD(type, name) \
    if (layout_put(d, #name, offsetof(type, name), sizeof(((type *)0)->name)) < 0) goto fail

static PyObject *params_layout(void) {
    PyObject *d = PyDict_New();
    if (!d) return NULL;
    SKV_FIELD(skv_params, angle0); SKV_FIELD(skv_params, angle1); SKV_FIELD(skv_params, length0);
    SKV_FIELD(skv_params, length1); SKV_FIELD(skv_params, density0); SKV_FIELD(skv_params, density1);
    SKV_FIELD(skv_params, width0); SKV_FIELD(skv_params, width1); SKV_FIELD(skv_params, depth0);
    SKV_FIELD(skv_params, depth1); SKV_FIELD(skv_params, depth2); SKV_FIELD(skv_params, limit0);
    SKV_FIELD(skv_params, limit1); SKV_FIELD(skv_params, len_scale); SKV_FIELD(skv_params, width_scale);
    SKV_FIELD(skv_params, depth_scale); SKV_FIELD(skv_params, min_width); SKV_FIELD(skv_params, angle_dist);
    SKV_FIELD(skv_params, order); SKV_FIELD(skv_params, profile); SKV_FIELD(skv_params, compensate);
    SKV_FIELD(skv_params, centroids); SKV_FIELD(skv_params, pixels); SKV_FIELD(skv_params, max_segments);
    return d;
fail:
    Py_DECREF(d);
    return NULL;
}

static PyObject *surf_params_layout(void) {
    PyObject *d = PyDict_New();
    if (!d) return NULL;
    SKV_FIELD(skv_surf_params, angle0); SKV_FIELD(skv_surf_params, angle1); SKV_FIELD(skv_surf_params, length0);
    SKV_FIELD(skv_surf_params, length1); SKV_FIELD(skv_surf_params, density0);
    SKV_FIELD(skv_surf_params, density1); SKV_FIELD(skv_surf_params, width0); SKV_FIELD(skv_surf_params, width1);
    SKV_FIELD(skv_surf_params, depth0); SKV_FIELD(skv_surf_params, depth1); SKV_FIELD(skv_surf_params, depth2);
    SKV_FIELD(skv_surf_params, limit0); SKV_FIELD(skv_surf_params, limit1);
    SKV_FIELD(skv_surf_params, seed_density); SKV_FIELD(skv_surf_params, max_turn);
    SKV_FIELD(skv_surf_params, angle_dist);
    SKV_FIELD(skv_surf_params, substeps); SKV_FIELD(skv_surf_params, centroids);
    SKV_FIELD(skv_surf_params, max_steps);
    return d;
fail:
    Py_DECREF(d);
    return NULL;
}
#undef SKV_FIELD

PyMODINIT_FUNC PyInit__furrows(void) {
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    Cancelled = PyErr_NewException("skinviz.wrinkles._furrows.Cancelled", NULL, NULL);
    if (!Cancelled || PyModule_AddObjectRef(m, "Cancelled", Cancelled) < 0) {
        Py_XDECREF(Cancelled);
        Py_DECREF(m);
        return NULL;
    }
    /* the C enums, so that Python's names can be checked against them (tests/test_furrows.py) */
    PyObject *layout = params_layout(), *surf_layout = surf_params_layout();
    /* the drawing's merge rule (surface.h), for the tests' reference of the rasteriser */
    PyObject *merge = Py_BuildValue("(ddi)", SKV_SURF_MERGE_FRAC, SKV_SURF_MERGE_WTOL, SKV_SURF_MERGE_RUN);
    int bad = !layout || !surf_layout || !merge || PyModule_AddObjectRef(m, "PARAMS_LAYOUT", layout) < 0 ||
              PyModule_AddObjectRef(m, "SURF_PARAMS_LAYOUT", surf_layout) < 0 ||
              PyModule_AddObjectRef(m, "SURF_MERGE", merge) < 0;
    Py_XDECREF(layout);
    Py_XDECREF(surf_layout);
    Py_XDECREF(merge);
    if (bad ||
        PyModule_AddIntConstant(m, "SURF_PARAMS_SIZE", (long)sizeof(skv_surf_params)) < 0 ||
        PyModule_AddIntConstant(m, "PARAMS_SIZE", (long)sizeof(skv_params)) < 0 ||
        PyModule_AddIntConstant(m, "ANGLE_UNIFORM", SKV_ANGLE_UNIFORM) < 0 ||
        PyModule_AddIntConstant(m, "ANGLE_UNIFORM_FULL", SKV_ANGLE_UNIFORM_FULL) < 0 ||
        PyModule_AddIntConstant(m, "ANGLE_NORMAL", SKV_ANGLE_NORMAL) < 0 ||
        PyModule_AddIntConstant(m, "ANGLE_SIGN", SKV_ANGLE_SIGN) < 0 ||
        PyModule_AddIntConstant(m, "ORDER_RASTER", SKV_ORDER_RASTER) < 0 ||
        PyModule_AddIntConstant(m, "ORDER_SHUFFLED", SKV_ORDER_SHUFFLED) < 0 ||
        PyModule_AddIntConstant(m, "PROFILE_FLAT", SKV_PROFILE_FLAT) < 0 ||
        PyModule_AddIntConstant(m, "PROFILE_V", SKV_PROFILE_V) < 0 ||
        PyModule_AddIntConstant(m, "PROFILE_ROUND", SKV_PROFILE_ROUND) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
