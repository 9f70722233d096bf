/* Copyright 2026 salsa_ros developers */
/* SPDX-License-Identifier: Apache-2.0 */
/* The compiled one-row step of salsa_ros.runtime.kernel.Kernel (optional; the numpy kernel is the reference).
 *
 * Kernel._evaluate_one spends its ~60 us in about 45 numpy calls on a problem of a few thousand
 * multiply-adds; this does the same arithmetic in one call: the dynamics MLP, A_t = 2 tanh(N(s)),
 * M = I + A_t, the encoder, z' = M z, the decoder, the clipped action, and with diagnostics the action
 * Jacobian J_t = d a_t / d a_{t-1}, its spectral radius before and after clipping, and the manifold gap.
 * The eigenvalues come from the LAPACK dgeev numpy itself uses: called directly when the caller passes its
 * address (found by salsa_ros.runtime.stability.lapack), as numpy's eigvals gufunc calls it (M copied to
 * column order, no vectors, the workspace of a size query), else through that gufunc; so they agree with
 * the numpy kernel to rounding in M alone. The ordering (descending modulus, stable) and the radii are
 * computed here.
 *
 * Only the Python C API is used (no numpy headers): arrays come in through the buffer protocol, so
 * the module builds wherever Python.h is (pip install -e ., colcon) with no build-time numpy.
 * The caller (kernel.py) allocates the outputs, checks shapes and dtypes, and falls back to numpy
 * whenever step() returns nonzero.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The multiply-add loops get AVX2/AVX-512 clones picked at load time (GCC ifunc); others: the baseline. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && __GNUC__ >= 11
#define SALSA_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define SALSA_CLONES
#endif

enum { RELU_MAXIMUM = 0, RELU_MASK = 1 };  /* np.maximum(x, 0) keeps NaN; the Jacobian path's mask zeroes it */

typedef struct {
    Py_ssize_t din, dout;
    double *wt;  /* W^T, (din, dout) row-major */
    double *b;   /* (dout,) */
} Layer;

typedef struct {
    Py_ssize_t n;
    Layer *l;
    Py_ssize_t maxw;  /* widest input or output */
    Py_ssize_t sumw;  /* sum of the outputs' widths */
} Net;

/* dgeev_(jobvl, jobvr, n, a, lda, wr, wi, vl, ldvl, vr, ldvr, work, lwork, info, len(jobvl), len(jobvr));
 * the integers are 4 or 8 bytes (LP64 or ILP64 LAPACK), passed by pointer. */
typedef void (*dgeev_t)(const char *, const char *, const void *, double *, const void *, double *, double *,
                        double *, const void *, double *, const void *, double *, const void *, void *, size_t,
                        size_t);

typedef struct {
    PyObject_HEAD
    Net dyn, enc, dec;
    dgeev_t dgeev;        /* NULL: eigenvalues through the gufunc */
    int int_size;         /* bytes of LAPACK's integer */
    Py_ssize_t lwork;     /* dgeev's optimal workspace for n = h */
    double *geev;         /* M in column order, wr, wi, work */
    Layer *dect;          /* the decoder's layers transposed, W (dout, din) row-major, for back-propagation */
    Py_ssize_t *idx;      /* layer_rows' nonzero-input indices */
    Py_ssize_t h, m, n;
    double *low, *half, *to_unit, *off, *inv_scale;
    double *work;
    Py_buffer mbuf, jbuf; /* scratch M (h, h) and [J_raw; J] (2, m, m) numpy arrays, read by the eigvals gufunc */
    PyObject *marr, *jarr, *eigvals, *kwnames, *sig;
    int busy;             /* set during step(): a second thread falls back to numpy rather than share scratch */
} Plan;

/* y[r] = x[r] @ W^T (+ b on row 0) for rows r < nrows of stride `stride`. The nonzero inputs (about half,
 * after a ReLU) are gathered into idx first and taken four at a time, so each pass over y does four
 * multiply-adds per load and store of y. */
SALSA_CLONES
static void layer_rows(const Layer *L, const double *x, double *y, Py_ssize_t nrows, Py_ssize_t stride,
                       Py_ssize_t *idx)
{
    const Py_ssize_t din = L->din, dout = L->dout;
    const double *wt = L->wt;
    for (Py_ssize_t r = 0; r < nrows; r++) {
        const double *xr = x + r * stride;
        double *restrict yr = y + r * stride;
        if (r == 0 && L->b)
            memcpy(yr, L->b, (size_t)dout * sizeof(double));
        else
            memset(yr, 0, (size_t)dout * sizeof(double));
        Py_ssize_t nz = 0;
        for (Py_ssize_t i = 0; i < din; i++)
            if (xr[i] != 0.0)
                idx[nz++] = i;
        Py_ssize_t q = 0;
        for (; q + 4 <= nz; q += 4) {
            const double a0 = xr[idx[q]], a1 = xr[idx[q + 1]], a2 = xr[idx[q + 2]], a3 = xr[idx[q + 3]];
            const double *restrict w0 = wt + idx[q] * dout, *restrict w1 = wt + idx[q + 1] * dout;
            const double *restrict w2 = wt + idx[q + 2] * dout, *restrict w3 = wt + idx[q + 3] * dout;
            for (Py_ssize_t j = 0; j < dout; j++)
                yr[j] += (a0 * w0[j] + a1 * w1[j]) + (a2 * w2[j] + a3 * w3[j]);
        }
        for (; q < nz; q++) {
            const double a = xr[idx[q]];
            const double *restrict w = wt + idx[q] * dout;
            for (Py_ssize_t j = 0; j < dout; j++)
                yr[j] += a * w[j];
        }
    }
}

/* Forward pass of a ReLU MLP with a linear last layer; out gets the last layer's output.
 * With `acts` (sumw doubles), each hidden layer's post-ReLU output is kept there for back-propagation. */
static void mlp(const Net *net, const double *x, double *out, double *tmp, int relu, double *acts, Py_ssize_t *idx)
{
    const double *in = x;
    double *bufs[2] = {tmp, tmp + net->maxw};
    for (Py_ssize_t k = 0; k < net->n; k++) {
        const Layer *L = &net->l[k];
        double *y = (k == net->n - 1) ? out : (acts ? acts : bufs[k & 1]);
        layer_rows(L, in, y, 1, 0, idx);
        if (k < net->n - 1) {
            for (Py_ssize_t j = 0; j < L->dout; j++) {
                const double v = y[j];
                if (!(v > 0.0) && (relu == RELU_MASK || v == v))
                    y[j] = 0.0;
            }
            if (acts)
                acts += L->dout;
        }
        in = y;
    }
}

/* Output (row 0) and Jacobian rows d out / d x_k (rows 1..d_in, started at the identity), forward mode,
 * as Kernel's _mlp_jac_one: one mask (pre-activation > 0) applied to every row. X: (1 + d_in) rows of
 * stride maxw, in tmp; returns the pointer to the final rows. */
static double *mlp_jac(const Net *net, const double *x, double *tmp, Py_ssize_t *idx)
{
    const Py_ssize_t rows = 1 + net->l[0].din, s = net->maxw;
    double *X = tmp, *Y = tmp + rows * s;
    memset(X, 0, (size_t)(rows * s) * sizeof(double));
    memcpy(X, x, (size_t)net->l[0].din * sizeof(double));
    for (Py_ssize_t k = 0; k < net->l[0].din; k++)
        X[(1 + k) * s + k] = 1.0;
    for (Py_ssize_t k = 0; k < net->n; k++) {
        const Layer *L = &net->l[k];
        layer_rows(L, X, Y, rows, s, idx);
        if (k < net->n - 1) {
            for (Py_ssize_t j = 0; j < L->dout; j++) {
                if (!(Y[j] > 0.0))
                    for (Py_ssize_t r = 0; r < rows; r++)
                        Y[r * s + j] = 0.0;
            }
        }
        double *t = X;
        X = Y;
        Y = t;
    }
    return X;
}

static void free_net(Net *net)
{
    if (net->l) {
        for (Py_ssize_t k = 0; k < net->n; k++) {
            free(net->l[k].wt);
            free(net->l[k].b);
        }
        free(net->l);
    }
    net->l = NULL;
    net->n = 0;
}

/* Copy `buf` into a fresh malloc'd double array of `count` entries, or set an error. */
static double *copy_doubles(PyObject *obj, Py_ssize_t count, const char *what)
{
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return NULL;
    double *out = NULL;
    if (v.itemsize != 8 || !v.format || strcmp(v.format, "d") != 0 || v.len != count * 8) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd contiguous float64 values", what, count);
    } else if ((out = malloc((size_t)(count > 0 ? count : 1) * sizeof(double))) == NULL) {
        PyErr_NoMemory();
    } else {
        memcpy(out, v.buf, (size_t)count * sizeof(double));
    }
    PyBuffer_Release(&v);
    return out;
}

/* A list of (W^T (din, dout), b (dout,), din, dout) tuples -> Net. */
static int parse_net(PyObject *seq, Net *net, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast)
        return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    net->n = 0;
    net->maxw = 0;
    net->sumw = 0;
    net->l = calloc((size_t)(n > 0 ? n : 1), sizeof(Layer));
    if (!net->l || n < 1) {
        Py_DECREF(fast);
        if (n < 1)
            PyErr_Format(PyExc_ValueError, "%s: no layers", what);
        else
            PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *wt, *b;
        Py_ssize_t din, dout;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(fast, k), "OOnn", &wt, &b, &din, &dout))
            goto fail;
        if (din < 1 || dout < 1 || (k > 0 && din != net->l[k - 1].dout)) {
            PyErr_Format(PyExc_ValueError, "%s: layer %zd has shape (%zd, %zd)", what, k, din, dout);
            goto fail;
        }
        net->n = k + 1;
        net->l[k].din = din;
        net->l[k].dout = dout;
        if (!(net->l[k].wt = copy_doubles(wt, din * dout, what)) || !(net->l[k].b = copy_doubles(b, dout, what)))
            goto fail;
        net->maxw = din > net->maxw ? din : net->maxw;
        net->maxw = dout > net->maxw ? dout : net->maxw;
        net->sumw += dout;
    }
    Py_DECREF(fast);
    return 0;
fail:
    Py_DECREF(fast);
    return -1;
}

static void Plan_dealloc(Plan *self)
{
    free_net(&self->dyn);
    free_net(&self->enc);
    free_net(&self->dec);
    if (self->dect)
        for (Py_ssize_t k = 0; k < self->dec.n; k++)
            free(self->dect[k].wt);
    free(self->dect);
    free(self->idx);
    free(self->low);
    free(self->half);
    free(self->to_unit);
    free(self->off);
    free(self->inv_scale);
    free(self->work);
    free(self->geev);
    if (self->marr)
        PyBuffer_Release(&self->mbuf);
    if (self->jarr)
        PyBuffer_Release(&self->jbuf);
    Py_XDECREF(self->marr);
    Py_XDECREF(self->jarr);
    Py_XDECREF(self->eigvals);
    Py_XDECREF(self->kwnames);
    Py_XDECREF(self->sig);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int writable_scratch(PyObject *arr, Py_buffer *view, Py_ssize_t count, const char *what)
{
    if (PyObject_GetBuffer(arr, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0)
        return -1;
    if (view->itemsize != 8 || strcmp(view->format, "d") != 0 || view->len != count * 8) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "%s: expected %zd writable contiguous float64 values", what, count);
        return -1;
    }
    return 0;
}

static void geev_call(Plan *self, Py_ssize_t n, double *a, double *wr, double *wi, double *work, Py_ssize_t lwork,
                      long long *info_out)
{
    double dummy = 0.0;
    if (self->int_size == 8) {
        long long nn = n, one = 1, lw = lwork, info = 0;
        self->dgeev("N", "N", &nn, a, &nn, wr, wi, &dummy, &one, &dummy, &one, work, &lw, &info, 1, 1);
        *info_out = info;
    } else {
        int nn = (int)n, one = 1, lw = (int)lwork, info = 0;
        self->dgeev("N", "N", &nn, a, &nn, wr, wi, &dummy, &one, &dummy, &one, work, &lw, &info, 1, 1);
        *info_out = info;
    }
}

/* Plan(dyn, enc, dec, h, m, n, low, high, obs_offset, inv_obs_scale, M, J2, eigvals[, dgeev address, int size]) */
static int Plan_init(Plan *self, PyObject *args, PyObject *kwds)
{
    PyObject *dyn, *enc, *dec, *low, *high, *off, *inv, *marr, *jarr, *eigvals;
    Py_ssize_t h, m, n;
    unsigned long long geev_addr = 0;
    int int_size = 0;
    if (!PyArg_ParseTuple(args, "OOOnnnOOOOOOO|Ki", &dyn, &enc, &dec, &h, &m, &n, &low, &high, &off, &inv, &marr,
                          &jarr, &eigvals, &geev_addr, &int_size))
        return -1;
    if (self->work) {
        PyErr_SetString(PyExc_RuntimeError, "Plan is already initialised");
        return -1;
    }
    if (h < 1 || m < 1 || n < 1) {
        PyErr_SetString(PyExc_ValueError, "h, m and n must be >= 1");
        return -1;
    }
    self->h = h;
    self->m = m;
    self->n = n;
    if (parse_net(dyn, &self->dyn, "dyn") < 0 || parse_net(enc, &self->enc, "enc") < 0 ||
        parse_net(dec, &self->dec, "dec") < 0)
        return -1;
    if (self->dyn.l[0].din != n || self->dyn.l[self->dyn.n - 1].dout != h * h || self->enc.l[0].din != m ||
        self->enc.l[self->enc.n - 1].dout != h || self->dec.l[0].din != h || self->dec.l[self->dec.n - 1].dout != m) {
        PyErr_SetString(PyExc_ValueError, "network shapes do not match (n -> h*h, m -> h, h -> m)");
        return -1;
    }
    if (!(self->dect = calloc((size_t)self->dec.n, sizeof(Layer)))) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t k = 0; k < self->dec.n; k++) {
        const Layer *L = &self->dec.l[k];
        Layer *T = &self->dect[k];
        if (!(T->wt = malloc((size_t)(L->din * L->dout) * sizeof(double)))) {
            PyErr_NoMemory();
            return -1;
        }
        T->din = L->dout;
        T->dout = L->din;
        T->b = NULL;
        for (Py_ssize_t i = 0; i < L->din; i++)
            for (Py_ssize_t j = 0; j < L->dout; j++)
                T->wt[j * L->din + i] = L->wt[i * L->dout + j];
    }
    Py_ssize_t widest = self->dyn.maxw > self->enc.maxw ? self->dyn.maxw : self->enc.maxw;
    widest = widest > self->dec.maxw ? widest : self->dec.maxw;
    if (!(self->idx = malloc((size_t)widest * sizeof(Py_ssize_t)))) {
        PyErr_NoMemory();
        return -1;
    }
    double *hi = NULL;
    if (!(self->low = copy_doubles(low, m, "low")) || !(hi = copy_doubles(high, m, "high")) ||
        !(self->off = copy_doubles(off, n, "obs_offset")) || !(self->inv_scale = copy_doubles(inv, n, "inv_obs_scale"))) {
        free(hi);
        return -1;
    }
    self->half = malloc((size_t)m * sizeof(double));
    self->to_unit = malloc((size_t)m * sizeof(double));
    if (!self->half || !self->to_unit) {
        free(hi);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < m; i++) {  /* as Kernel.__init__ computes them */
        self->half[i] = 0.5 * (hi[i] - self->low[i]);
        self->to_unit[i] = 2.0 / (hi[i] - self->low[i]);
    }
    free(hi);
    /* work, as step() lays it out: x, the ping-pong vectors, the encoder's Jacobian rows (forward mode), the
     * decoder's activations, its Jacobian (m, h), u, the eigenvalues, g, the Jacobians' eigenvalues, moduli */
    Py_ssize_t w = self->dyn.maxw + 2 * self->dyn.maxw + 2 * self->dec.maxw + 2 * self->enc.maxw;
    w += 2 * (1 + m) * self->enc.maxw + self->dec.sumw + m * h + m + 2 * h + h + 4 * m + h;
    if (!(self->work = calloc((size_t)w, sizeof(double)))) {
        PyErr_NoMemory();
        return -1;
    }
    if (writable_scratch(marr, &self->mbuf, h * h, "M") < 0)
        return -1;
    Py_INCREF(marr);
    self->marr = marr;
    if (writable_scratch(jarr, &self->jbuf, 2 * m * m, "J2") < 0)
        return -1;
    Py_INCREF(jarr);
    self->jarr = jarr;
    Py_INCREF(eigvals);
    self->eigvals = eigvals;
    if (!(self->sig = PyUnicode_FromString("d->D")) || !(self->kwnames = Py_BuildValue("(s)", "signature")))
        return -1;
    if (geev_addr && (int_size == 4 || int_size == 8)) {  /* direct dgeev: query the workspace as numpy does */
        self->dgeev = (dgeev_t)(uintptr_t)geev_addr;
        self->int_size = int_size;
        double query = 0.0, wr = 0.0, wi = 0.0;
        long long info = 0;
        double *qa = calloc((size_t)(h * h), sizeof(double));
        if (!qa) {
            PyErr_NoMemory();
            return -1;
        }
        geev_call(self, h, qa, &wr, &wi, &query, -1, &info);
        free(qa);
        self->lwork = info == 0 && query >= 1.0 ? (Py_ssize_t)query : 4 * h;
        if (!(self->geev = malloc((size_t)(h * h + 2 * h + self->lwork) * sizeof(double)))) {
            PyErr_NoMemory();
            return -1;
        }
    }
    return 0;
}

/* Eigenvalues of the row-major h x h matrix M into eig (2h doubles, re/im pairs), by the direct dgeev.
 * Returns 0, or 1 where M is not finite or dgeev reports an error (the caller's numpy path handles it). */
static int direct_eigvals(Plan *self, const double *M, double *eig)
{
    const Py_ssize_t h = self->h;
    double *a = self->geev, *wr = a + h * h, *wi = wr + h, *work = wi + h;
    for (Py_ssize_t i = 0; i < h; i++)
        for (Py_ssize_t j = 0; j < h; j++) {
            const double v = M[i * h + j];
            if (!isfinite(v))
                return 1;
            a[j * h + i] = v;  /* column order, as numpy's linearize_matrix copies it */
        }
    long long info = 0;
    geev_call(self, h, a, wr, wi, work, self->lwork, &info);
    if (info != 0)
        return 1;
    for (Py_ssize_t i = 0; i < h; i++) {
        eig[2 * i] = wr[i];
        eig[2 * i + 1] = wi[i];
    }
    return 0;
}

/* eigvals(arr, signature="d->D") through numpy's gufunc; its complex result copied into out (2 * count doubles).
 * Returns 0, or -1 with a Python error set. */
static int call_eigvals(Plan *self, PyObject *arr, double *out, Py_ssize_t count)
{
    PyObject *argv[2] = {arr, self->sig};
    PyObject *res = PyObject_Vectorcall(self->eigvals, argv, 1, self->kwnames);
    if (!res)
        return -1;
    Py_buffer v;
    int rc = PyObject_GetBuffer(res, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT);
    if (rc == 0) {
        if (v.len != count * 16 || strcmp(v.format, "Zd") != 0) {
            PyErr_SetString(PyExc_ValueError, "eigvals returned an unexpected array");
            rc = -1;
        } else {
            memcpy(out, v.buf, (size_t)count * 16);
        }
        PyBuffer_Release(&v);
    }
    Py_DECREF(res);
    return rc;
}

static int out_buffer(PyObject *obj, Py_buffer *v, Py_ssize_t count, const char *fmt, Py_ssize_t isz)
{
    if (PyObject_GetBuffer(obj, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0)
        return -1;
    if (v->itemsize != isz || strcmp(v->format, fmt) != 0 || v->len != count * isz) {
        PyBuffer_Release(v);
        PyErr_SetString(PyExc_ValueError, "output buffer of the wrong size or type");
        return -1;
    }
    return 0;
}

static int in_buffer(PyObject *obj, Py_buffer *v, Py_ssize_t count)
{
    if (PyObject_GetBuffer(obj, v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return -1;
    if (v->itemsize != 8 || strcmp(v->format, "d") != 0 || v->len != count * 8) {
        PyBuffer_Release(v);
        PyErr_SetString(PyExc_ValueError, "input of the wrong size or type (float64 expected)");
        return -1;
    }
    return 0;
}

/* The largest modulus of the eigenvalues of an m x m block (m > 1), from the gufunc's output. */
static double max_modulus(const double *e, Py_ssize_t m)
{
    double r = 0.0;
    for (Py_ssize_t i = 0; i < m; i++) {
        const double a = hypot(e[2 * i], e[2 * i + 1]);
        if (a > r || a != a)
            r = a;
        if (r != r)
            return r;
    }
    return r;
}

static int all_finite(const double *x, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return 0;
    return 1;
}

/* A_t = 2 tanh(N((s - offset) / scale)) into A (h*h). */
static void dynamics_into(Plan *self, const double *obs, double *A, double *x, double *tmp)
{
    for (Py_ssize_t i = 0; i < self->n; i++)
        x[i] = (obs[i] - self->off[i]) * self->inv_scale[i];
    mlp(&self->dyn, x, A, tmp, RELU_MAXIMUM, NULL, self->idx);
    for (Py_ssize_t i = 0; i < self->h * self->h; i++)
        A[i] = 2.0 * tanh(A[i]);
}

/* dynamics(obs, out) -> 0 (A_t written to out, h*h float64), 2 (busy), 3 (obs not finite: nothing written). */
static PyObject *Plan_dynamics(Plan *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "dynamics(obs, out)");
        return NULL;
    }
    if (!self->work) {
        PyErr_SetString(PyExc_RuntimeError, "Plan is not initialised");
        return NULL;
    }
    if (self->busy)
        return PyLong_FromLong(2);
    Py_buffer vo, vout;
    if (in_buffer(args[0], &vo, self->n) < 0)
        return NULL;
    if (out_buffer(args[1], &vout, self->h * self->h, "d", 8) < 0) {
        PyBuffer_Release(&vo);
        return NULL;
    }
    long status = 3;
    if (all_finite(vo.buf, self->n)) {
        dynamics_into(self, vo.buf, vout.buf, self->work, self->work + self->dyn.maxw);
        status = 0;
    }
    PyBuffer_Release(&vo);
    PyBuffer_Release(&vout);
    return PyLong_FromLong(status);
}

/* step(obs, prev, mode, out, eig) -> 0 (done), 1 (a radius came out NaN: the caller's numpy path raises as
 * before), 2 (busy: another thread is in step on this plan; the caller uses numpy), 3 (obs or prev not
 * finite: nothing computed). mode 0: the action only (A, z, z', raw, action; eig may be None); 1: and the
 * eigenvalues and radii; 2: and the action diagnostics.
 * out: float64, layout A (h*h) z (h) z' (h) raw (m) action (m) J (m*m) then rho, rho_a, max_imag, jac_rho,
 * gap, raw_rho; eig: complex128 (h), sorted by descending modulus (stable). */
static PyObject *Plan_step(Plan *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "step(obs, prev, mode, out, eig)");
        return NULL;
    }
    if (!self->work) {
        PyErr_SetString(PyExc_RuntimeError, "Plan is not initialised");
        return NULL;
    }
    if (self->busy)
        return PyLong_FromLong(2);
    const long mode = PyLong_AsLong(args[2]);
    if (mode == -1 && PyErr_Occurred())
        return NULL;
    if (mode < 0 || mode > 2) {
        PyErr_SetString(PyExc_ValueError, "mode must be 0, 1 or 2");
        return NULL;
    }
    const int diag = mode == 2;
    const Py_ssize_t h = self->h, m = self->m, n = self->n, hh = h * h;
    Py_buffer vo, vp, vout, veig;
    veig.obj = NULL;
    if (in_buffer(args[0], &vo, n) < 0)
        return NULL;
    if (in_buffer(args[1], &vp, m) < 0) {
        PyBuffer_Release(&vo);
        return NULL;
    }
    if (out_buffer(args[3], &vout, hh + 2 * h + 2 * m + m * m + 6, "d", 8) < 0) {
        PyBuffer_Release(&vo);
        PyBuffer_Release(&vp);
        return NULL;
    }
    if (mode > 0 && out_buffer(args[4], &veig, h, "Zd", 16) < 0) {
        PyBuffer_Release(&vo);
        PyBuffer_Release(&vp);
        PyBuffer_Release(&vout);
        return NULL;
    }
    long status = 0;
    const double *obs = vo.buf, *prev = vp.buf;
    if (!all_finite(obs, n) || !all_finite(prev, m)) {
        status = 3;
        goto done;
    }
    self->busy = 1;
    double *out = vout.buf, *A = out, *z = A + hh, *zn = z + h, *raw = zn + h, *act = raw + m, *J = act + m;
    double *sc = J + m * m, *M = self->mbuf.buf, *J2 = self->jbuf.buf;
    double *w = self->work;
    double *x = w;                       w += self->dyn.maxw;
    double *tmp = w;                     w += 2 * self->dyn.maxw + 2 * self->dec.maxw + 2 * self->enc.maxw;
    double *jtmp = w;                    w += 2 * (1 + m) * self->enc.maxw;
    double *acts = w;                    w += self->dec.sumw;
    double *jd = w;                      w += m * h;                 /* d raw / d z', (m, h) */
    double *u = w;                       w += m;
    double *eig = w;                     w += 2 * h;                 /* the gufunc's eigenvalues, unsorted */
    double *g = w;                       w += h;
    double *ej = w;                      w += 4 * m;                 /* eigenvalues of [J_raw; J], 2 m */
    double *mods = w;                                                /* their moduli, sorted */

    /* A_t; M = I + A_t */
    dynamics_into(self, obs, A, x, tmp);
    memcpy(M, A, (size_t)hh * sizeof(double));
    for (Py_ssize_t i = 0; i < h; i++)
        M[i * h + i] += 1.0;
    for (Py_ssize_t i = 0; i < m; i++)
        u[i] = (prev[i] - self->low[i]) * self->to_unit[i] - 1.0;
    double jac_rho = NAN, gap = NAN, raw_rho = NAN;
    if (diag) {
        /* z = tanh(Enc(u)) with d pre_z / d u (rows 1..m), forward mode */
        double *E = mlp_jac(&self->enc, u, jtmp, self->idx);
        const Py_ssize_t se = self->enc.maxw;
        for (Py_ssize_t i = 0; i < h; i++)
            z[i] = tanh(E[i]);
        for (Py_ssize_t i = 0; i < h; i++) {
            double s = z[i];
            for (Py_ssize_t j = 0; j < h; j++)
                s += A[i * h + j] * z[j];
            zn[i] = s;
        }
        /* raw = Dec(z') with the hidden activations kept, then d raw_k / d z' by back-propagation */
        mlp(&self->dec, zn, raw, tmp, RELU_MASK, acts, self->idx);
        for (Py_ssize_t k = 0; k < m; k++) {
            double *ga = tmp, *gb = tmp + self->dec.maxw;
            memset(ga, 0, (size_t)m * sizeof(double));
            ga[k] = 1.0;
            const double *a_end = acts + self->dec.sumw - m;  /* the end of the last hidden layer's output */
            for (Py_ssize_t l = self->dec.n - 1; l >= 0; l--) {
                const Layer *L = &self->dec.l[l];
                layer_rows(&self->dect[l], ga, gb, 1, 0, self->idx);  /* gb = W_l^T-product of ga, (din,) */
                if (l > 0) {  /* the ReLU of layer l-1: its post-activation is > 0 where the mask is 1 */
                    const double *a = a_end - L->din;
                    for (Py_ssize_t i = 0; i < L->din; i++)
                        if (!(a[i] > 0.0))
                            gb[i] = 0.0;
                    a_end = a;
                }
                double *t = ga;
                ga = gb;
                gb = t;
            }
            memcpy(jd + k * h, ga, (size_t)h * sizeof(double));
        }
        /* J = diag(half) dDec M diag(1 - z^2) dEnc diag(1/half), as (jd^T (M ((1 - z^2) je^T))) * half_a/half_b */
        for (Py_ssize_t a = 0; a < m; a++) {
            for (Py_ssize_t b = 0; b < m; b++) {
                /* g = M ((1 - z^2) * dpre_z/du_b) */
                for (Py_ssize_t i = 0; i < h; i++) {
                    double s = 0.0;
                    for (Py_ssize_t j = 0; j < h; j++)
                        s += M[i * h + j] * ((1.0 - z[j] * z[j]) * E[(1 + b) * se + j]);
                    g[i] = s;
                }
                double s = 0.0;
                for (Py_ssize_t i = 0; i < h; i++)
                    s += jd[a * h + i] * g[i];
                J[a * m + b] = s * (self->half[a] / self->half[b]);
            }
        }
        memcpy(J2, J, (size_t)(m * m) * sizeof(double));
        for (Py_ssize_t a = 0; a < m; a++)
            if (fabs(raw[a]) > 1.0)
                for (Py_ssize_t b = 0; b < m; b++)
                    J[a * m + b] = 0.0;
        memcpy(J2 + m * m, J, (size_t)(m * m) * sizeof(double));
        if (m == 1) {
            raw_rho = fabs(J2[0]);
            jac_rho = fabs(J[0]);
        } else {
            if (call_eigvals(self, self->jarr, ej, 2 * m) < 0)
                goto error;
            raw_rho = max_modulus(ej, m);
            jac_rho = max_modulus(ej + 2 * m, m);
        }
        if (raw_rho != raw_rho || jac_rho != jac_rho)
            status = 1;  /* np.linalg.eigvals raises on a non-finite J_t: the numpy path says how */
        /* the manifold gap ||tanh(Enc(raw)) - z'|| */
        mlp(&self->enc, raw, g, tmp, RELU_MAXIMUM, NULL, self->idx);
        double ss = 0.0;
        for (Py_ssize_t i = 0; i < h; i++) {
            const double d = tanh(g[i]) - zn[i];
            ss += d * d;
        }
        gap = sqrt(ss);
    } else {
        mlp(&self->enc, u, z, tmp, RELU_MAXIMUM, NULL, self->idx);
        for (Py_ssize_t i = 0; i < h; i++)
            z[i] = tanh(z[i]);
        for (Py_ssize_t i = 0; i < h; i++) {
            double s = z[i];
            for (Py_ssize_t j = 0; j < h; j++)
                s += A[i * h + j] * z[j];
            zn[i] = s;
        }
        mlp(&self->dec, zn, raw, tmp, RELU_MAXIMUM, NULL, self->idx);
        memset(J, 0, (size_t)(m * m) * sizeof(double));
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        const double c = raw[i] < -1.0 ? -1.0 : (raw[i] > 1.0 ? 1.0 : raw[i]);
        act[i] = self->low[i] + (c + 1.0) * self->half[i];
    }
    if (mode == 0)
        goto done;
    /* eigenvalues of M (numpy's dgeev), sorted by descending modulus, stable, as np.argsort(-mod, "stable") */
    if (self->dgeev) {
        if (direct_eigvals(self, M, eig)) {
            status = 1;
            goto done;
        }
    } else if (call_eigvals(self, self->marr, eig, h) < 0) {
        goto error;
    }
    double *es = veig.buf;
    double rho_a = 0.0, max_imag = 0.0;
    Py_ssize_t k = 0;
    for (Py_ssize_t i = 0; i < h && status == 0; i++) {
        const double re = eig[2 * i], im = eig[2 * i + 1], md = hypot(re, im);
        if (md != md) {
            status = 1;
            break;
        }
        Py_ssize_t j = k++;
        while (j > 0 && mods[j - 1] < md) {  /* insertion: strictly smaller ones move down, so ties keep order */
            mods[j] = mods[j - 1];
            es[2 * j] = es[2 * (j - 1)];
            es[2 * j + 1] = es[2 * (j - 1) + 1];
            j--;
        }
        mods[j] = md;
        es[2 * j] = re;
        es[2 * j + 1] = im;
        const double ra = hypot(re - 1.0, im);
        rho_a = ra > rho_a ? ra : rho_a;
        max_imag = fabs(im) > max_imag ? fabs(im) : max_imag;
    }
    if (status == 0) {
        sc[0] = mods[0];
        sc[1] = rho_a;
        sc[2] = max_imag;
        sc[3] = jac_rho;
        sc[4] = gap;
        sc[5] = raw_rho;
    }
done:
    self->busy = 0;
    PyBuffer_Release(&vo);
    PyBuffer_Release(&vp);
    PyBuffer_Release(&vout);
    if (veig.obj)
        PyBuffer_Release(&veig);
    return PyLong_FromLong(status);
error:
    self->busy = 0;
    PyBuffer_Release(&vo);
    PyBuffer_Release(&vp);
    PyBuffer_Release(&vout);
    if (veig.obj)
        PyBuffer_Release(&veig);
    return NULL;
}

static PyMethodDef Plan_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Plan_step, METH_FASTCALL,
     "step(obs, prev, mode, out, eig) -> 0 done, 1 a radius NaN, 2 busy, 3 input not finite (see the source)."},
    {"dynamics", (PyCFunction)(void (*)(void))Plan_dynamics, METH_FASTCALL,
     "dynamics(obs, out) -> 0 done (A_t in out), 2 busy, 3 obs not finite."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PlanType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "salsa_ros.runtime._ckernel.Plan",
    .tp_basicsize = sizeof(Plan),
    .tp_dealloc = (destructor)Plan_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One model's weights in C arrays and its one-row step (built by salsa_ros.runtime.kernel).",
    .tp_methods = Plan_methods,
    .tp_init = (initproc)Plan_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef ckernel_module = {
    PyModuleDef_HEAD_INIT, "_ckernel", "The compiled one-row SALSA step (optional; see kernel.py).", -1, NULL,
};

PyMODINIT_FUNC PyInit__ckernel(void)
{
    if (PyType_Ready(&PlanType) < 0)
        return NULL;
    PyObject *mod = PyModule_Create(&ckernel_module);
    if (!mod)
        return NULL;
    Py_INCREF(&PlanType);
    if (PyModule_AddObject(mod, "Plan", (PyObject *)&PlanType) < 0) {
        Py_DECREF(&PlanType);
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
