/* The 200 Hz control tick's numeric fast paths in C (optional; control/fastpath.py).
 *
 * Each function is the same arithmetic as lines of numpy in control/observers/kalman.py,
 * control/observers/kalman_platform.py, control/observers/outliers.py,
 * control/observers/mhe_unconstrained.py, control/controllers/mpc_affine.py,
 * control/controllers/mpc_qp.py, control/controllers/mpc.py,
 * control/controllers/mpc_platform.py or control/controllers/obstacle.py (kf_step: a
 * whole Kalman tick with its outlier gate;
 * mpc_tick: the MPC's whole tick when no bound is active, for eq. 21's six states or a
 * larger model's; mpc_qp_data and mpc_qp_finish: its QP's data and the tick after;
 * obstacle_qp: the obstacle MPC's keep-out rows, the QP's stacked rows and DAQP's start;
 * obstacle_keeps: whether its unconstrained plan keeps the keep-out rows), in
 * one call instead of ten to forty numpy calls: on this project's target (CPython, small
 * matrices) each numpy call costs 1-3 us of interpreter and dispatch, more than its
 * arithmetic, and about twice that in a tick after a sleep. Results agree with the
 * numpy code to rounding (a different summation order); tests/test_fastpath.py checks
 * every function against it. The buffer helpers are shared with the physics' fast paths
 * (stewart_model/_fastpath.h).
 */
#include "_fastpath.h"

#define MAX_N 16      /* the largest SPD system (the MHE's is 6 x 6) */
#define MAX_V 512     /* the largest stacked data vector of affine_check */

/* v limited to [lo, hi] (fmin / fmax: a NaN v gives lo). */
static inline double clamp(double v, double lo, double hi) { return fmin(fmax(v, lo), hi); }

/* Solve a x = b for a symmetric positive definite a (n x n, row-major; only its lower
 * triangle is read) by Cholesky. Returns 0, or -1 if a is not positive definite. */
static int spd_solve(const double *a, const double *b, double *x, int n) {
    double l[MAX_N * MAX_N];
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            double s = a[i * n + j];
            for (int k = 0; k < j; ++k) s -= l[i * n + k] * l[j * n + k];
            if (i == j) {
                if (!(s > 0.0)) return -1;          /* (NaN too) */
                l[i * n + i] = sqrt(s);
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    double y[MAX_N];
    for (int i = 0; i < n; ++i) {
        double s = b[i];
        for (int k = 0; k < i; ++k) s -= l[i * n + k] * y[k];
        y[i] = s / l[i * n + i];
    }
    for (int i = n - 1; i >= 0; --i) {
        double s = y[i];
        for (int k = i + 1; k < n; ++k) s -= l[k * n + i] * x[k];
        x[i] = s / l[i * n + i];
    }
    return 0;
}

/* out (rows) = M @ v (cols) [+ out if accumulate], from mt = M^T (cols x rows,
 * row-major): the inner loop runs over independent outputs, so the compiler vectorises
 * it without reordering any sum (each output still adds its terms in column order). */
static void matvec_t(const double *mt, const double *v, double *out, Py_ssize_t rows,
                     Py_ssize_t cols, int accumulate) {
    if (!accumulate) {
        for (Py_ssize_t i = 0; i < rows; ++i) out[i] = 0.0;
    }
    for (Py_ssize_t j = 0; j < cols; ++j) {
        const double *col = mt + j * rows;
        const double vj = v[j];
        for (Py_ssize_t i = 0; i < rows; ++i) out[i] += col[i] * vj;
    }
}

/* all(|x| <= limit), False for NaN */
static int within(const double *x, const double *limit, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (!(fabs(x[i]) <= limit[i])) return 0;
    }
    return 1;
}

PyDoc_STRVAR(mhe_fused_doc,
"mhe_fused(P, xi_bar, rows, W6t, Tvt, Tst, B00, neg_d0, inv_d0d0, bounds, traj, data)"
" -> int\n"
"\n"
"The MHE's fused full-window step (MovingHorizonEstimator._fused_tick; the maps given\n"
"transposed, C-contiguous): writes the\n"
"window's states into traj (6L,) and the step's data [g0, rows] into data (6 + 4L,).\n"
"Returns 1 if every state keeps its bound, 0 if one does not (or is NaN), -1 if a\n"
"(6, 6) system is not positive definite.");

static PyObject *mhe_fused(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 12) {
        PyErr_Format(PyExc_TypeError, "mhe_fused takes 12 arguments (%zd given)", nargs);
        return NULL;
    }
    Buf b[12] = {0};
    static const char *names[12] = {"P", "xi_bar", "rows", "W6t", "Tvt", "Tst", "B00",
                                    "neg_d0", "inv_d0d0", "bounds", "traj", "data"};
    PyObject *result = NULL;
    if (get(args[1], &b[1], -1, 0, names[1]) || get(args[2], &b[2], -1, 0, names[2])
            || get(args[10], &b[10], -1, 1, names[10])) goto done;
    Py_ssize_t n = length(&b[1]), m = n + length(&b[2]), t = length(&b[10]);
    if (n < 1 || n > MAX_N) {
        PyErr_Format(PyExc_ValueError, "xi_bar: %zd values, allowed 1 to %d", n, MAX_N);
        goto done;
    }
    if (get(args[0], &b[0], n * n, 0, names[0]) || get(args[3], &b[3], n * m, 0, names[3])
            || get(args[4], &b[4], t * n, 0, names[4])
            || get(args[5], &b[5], t * m, 0, names[5])
            || get(args[6], &b[6], n * n, 0, names[6])
            || get(args[7], &b[7], n, 0, names[7])
            || get(args[8], &b[8], n * n, 0, names[8])
            || get(args[9], &b[9], t, 0, names[9])
            || get(args[11], &b[11], m, 1, names[11])) goto done;
    const double *P = data(&b[0]), *neg_d0 = data(&b[7]), *inv_d0d0 = data(&b[8]);
    double *d = data(&b[11]), *traj = data(&b[10]);
    double x[MAX_N], w6[MAX_N], v[MAX_N], cap[MAX_N * MAX_N];
    long status;
    if (spd_solve(P, data(&b[1]), x, (int)n) != 0) {
        status = -1;
    } else {
        for (Py_ssize_t i = 0; i < n; ++i) d[i] = x[i] * neg_d0[i];
        memcpy(d + n, data(&b[2]), (size_t)(m - n) * sizeof(double));
        matvec_t(data(&b[3]), d, w6, n, m, 0);
        const double *b00 = data(&b[6]);
        for (Py_ssize_t i = 0; i < n * n; ++i) cap[i] = P[i] * inv_d0d0[i] + b00[i];
        if (spd_solve(cap, w6, v, (int)n) != 0) {
            status = -1;
        } else {
            matvec_t(data(&b[4]), v, traj, t, n, 0);
            matvec_t(data(&b[5]), d, traj, t, m, 1);
            status = within(traj, data(&b[9]), t);
        }
    }
    result = PyLong_FromLong(status);
done:
    release(b, 12);
    return result;
}

PyDoc_STRVAR(affine_check_doc,
"affine_check(Mt, limit, out, *parts) -> bool\n"
"\n"
"out = M @ concatenate(parts), and whether |out| <= limit everywhere (False for NaN).\n"
"The MPC's unconstrained tick (MPC._unconstrained_tick): Mt = M^T (cols, rows),\n"
"C-contiguous.");

static PyObject *affine_check(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs < 4 || nargs > 12) {
        PyErr_Format(PyExc_TypeError, "affine_check takes 4 to 12 arguments (%zd given)",
                     nargs);
        return NULL;
    }
    Buf b[12] = {0};
    PyObject *result = NULL;
    double v[MAX_V];
    Py_ssize_t cols = 0;
    for (Py_ssize_t p = 3; p < nargs; ++p) {
        if (get(args[p], &b[p], -1, 0, "part")) goto done;
        Py_ssize_t len = length(&b[p]);
        if (cols + len > MAX_V) {
            PyErr_Format(PyExc_ValueError, "parts: more than %d values", MAX_V);
            goto done;
        }
        memcpy(v + cols, data(&b[p]), (size_t)len * sizeof(double));
        cols += len;
    }
    if (get(args[2], &b[2], -1, 1, "out")) goto done;
    Py_ssize_t rows = length(&b[2]);
    if (get(args[0], &b[0], rows * cols, 0, "Mt") || get(args[1], &b[1], rows, 0, "limit"))
        goto done;
    matvec_t(data(&b[0]), v, data(&b[2]), rows, cols, 0);
    result = PyBool_FromLong(within(data(&b[2]), data(&b[1]), rows));
done:
    release(b, 12);
    return result;
}

/* The model's step xo = A x + B u (n states, p inputs). */
static void state_step(const double *A, const double *B, const double *x, const double *u,
                       double *xo, Py_ssize_t n, Py_ssize_t p) {
    for (Py_ssize_t i = 0; i < n; ++i) {
        double s = 0.0, t = 0.0;
        for (Py_ssize_t k = 0; k < n; ++k) s += A[i * n + k] * x[k];
        for (Py_ssize_t k = 0; k < p; ++k) t += B[i * p + k] * u[k];
        xo[i] = s + t;
    }
}

/* The output error e = y - C x (p outputs, n states). */
static void output_error(const double *C, const double *y, const double *x, double *e,
                         Py_ssize_t p, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < p; ++i) {
        double s = 0.0;
        for (Py_ssize_t k = 0; k < n; ++k) s += C[i * n + k] * x[k];
        e[i] = y[i] - s;
    }
}

/* The Kalman filter's step 1: xo = A xi + B u, Po = A P A^T + Q (n states, p inputs). */
static void predict_core(const double *A, const double *B, const double *Q, const double *xi,
                         const double *P, const double *u, double *xo, double *Po,
                         Py_ssize_t n, Py_ssize_t p) {
    double ap[MAX_N * MAX_N];
    state_step(A, B, xi, u, xo, n, p);
    for (Py_ssize_t i = 0; i < n; ++i) {
        for (Py_ssize_t j = 0; j < n; ++j) {
            double c = 0.0;
            for (Py_ssize_t k = 0; k < n; ++k) c += A[i * n + k] * P[k * n + j];
            ap[i * n + j] = c;
        }
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        for (Py_ssize_t j = 0; j < n; ++j) {
            double c = 0.0;
            for (Py_ssize_t k = 0; k < n; ++k) c += ap[i * n + k] * A[j * n + k];
            Po[i * n + j] = c + Q[i * n + j];
        }
    }
}

PyDoc_STRVAR(kf_predict_doc,
"kf_predict(A, B, Q, xi, P, u, xi_out, P_out)\n"
"\n"
"The Kalman filter's step 1 (KalmanFilter.predict): xi_out = A xi + B u,\n"
"P_out = A P A^T + Q. A, Q, P (n, n), B (n, p), row-major.");

static PyObject *kf_predict(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "kf_predict takes 8 arguments (%zd given)", nargs);
        return NULL;
    }
    Buf b[8] = {0};
    PyObject *result = NULL;
    if (get(args[3], &b[3], -1, 0, "xi") || get(args[5], &b[5], -1, 0, "u")) goto done;
    Py_ssize_t n = length(&b[3]), p = length(&b[5]);
    if (n < 1 || n > MAX_N || p < 1 || p > MAX_N) {
        PyErr_Format(PyExc_ValueError, "xi, u: %zd and %zd values, allowed 1 to %d", n, p,
                     MAX_N);
        goto done;
    }
    if (get(args[0], &b[0], n * n, 0, "A") || get(args[1], &b[1], n * p, 0, "B")
            || get(args[2], &b[2], n * n, 0, "Q") || get(args[4], &b[4], n * n, 0, "P")
            || get(args[6], &b[6], n, 1, "xi_out") || get(args[7], &b[7], n * n, 1, "P_out"))
        goto done;
    predict_core(data(&b[0]), data(&b[1]), data(&b[2]), data(&b[3]), data(&b[4]),
                 data(&b[5]), data(&b[6]), data(&b[7]), n, p);
    Py_INCREF(Py_None);
    result = Py_None;
done:
    release(b, 8);
    return result;
}

/* The Kalman filter's step 2 in Joseph form (n states, p outputs): K = P C^T S^-1,
 * xo = xi + K e, Po = (I - K C) P (I - K C)^T + K R K^T. 0, or -1 if S is not positive
 * definite (K partly written, xo and Po not). */
static int correct_core(const double *C, const double *R, const double *xi, const double *P,
                        const double *e, const double *S, double *K, double *xo, double *Po,
                        Py_ssize_t n, Py_ssize_t p) {
    double cp[MAX_N * MAX_N], col[MAX_N], sol[MAX_N], ikc[MAX_N * MAX_N];
    double t[MAX_N * MAX_N], kr[MAX_N * MAX_N];
    int status = 0;
    for (Py_ssize_t i = 0; i < p; ++i) {            /* cp = C P (p, n) */
        for (Py_ssize_t j = 0; j < n; ++j) {
            double c = 0.0;
            for (Py_ssize_t k = 0; k < n; ++k) c += C[i * n + k] * P[k * n + j];
            cp[i * n + j] = c;
        }
    }
    for (Py_ssize_t j = 0; j < n; ++j) {            /* K^T = S^-1 C P, column by column */
        for (Py_ssize_t i = 0; i < p; ++i) col[i] = cp[i * n + j];
        if (spd_solve(S, col, sol, (int)p) != 0) {
            status = -1;
            break;
        }
        for (Py_ssize_t i = 0; i < p; ++i) K[j * p + i] = sol[i];
    }
    if (status == 0) {
        for (Py_ssize_t i = 0; i < n; ++i) {
            double s = 0.0;
            for (Py_ssize_t k = 0; k < p; ++k) s += K[i * p + k] * e[k];
            xo[i] = xi[i] + s;
            for (Py_ssize_t j = 0; j < n; ++j) {      /* ikc = I - K C */
                double c = 0.0;
                for (Py_ssize_t k = 0; k < p; ++k) c += K[i * p + k] * C[k * n + j];
                ikc[i * n + j] = (i == j ? 1.0 : 0.0) - c;
            }
            for (Py_ssize_t j = 0; j < p; ++j) {      /* kr = K R */
                double c = 0.0;
                for (Py_ssize_t k = 0; k < p; ++k) c += K[i * p + k] * R[k * p + j];
                kr[i * p + j] = c;
            }
        }
        for (Py_ssize_t i = 0; i < n; ++i) {          /* t = ikc P */
            for (Py_ssize_t j = 0; j < n; ++j) {
                double c = 0.0;
                for (Py_ssize_t k = 0; k < n; ++k) c += ikc[i * n + k] * P[k * n + j];
                t[i * n + j] = c;
            }
        }
        for (Py_ssize_t i = 0; i < n; ++i) {          /* P_out = t ikc^T + kr K^T */
            for (Py_ssize_t j = 0; j < n; ++j) {
                double c = 0.0, d = 0.0;
                for (Py_ssize_t k = 0; k < n; ++k) c += t[i * n + k] * ikc[j * n + k];
                for (Py_ssize_t k = 0; k < p; ++k) d += kr[i * p + k] * K[j * p + k];
                Po[i * n + j] = c + d;
            }
        }
    }
    return status;
}

PyDoc_STRVAR(kf_correct_doc,
"kf_correct(C, R, xi, P, e, S, gain_out, xi_out, P_out) -> int\n"
"\n"
"The Kalman filter's step 2 in Joseph form (KalmanFilter.correct): K = P C^T S^-1,\n"
"xi_out = xi + K e, P_out = (I - K C) P (I - K C)^T + K R K^T. C (p, n), R and S\n"
"(p, p), gain_out (n, p). Returns 0, or -1 if S is not positive definite.");

static PyObject *kf_correct(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 9) {
        PyErr_Format(PyExc_TypeError, "kf_correct takes 9 arguments (%zd given)", nargs);
        return NULL;
    }
    Buf b[9] = {0};
    PyObject *result = NULL;
    if (get(args[2], &b[2], -1, 0, "xi") || get(args[4], &b[4], -1, 0, "e")) goto done;
    Py_ssize_t n = length(&b[2]), p = length(&b[4]);
    if (n < 1 || n > MAX_N || p < 1 || p > MAX_N) {
        PyErr_Format(PyExc_ValueError, "xi, e: %zd and %zd values, allowed 1 to %d", n, p,
                     MAX_N);
        goto done;
    }
    if (get(args[0], &b[0], p * n, 0, "C") || get(args[1], &b[1], p * p, 0, "R")
            || get(args[3], &b[3], n * n, 0, "P") || get(args[5], &b[5], p * p, 0, "S")
            || get(args[6], &b[6], n * p, 1, "gain_out")
            || get(args[7], &b[7], n, 1, "xi_out") || get(args[8], &b[8], n * n, 1, "P_out"))
        goto done;
    long status = correct_core(data(&b[0]), data(&b[1]), data(&b[2]), data(&b[3]),
                               data(&b[4]), data(&b[5]), data(&b[6]), data(&b[7]),
                               data(&b[8]), n, p);
    result = PyLong_FromLong(status);
done:
    release(b, 9);
    return result;
}

/* Section VI-A's window test: whether |e_i - c_i| > factor max(sqrt(S_ii), s_i) on some
 * axis (1 for NaN), c and s the mean and sample spread of the count rows of w (count, p);
 * count < 2: c = 0 and no spread. */
static int window_core(const double *w, Py_ssize_t count, const double *e, const double *S,
                       double factor, Py_ssize_t p) {
    int outlier = 0;
    for (Py_ssize_t i = 0; i < p && !outlier; ++i) {
        double sigma = sqrt(S[i * p + i]), centre = 0.0;
        if (count >= 2) {
            double sum = 0.0, sq = 0.0;
            for (Py_ssize_t k = 0; k < count; ++k) sum += w[k * p + i];
            centre = sum / (double)count;
            for (Py_ssize_t k = 0; k < count; ++k) {
                double dev = w[k * p + i] - centre;
                sq += dev * dev;
            }
            sigma = fmax(sigma, sqrt(sq / (double)(count - 1)));
        }
        if (!(fabs(e[i] - centre) <= factor * sigma)) outlier = 1;
    }
    return outlier;
}

PyDoc_STRVAR(window_gate_doc,
"window_gate(window, e, S, factor) -> bool\n"
"\n"
"Section VI-A's outlier test (OutlierGate.is_outlier, without its run counter): with the\n"
"mean c and sample spread s of the accepted innovations in window (count, p) (count\n"
">= 2; count 0: c = 0 and no spread), whether |e_i - c_i| > factor max(sqrt(S_ii), s_i)\n"
"on some axis (True for NaN).");

static PyObject *window_gate(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "window_gate takes 4 arguments (%zd given)", nargs);
        return NULL;
    }
    double factor = PyFloat_AsDouble(args[3]);
    if (factor == -1.0 && PyErr_Occurred()) return NULL;
    Buf b[3] = {0};
    PyObject *result = NULL;
    if (get(args[1], &b[1], -1, 0, "e")) goto done;
    Py_ssize_t p = length(&b[1]);
    if (p < 1 || p > MAX_N) {
        PyErr_Format(PyExc_ValueError, "e: %zd values, allowed 1 to %d", p, MAX_N);
        goto done;
    }
    if (get(args[0], &b[0], -1, 0, "window") || get(args[2], &b[2], p * p, 0, "S"))
        goto done;
    Py_ssize_t values = length(&b[0]), count = values / p;
    if (values % p != 0 || count == 1) {
        PyErr_Format(PyExc_ValueError, "window: %zd values, allowed 0 or a multiple of %zd"
                     " for at least 2 rows", values, p);
        goto done;
    }
    int outlier = window_core(data(&b[0]), count, data(&b[1]), data(&b[2]), factor, p);
    result = PyBool_FromLong(outlier);
done:
    release(b, 3);
    return result;
}

/* A C-contiguous int64 buffer of `n` values (the outlier gate's counters). */
static int get_i64(PyObject *obj, Buf *buf, Py_ssize_t n, const char *name) {
    if (PyObject_GetBuffer(obj, &buf->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT
                           | PyBUF_WRITABLE) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: a writable C-contiguous int64 array is required",
                     name);
        return -1;
    }
    buf->held = 1;
    const char *f = buf->view.format;
    if (buf->view.itemsize != 8 || f == NULL || (strcmp(f, "l") != 0 && strcmp(f, "q") != 0
                                                 && strcmp(f, "=q") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s: int64 required (format %s)", name, f ? f : "?");
        return -1;
    }
    if (buf->view.len / 8 != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd values, expected %zd", name,
                     buf->view.len / 8, n);
        return -1;
    }
    return 0;
}

static int all_finite(const double *x, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (!isfinite(x[i])) return 0;
    }
    return 1;
}

PyDoc_STRVAR(kf_step_doc,
"kf_step(A, B, C, Q, R, xi, P, u, y, valid, pred, gate, counters, gate_settings,\n"
"        xi_out, P_out, gain_out, pred_out, P_pred_out) -> int\n"
"\n"
"One Kalman filter tick with section VI-A's outlier gate (KalmanFilter.gated_step):\n"
"predict (xi_out, P_out = A xi + B u, A P A^T + Q); the gate's prediction is xi_out, or,\n"
"when pred has n values, pred_out = A pred + B u (the MHE's own); for a valid reading y\n"
"the innovation e = y - C (gate prediction) and S = C P_out C^T + R go through the\n"
"window test on the gate's accepted innovations (gate (window, p), counters [count,\n"
"next, run] int64, gate_settings [enabled, factor, min_samples, max_consecutive]); if\n"
"accepted, the Joseph-form correction with y - C xi_out overwrites xi_out and P_out,\n"
"gain_out is written and e joins the window. P_pred_out (n x n, or empty) receives the\n"
"predicted covariance (the MHE's arrival cost). Returns 0 corrected, 1 outlier (predicted\n"
"only), 2 not valid (predicted only), -1 S not positive definite (predicted only),\n"
"-2 u or a valid y not finite (nothing written).");

static PyObject *kf_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 19) {
        PyErr_Format(PyExc_TypeError, "kf_step takes 19 arguments (%zd given)", nargs);
        return NULL;
    }
    int valid = PyObject_IsTrue(args[9]);
    if (valid < 0) return NULL;
    Buf b[19] = {0};
    PyObject *result = NULL;
    if (get(args[5], &b[5], -1, 0, "xi") || get(args[7], &b[7], -1, 0, "u")
            || get(args[8], &b[8], -1, 0, "y") || get(args[10], &b[10], -1, 0, "pred")
            || get(args[11], &b[11], -1, 1, "gate")) goto done;
    Py_ssize_t n = length(&b[5]), m = length(&b[7]), p = length(&b[8]);
    Py_ssize_t np_ = length(&b[10]), window = p > 0 ? length(&b[11]) / p : 0;
    if (n < 1 || n > MAX_N || m < 1 || m > MAX_N || p < 1 || p > MAX_N
            || (np_ != 0 && np_ != n) || window < 1 || window * p != length(&b[11])) {
        PyErr_Format(PyExc_ValueError, "kf_step: sizes xi %zd, u %zd, y %zd, pred %zd, gate "
                     "%zd not allowed", n, m, p, np_, length(&b[11]));
        goto done;
    }
    if (get(args[0], &b[0], n * n, 0, "A") || get(args[1], &b[1], n * m, 0, "B")
            || get(args[2], &b[2], p * n, 0, "C") || get(args[3], &b[3], n * n, 0, "Q")
            || get(args[4], &b[4], p * p, 0, "R") || get(args[6], &b[6], n * n, 0, "P")
            || get_i64(args[12], &b[12], 3, "counters")
            || get(args[13], &b[13], 4, 0, "gate_settings")
            || get(args[14], &b[14], n, 1, "xi_out") || get(args[15], &b[15], n * n, 1, "P_out")
            || get(args[16], &b[16], n * p, 1, "gain_out")
            || get(args[17], &b[17], np_, 1, "pred_out")
            || get(args[18], &b[18], -1, 1, "P_pred_out")) goto done;
    if (length(&b[18]) != 0 && length(&b[18]) != n * n) {
        PyErr_Format(PyExc_ValueError, "P_pred_out: %zd values, allowed 0 or %zd",
                     length(&b[18]), n * n);
        goto done;
    }
    const double *A = data(&b[0]), *B = data(&b[1]), *C = data(&b[2]), *R = data(&b[4]);
    const double *u = data(&b[7]), *y = data(&b[8]), *gs = data(&b[13]);
    double *xo = data(&b[14]), *Po = data(&b[15]), *gate = data(&b[11]);
    long long *counters = (long long *)b[12].view.buf;     /* count, next, run */
    long status;
    if (!all_finite(u, m) || (valid && !all_finite(y, p))) {
        status = -2;
        goto finish;
    }
    predict_core(A, B, data(&b[3]), data(&b[5]), data(&b[6]), u, xo, Po, n, m);
    if (length(&b[18])) memcpy(data(&b[18]), Po, (size_t)(n * n) * sizeof(double));
    const double *at = xo;
    if (np_) {
        state_step(A, B, data(&b[10]), u, data(&b[17]), n, m);
        at = data(&b[17]);
    }
    if (!valid) {
        status = 2;
        goto finish;
    }
    double e[MAX_N], S[MAX_N * MAX_N], cp[MAX_N * MAX_N];
    output_error(C, y, at, e, p, n);
    for (Py_ssize_t i = 0; i < p; ++i) {
        for (Py_ssize_t j = 0; j < n; ++j) {
            double c = 0.0;
            for (Py_ssize_t k = 0; k < n; ++k) c += C[i * n + k] * Po[k * n + j];
            cp[i * n + j] = c;
        }
    }
    for (Py_ssize_t i = 0; i < p; ++i) {
        for (Py_ssize_t j = 0; j < p; ++j) {
            double c = 0.0;
            for (Py_ssize_t k = 0; k < n; ++k) c += cp[i * n + k] * C[j * n + k];
            S[i * p + j] = c + R[i * p + j];
        }
    }
    if (gs[0] != 0.0) {                                     /* the gate is enabled */
        long long count = counters[0];
        int outlier = window_core(gate, count >= (long long)gs[2] ? count : 0, e, S, gs[1],
                                  p);
        outlier = outlier && counters[2] < (long long)gs[3];
        counters[2] = outlier ? counters[2] + 1 : 0;
        if (outlier) {
            status = 1;
            goto finish;
        }
    }
    double ek[MAX_N], xp[MAX_N], Pp[MAX_N * MAX_N];
    memcpy(xp, xo, (size_t)n * sizeof(double));
    memcpy(Pp, Po, (size_t)(n * n) * sizeof(double));
    if (np_) {
        output_error(C, y, xp, ek, p, n);        /* (the filter's own innovation) */
    } else {
        memcpy(ek, e, (size_t)p * sizeof(double));   /* (gated on it already) */
    }
    double gain[MAX_N * MAX_N];
    if (correct_core(C, R, xp, Pp, ek, S, gain, xo, Po, n, p) != 0) {
        status = -1;                        /* (xo and Po still hold the prediction) */
        goto finish;
    }
    memcpy(data(&b[16]), gain, (size_t)(n * p) * sizeof(double));
    long long next = counters[1];
    memcpy(gate + next * p, e, (size_t)p * sizeof(double));
    counters[1] = (next + 1) % window;
    counters[0] = counters[0] + 1 < window ? counters[0] + 1 : window;
    status = 0;
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 19);
    return result;
}

/* The bounded command of the first rate (as MPC._safe_command): cmd = [rate (2), angles
 * (2), clamped] from the rate r and the angles theta; c = [dt, delay, umax (2), amax (2)]. */
static void bounded_command(const double *c, const double *r, const double *theta,
                            double *cmd) {
    double dt = c[0];
    int clamped = 0;
    for (int i = 0; i < 2; ++i) {
        double umax = c[2 + i], amax = c[4 + i], th = theta[i];
        double nxt = clamp(th + dt * clamp(r[i], -umax, umax), -amax, amax);
        double out = clamp((nxt - th) / dt, -umax, umax);
        clamped = clamped || fabs(out - r[i]) > 1e-3 * umax;
        cmd[i] = out;
        cmd[2 + i] = nxt;
    }
    cmd[4] = clamped;
}

#define MAX_UX 2048   /* the largest stacked plan (rates and states) of mpc_tick */
#define MAX_X 64      /* the largest prediction state of mpc_tick, mpc_qp_data, mpc_qp_finish */

PyDoc_STRVAR(mpc_tick_doc,
"mpc_tick(Mt, limit, A, B, E, x, d, theta, u_sent, past, ref, consts, plan, u, cmd\n"
"         [, tail]) -> int\n"
"\n"
"The MPC's tick when its unconstrained plan keeps every bound (MPC.compute): the\n"
"initial state x0 = [x (4), theta, tail] (nx = 6 + len(tail) states, at most 64; no\n"
"tail: eq. 21's six; consts[1] != 0, the delay handling: A [x, theta - dt u_sent, tail]\n"
"+ B u_sent + E d), the affine law's rates and states M [x0, d, past, ref] (Mt = M^T,\n"
"C-contiguous) tested against limit, and the bounded command of its first rate.\n"
"consts = [dt, delay, umax (2), amax (2)]. Writes plan ((N+1) x nx: x0, then the\n"
"states), u (2N: the rates) and cmd [rate (2), angles (2), clamped] and returns 1; 0 if\n"
"the plan leaves a bound, -1 if an input is not finite (plan, u, cmd then undefined).");

static PyObject *mpc_tick(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 15 && nargs != 16) {
        PyErr_Format(PyExc_TypeError, "mpc_tick takes 15 or 16 arguments (%zd given)",
                     nargs);
        return NULL;
    }
    enum { NB_ = 4, NU_ = 2, ND_ = 2 };
    Buf b[16] = {0};
    static const char *names[16] = {"Mt", "limit", "A", "B", "E", "x", "d", "theta",
                                    "u_sent", "past", "ref", "consts", "plan", "u", "cmd",
                                    "tail"};
    PyObject *result = NULL;
    if (get(args[9], &b[9], -1, 0, names[9]) || get(args[10], &b[10], -1, 0, names[10])
            || get(args[13], &b[13], -1, 1, names[13])
            || (nargs == 16 && get(args[15], &b[15], -1, 0, names[15]))) goto done;
    Py_ssize_t k2 = length(&b[9]), r2 = length(&b[10]), nu = length(&b[13]);
    Py_ssize_t nt = nargs == 16 ? length(&b[15]) : 0, nx = NB_ + NU_ + nt;
    Py_ssize_t horizon = nu / NU_, rows = (NU_ + nx) * horizon;
    Py_ssize_t cols = nx + ND_ + k2 + r2;
    if (nx > MAX_X) {
        PyErr_Format(PyExc_ValueError, "mpc_tick: tail %zd values, allowed at most %d", nt,
                     MAX_X - NB_ - NU_);
        goto done;
    }
    if (nu < NU_ || nu % NU_ != 0 || rows > MAX_UX || cols > MAX_V) {
        PyErr_Format(PyExc_ValueError, "mpc_tick: u %zd values, data %zd: allowed a horizon"
                     " of 1 to %zd and at most %d data values", nu, cols,
                     MAX_UX / (NU_ + nx), MAX_V);
        goto done;
    }
    const Py_ssize_t fixed[12] = {0, 0, nx * nx, nx * NU_, nx * ND_, NB_, ND_, NU_, NU_, 0,
                                  0, 6};
    if (get(args[0], &b[0], rows * cols, 0, names[0])
            || get(args[1], &b[1], rows, 0, names[1])) goto done;
    for (int i = 2; i < 9; ++i) {
        if (get(args[i], &b[i], fixed[i], 0, names[i])) goto done;
    }
    if (get(args[11], &b[11], 6, 0, names[11])
            || get(args[12], &b[12], nx * (horizon + 1), 1, names[12])
            || get(args[14], &b[14], 5, 1, names[14])) goto done;
    const double *x = data(&b[5]), *d = data(&b[6]), *theta = data(&b[7]);
    const double *u_sent = data(&b[8]), *c = data(&b[11]);
    const double *tail = nt ? data(&b[15]) : NULL;
    long status;
    if (!all_finite(x, NB_) || !all_finite(d, ND_) || !all_finite(theta, NU_)
            || (nt && !all_finite(tail, nt))
            || !all_finite(data(&b[9]), k2) || !all_finite(data(&b[10]), r2)) {
        status = -1;
        goto finish;
    }
    double dt = c[0], v[MAX_V], ux[MAX_UX];
    double *x0 = v;                              /* v = [x0, d, past, ref] */
    if (c[1] != 0.0) {
        const double *E = data(&b[4]);
        double now[MAX_X];
        for (int i = 0; i < NB_; ++i) now[i] = x[i];
        for (int i = 0; i < NU_; ++i) now[NB_ + i] = theta[i] - dt * u_sent[i];
        if (nt) memcpy(now + NB_ + NU_, tail, (size_t)nt * sizeof(double));
        state_step(data(&b[2]), data(&b[3]), now, u_sent, x0, nx, NU_);   /* + E d: */
        for (Py_ssize_t i = 0; i < nx; ++i) {
            double w = 0.0;
            for (int j = 0; j < ND_; ++j) w += E[i * ND_ + j] * d[j];
            x0[i] += w;
        }
        if (!all_finite(x0, nx)) {
            status = -1;
            goto finish;
        }
    } else {
        memcpy(x0, x, NB_ * sizeof(double));
        memcpy(x0 + NB_, theta, NU_ * sizeof(double));
        if (nt) memcpy(x0 + NB_ + NU_, tail, (size_t)nt * sizeof(double));
    }
    memcpy(v + nx, d, ND_ * sizeof(double));
    memcpy(v + nx + ND_, data(&b[9]), (size_t)k2 * sizeof(double));
    memcpy(v + nx + ND_ + k2, data(&b[10]), (size_t)r2 * sizeof(double));
    matvec_t(data(&b[0]), v, ux, rows, cols, 0);
    if (!within(ux, data(&b[1]), rows)) {
        status = 0;
        goto finish;
    }
    double *plan = data(&b[12]), *cmd = data(&b[14]);
    memcpy(data(&b[13]), ux, (size_t)nu * sizeof(double));
    memcpy(plan, x0, (size_t)nx * sizeof(double));
    memcpy(plan + nx, ux + nu, (size_t)(rows - nu) * sizeof(double));
    bounded_command(c, ux, theta, cmd);
    status = 1;
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 16);
    return result;
}

#define MAX_ROWS 4096 /* the largest number of the QP's general rows (mpc_qp_data) */

PyDoc_STRVAR(mpc_qp_data_doc,
"mpc_qp_data(Gt, g0, Wt, lo_c, hi_c, A, B, E, x, tail, d, theta, u_sent, past, ref,\n"
"            consts, x0, g, lo, hi) -> int\n"
"\n"
"The MPC's QP data of a tick (CondensedQP.tick_problem, MPC._c_qp_compute): the initial\n"
"state x0 = [x (4), theta, tail] (consts[1] != 0, the delay handling: A [x, theta -\n"
"dt u_sent, tail] + B u_sent + E d), the tick's data v = [x0, d, past, ref], the linear\n"
"term g = g0 + G v (Gt = G^T, C-contiguous) and the rows' bounds lo = lo_c - W [x0, d],\n"
"hi = hi_c - W [x0, d] (Wt = W^T), each clipped to [-consts[2], consts[2]] (DAQP's\n"
"bound for none; inf keeps them). consts = [dt, delay, clip]. Writes x0 (nx), g, lo and\n"
"hi and returns 1; -1 if an input, x0, g or a bound's shift is not finite (the outputs\n"
"then undefined).");

static PyObject *mpc_qp_data(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 20) {
        PyErr_Format(PyExc_TypeError, "mpc_qp_data takes 20 arguments (%zd given)", nargs);
        return NULL;
    }
    enum { NB_ = 4, NU_ = 2, ND_ = 2 };
    Buf b[20] = {0};
    static const char *names[20] = {"Gt", "g0", "Wt", "lo_c", "hi_c", "A", "B", "E", "x",
                                    "tail", "d", "theta", "u_sent", "past", "ref", "consts",
                                    "x0", "g", "lo", "hi"};
    PyObject *result = NULL;
    if (get(args[16], &b[16], -1, 1, names[16]) || get(args[17], &b[17], -1, 1, names[17])
            || get(args[18], &b[18], -1, 1, names[18])
            || get(args[9], &b[9], -1, 0, names[9]) || get(args[13], &b[13], -1, 0, names[13])
            || get(args[14], &b[14], -1, 0, names[14])) goto done;
    Py_ssize_t nx = length(&b[16]), nz = length(&b[17]), m = length(&b[18]);
    Py_ssize_t k2 = length(&b[13]), r2 = length(&b[14]);
    Py_ssize_t nw = nx + ND_, cols = nw + k2 + r2;
    if (nx < NB_ + NU_ || nx > MAX_X || m > MAX_ROWS || cols > MAX_V
            || length(&b[9]) != nx - NB_ - NU_) {
        PyErr_Format(PyExc_ValueError, "mpc_qp_data: x0 %zd values (6 to %d, tail %zd), %zd "
                     "rows (at most %d), data %zd (at most %d)", nx, MAX_X, length(&b[9]), m,
                     MAX_ROWS, cols, MAX_V);
        goto done;
    }
    if (get(args[0], &b[0], cols * nz, 0, names[0]) || get(args[1], &b[1], nz, 0, names[1])
            || get(args[2], &b[2], nw * m, 0, names[2]) || get(args[3], &b[3], m, 0, names[3])
            || get(args[4], &b[4], m, 0, names[4])
            || get(args[5], &b[5], nx * nx, 0, names[5])
            || get(args[6], &b[6], nx * NU_, 0, names[6])
            || get(args[7], &b[7], nx * ND_, 0, names[7])
            || get(args[8], &b[8], NB_, 0, names[8]) || get(args[10], &b[10], ND_, 0, names[10])
            || get(args[11], &b[11], NU_, 0, names[11])
            || get(args[12], &b[12], NU_, 0, names[12])
            || get(args[15], &b[15], 3, 0, names[15])
            || get(args[19], &b[19], m, 1, names[19])) goto done;
    const double *x = data(&b[8]), *tail = data(&b[9]), *d = data(&b[10]);
    const double *theta = data(&b[11]), *u_sent = data(&b[12]), *c = data(&b[15]);
    double *x0 = data(&b[16]), *g = data(&b[17]), *lo = data(&b[18]), *hi = data(&b[19]);
    long status = -1;
    if (!all_finite(x, NB_) || !all_finite(tail, nx - NB_ - NU_) || !all_finite(d, ND_)
            || !all_finite(theta, NU_) || !all_finite(data(&b[13]), k2)
            || !all_finite(data(&b[14]), r2)) goto finish;
    double dt = c[0], clip = c[2], v[MAX_V];
    if (c[1] != 0.0) {
        const double *A = data(&b[5]), *B = data(&b[6]), *E = data(&b[7]);
        double now[MAX_X];
        memcpy(now, x, NB_ * sizeof(double));
        for (int i = 0; i < NU_; ++i) now[NB_ + i] = theta[i] - dt * u_sent[i];
        memcpy(now + NB_ + NU_, tail, (size_t)(nx - NB_ - NU_) * sizeof(double));
        for (Py_ssize_t i = 0; i < nx; ++i) {
            double s = 0.0;
            for (Py_ssize_t j = 0; j < nx; ++j) s += A[i * nx + j] * now[j];
            for (int j = 0; j < NU_; ++j) s += B[i * NU_ + j] * u_sent[j];
            double w = 0.0;
            for (int j = 0; j < ND_; ++j) w += E[i * ND_ + j] * d[j];
            v[i] = s + w;
        }
        if (!all_finite(v, nx)) goto finish;
    } else {
        memcpy(v, x, NB_ * sizeof(double));
        memcpy(v + NB_, theta, NU_ * sizeof(double));
        memcpy(v + NB_ + NU_, tail, (size_t)(nx - NB_ - NU_) * sizeof(double));
    }
    memcpy(x0, v, (size_t)nx * sizeof(double));
    memcpy(v + nx, d, ND_ * sizeof(double));
    memcpy(v + nw, data(&b[13]), (size_t)k2 * sizeof(double));
    memcpy(v + nw + k2, data(&b[14]), (size_t)r2 * sizeof(double));
    memcpy(g, data(&b[1]), (size_t)nz * sizeof(double));
    matvec_t(data(&b[0]), v, g, nz, cols, 1);
    double f[MAX_ROWS];
    matvec_t(data(&b[2]), v, f, m, nw, 0);
    if (!all_finite(g, nz) || !all_finite(f, m)) goto finish;
    const double *lo_c = data(&b[3]), *hi_c = data(&b[4]);
    for (Py_ssize_t i = 0; i < m; ++i) {        /* (no NaN here: comparisons clip) */
        double low = lo_c[i] - f[i], high = hi_c[i] - f[i];
        lo[i] = low < -clip ? -clip : (low > clip ? clip : low);
        hi[i] = high < -clip ? -clip : (high > clip ? clip : high);
    }
    status = 1;
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 20);
    return result;
}

PyDoc_STRVAR(mpc_qp_finish_doc,
"mpc_qp_finish(z, u_accept, umax, St, x0, d, theta, consts, plan, u, cmd) -> int\n"
"\n"
"The MPC's tick after its QP (MPC._c_qp_compute; CondensedQP._check, MPC._safe_command,\n"
"MPC.predict): the rates of the solution z (its first 2N values) within u_accept, clipped\n"
"to +-umax into u (2N), the plan's states [x0; S [x0, u, d]] into plan ((N+1) nx; St =\n"
"S^T, C-contiguous) and the bounded command of the first rate into cmd [rate (2),\n"
"angles (2), clamped] (consts = [dt, delay, umax (2), amax (2)], as mpc_tick). Returns 1;\n"
"0 if a rate is outside u_accept, -1 if z is not finite (nothing written then).");

static PyObject *mpc_qp_finish(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "mpc_qp_finish takes 11 arguments (%zd given)", nargs);
        return NULL;
    }
    enum { NU_ = 2, ND_ = 2 };
    Buf b[11] = {0};
    static const char *names[11] = {"z", "u_accept", "umax", "St", "x0", "d", "theta",
                                    "consts", "plan", "u", "cmd"};
    PyObject *result = NULL;
    if (get(args[0], &b[0], -1, 0, names[0]) || get(args[4], &b[4], -1, 0, names[4])
            || get(args[9], &b[9], -1, 1, names[9])) goto done;
    Py_ssize_t nz = length(&b[0]), nx = length(&b[4]), nu = length(&b[9]);
    Py_ssize_t horizon = nu / NU_, cols = nx + nu + ND_, rows = nx * horizon;
    if (nu < NU_ || nu % NU_ != 0 || nu > nz || nx < 1 || nx > MAX_X || cols > MAX_V
            || rows > MAX_UX) {
        PyErr_Format(PyExc_ValueError, "mpc_qp_finish: z %zd, u %zd, x0 %zd values: u even, "
                     "at most z; x0 at most %d", nz, nu, nx, MAX_X);
        goto done;
    }
    if (get(args[1], &b[1], nu, 0, names[1]) || get(args[2], &b[2], nu, 0, names[2])
            || get(args[3], &b[3], cols * rows, 0, names[3])
            || get(args[5], &b[5], ND_, 0, names[5]) || get(args[6], &b[6], NU_, 0, names[6])
            || get(args[7], &b[7], 6, 0, names[7])
            || get(args[8], &b[8], nx * (horizon + 1), 1, names[8])
            || get(args[10], &b[10], 5, 1, names[10])) goto done;
    const double *z = data(&b[0]), *accept = data(&b[1]), *umax_all = data(&b[2]);
    const double *x0 = data(&b[4]), *theta = data(&b[6]), *c = data(&b[7]);
    long status;
    if (!all_finite(z, nz)) {
        status = -1;
        goto finish;
    }
    if (!within(z, accept, nu)) {
        status = 0;
        goto finish;
    }
    double v[MAX_V], *u = data(&b[9]), *plan = data(&b[8]), *cmd = data(&b[10]);
    memcpy(v, x0, (size_t)nx * sizeof(double));
    for (Py_ssize_t i = 0; i < nu; ++i) {
        u[i] = clamp(z[i], -umax_all[i], umax_all[i]);
        v[nx + i] = u[i];
    }
    memcpy(v + nx + nu, data(&b[5]), ND_ * sizeof(double));
    memcpy(plan, x0, (size_t)nx * sizeof(double));
    matvec_t(data(&b[3]), v, plan + nx, rows, cols, 0);
    bounded_command(c, u, theta, cmd);
    status = 1;
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 11);
    return result;
}

/* A C-contiguous int32 buffer (the obstacle MPC's working sets and row indices); n < 0:
 * any length. */
static int get_i32(PyObject *obj, Buf *buf, Py_ssize_t n, int writable, const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &buf->view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: a C-contiguous int32 array%s is required", name,
                     writable ? " (writable)" : "");
        return -1;
    }
    buf->held = 1;
    const char *f = buf->view.format;
    if (buf->view.itemsize != 4 || f == NULL || (strcmp(f, "i") != 0 && strcmp(f, "=i") != 0
                                                 && strcmp(f, "l") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s: int32 required (format %s)", name, f ? f : "?");
        return -1;
    }
    if (n >= 0 && buf->view.len / 4 != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd values, expected %zd", name,
                     buf->view.len / 4, n);
        return -1;
    }
    return 0;
}

#define MAX_NODES 256 /* the longest horizon of obstacle_qp */

/* The keep-out rows' normals and bounds (ObstacleMPC.obstacle_rows): the guess (the plan's
 * rates shifted by one node, zero at the end; none if nplan == 0), the positions from
 * Pt = [Sx_pos | Sd_pos | Su_pos]^T, per node i the unit normal nrm[2i], nrm[2i+1] and the
 * bound lower[i] of n_i^T (Su_pos u)_i + s_i >= lower_i. Returns 0, or -1 if a bound is
 * not finite. */
static int keepout_core(const double *Pt, const double *consts, const double *x0,
                        Py_ssize_t nx, const double *d, const double *plan, Py_ssize_t nplan,
                        Py_ssize_t nu, double *nrm, double *lower) {
    enum { ND_ = 2 };
    double v[MAX_V], free_[2 * MAX_NODES], pbar[2 * MAX_NODES];
    memcpy(v, x0, (size_t)nx * sizeof(double));
    memcpy(v + nx, d, ND_ * sizeof(double));
    double *guess = v + nx + ND_;
    for (Py_ssize_t i = 0; i < nu; ++i) guess[i] = (nplan && i + 2 < nu) ? plan[i + 2] : 0.0;
    matvec_t(Pt, v, free_, nu, nx + ND_, 0);
    memcpy(pbar, free_, (size_t)nu * sizeof(double));
    matvec_t(Pt + (nx + ND_) * nu, guess, pbar, nu, nu, 1);
    const double cx = consts[0], cy = consts[1], r = consts[2];
    double ax = x0[0] - cx, ay = x0[2] - cy, an = sqrt(ax * ax + ay * ay);
    for (Py_ssize_t i = 0; i < nu / 2; ++i) {
        double rx = pbar[2 * i] - cx, ry = pbar[2 * i + 1] - cy, dist = hypot(rx, ry);
        double nxi, nyi, rhs;
        if (dist > 1e-9) {
            nxi = rx / dist;
            nyi = ry / dist;
            rhs = (r * r + dist * dist) / (2.0 * dist);
        } else {     /* a predicted position at the centre: push away from the ball */
            nxi = an > 1e-9 ? ax / an : 1.0;
            nyi = an > 1e-9 ? ay / an : 0.0;
            rhs = r;
        }
        nrm[2 * i] = nxi;
        nrm[2 * i + 1] = nyi;
        lower[i] = rhs - (nxi * (free_[2 * i] - cx) + nyi * (free_[2 * i + 1] - cy));
    }
    return all_finite(lower, nu / 2) ? 0 : -1;
}

/* A keep-out row's rate part: n_x Su_x + n_y Su_y (sx: the node's x row of Su_pos). */
static inline double keepout_entry(const double *sx, const double *sy, double nxi,
                                   double nyi, Py_ssize_t j) {
    return nxi * sx[j] + nyi * sy[j];
}

PyDoc_STRVAR(obstacle_keeps_doc,
"obstacle_keeps(Pt, Su, consts, x0, d, plan, u) -> int\n"
"\n"
"Whether the rates u (2N) keep every keep-out row with zero slacks\n"
"(ObstacleMPC._fast_plan_keeps: ObstacleMPC._keeps_out of ObstacleMPC.obstacle_rows),\n"
"the rows made as in obstacle_qp (the same arguments). Returns 1 or 0; -1 if an input or\n"
"a row's bound is not finite.");

static PyObject *obstacle_keeps(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "obstacle_keeps takes 7 arguments (%zd given)", nargs);
        return NULL;
    }
    enum { ND_ = 2 };
    Buf b[7] = {0};
    static const char *names[7] = {"Pt", "Su", "consts", "x0", "d", "plan", "u"};
    PyObject *result = NULL;
    if (get(args[3], &b[3], -1, 0, names[3]) || get(args[6], &b[6], -1, 0, names[6])
            || get(args[5], &b[5], -1, 0, names[5])) goto done;
    Py_ssize_t nx = length(&b[3]), nu = length(&b[6]), nplan = length(&b[5]);
    Py_ssize_t ncols = nx + ND_ + nu;
    if (nu < 2 || nu % 2 != 0 || nu / 2 > MAX_NODES || nx < 3 || nx > MAX_X
            || ncols > MAX_V || (nplan != 0 && nplan != nu)) {
        PyErr_Format(PyExc_ValueError, "obstacle_keeps: x0 %zd values (3 to %d), u %zd (2N, "
                     "even, N at most %d), plan %zd (0 or 2N)", nx, MAX_X, nu, MAX_NODES,
                     nplan);
        goto done;
    }
    if (get(args[0], &b[0], ncols * nu, 0, names[0]) || get(args[1], &b[1], nu * nu, 0, names[1])
            || get(args[2], &b[2], 4, 0, names[2]) || get(args[4], &b[4], ND_, 0, names[4]))
        goto done;
    const double *x0 = data(&b[3]), *d = data(&b[4]), *plan = data(&b[5]), *u = data(&b[6]);
    const double *Su = data(&b[1]);
    long status = -1;
    double nrm[2 * MAX_NODES], lower[MAX_NODES];
    if (!all_finite(x0, nx) || !all_finite(d, ND_) || !all_finite(plan, nplan)
            || !all_finite(data(&b[2]), 3) || !all_finite(u, nu)
            || keepout_core(data(&b[0]), data(&b[2]), x0, nx, d, plan, nplan, nu, nrm, lower))
        goto finish;
    status = 1;
    for (Py_ssize_t i = 0; i < nu / 2 && status; ++i) {
        const double *sx = Su + 2 * i * nu, *sy = sx + nu;
        double s = 0.0;
        for (Py_ssize_t j = 0; j < nu; ++j)
            s += keepout_entry(sx, sy, nrm[2 * i], nrm[2 * i + 1], j) * u[j];
        if (!(s >= lower[i])) status = 0;
    }
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 7);
    return result;
}

PyDoc_STRVAR(obstacle_qp_doc,
"obstacle_qp(Pt, Su, consts, x0, d, plan, Cs, reach, lo_s, hi_s, box_lo, box_hi, pad,\n"
"            n_s, lam, keep_last, row_src, n_p_last, rates, umax, c, lower, upper, keep,\n"
"            start) -> int\n"
"\n"
"The obstacle MPC's QP rows, DAQP's bounds and DAQP's start of a tick\n"
"(ObstacleMPC._c_keepout_qp; the same arithmetic as ObstacleMPC.obstacle_rows,\n"
"_with_rows and _obstacle_start). The guess is the previous plan's rates plan (2N; 0\n"
"values: none) shifted by one node, zero at the end; the positions predicted from [x0, d,\n"
"guess] by P = [Sx_pos | Sd_pos | Su_pos] (2N rows, x and y interleaved; Pt = P^T and Su =\n"
"Su_pos (2N, 2N), C-contiguous) give the keep-out rows round consts = [cx, cy, r, clip]\n"
"(unit normals; a position within 1e-9 of the centre takes the normal away from the\n"
"ball's x0[0], x0[2], or [1, 0]). The state rows Cs (m_s, n_qp) that some rate can\n"
"violate ((lo_s > -reach) | (hi_s < reach)) are kept, their indices written to keep (m_s\n"
"int32, the first n_k), padded with idle rows (Cs[0], no bounds) to n_p = min(ceil(n_k /\n"
"pad) pad, m_s), and followed by the N keep-out rows with their slack's column (n_s = 1:\n"
"one slack shared by the rows, n_s = N: one each; n_qp = n_z + n_s; bounds [lower,\n"
"none]): the first n_p + N rows of c (at least (m_s + N) n_qp values). lower, upper (at\n"
"least n_qp + m_s + N) get DAQP's bounds [box_lo, box_hi; the rows'] clipped to +-clip\n"
"(DAQP's bound for none). start (int32, the same size) gets DAQP's start: the last\n"
"tick's working set, the multipliers lam (n_qp + n_p_last + N; 0 values: none; > 0\n"
"upper, < 0 lower), its rates and state rows shifted by one tick (a rate's bound to the\n"
"next node's rate, the last kept; a state row's to that of row_src (m_s int32: per state\n"
"row the row of the state one step later) among the last QP's rows keep_last (int32)),\n"
"the slacks and keep-out rows where they were, unless rates (2N, the unconstrained plan)\n"
"passes a bound\n"
"opposite to the one the shifted set holds; else (and without lam) the slacks at their\n"
"lower bound (3), the rows inactive and the rates' bounds that rates reaches or leaves\n"
"(+-umax) active (1 upper, 3 lower).\n"
"Returns n_k; -1 if an input or a row's bound is not finite (the outputs then\n"
"undefined).");

static PyObject *obstacle_qp(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 25) {
        PyErr_Format(PyExc_TypeError, "obstacle_qp takes 25 arguments (%zd given)", nargs);
        return NULL;
    }
    enum { ND_ = 2, UPPER_ = 1, LOWER_ = 3 };
    Buf b[25] = {0};
    static const char *names[25] = {"Pt", "Su", "consts", "x0", "d", "plan", "Cs", "reach",
                                    "lo_s", "hi_s", "box_lo", "box_hi", "pad", "n_s", "lam",
                                    "keep_last", "row_src", "n_p_last", "rates", "umax", "c", "lower",
                                    "upper", "keep", "start"};
    PyObject *result = NULL;
    Py_ssize_t pad = PyLong_AsSsize_t(args[12]), ns = PyLong_AsSsize_t(args[13]);
    Py_ssize_t n_p_last = PyLong_AsSsize_t(args[17]);
    if ((pad == -1 || ns == -1 || n_p_last == -1) && PyErr_Occurred()) return NULL;
    if (get(args[3], &b[3], -1, 0, names[3]) || get(args[18], &b[18], -1, 0, names[18])
            || get(args[7], &b[7], -1, 0, names[7]) || get(args[5], &b[5], -1, 0, names[5])
            || get(args[6], &b[6], -1, 0, names[6]) || get(args[14], &b[14], -1, 0, names[14])
            || get_i32(args[15], &b[15], -1, 0, names[15])) goto done;
    Py_ssize_t nx = length(&b[3]), nu = length(&b[18]), ms = length(&b[7]);
    Py_ssize_t horizon = nu / 2, ncols = nx + ND_ + nu;
    Py_ssize_t nqp = ms > 0 ? length(&b[6]) / ms : 0, nz = nqp - ns;
    Py_ssize_t nlam = length(&b[14]), nkl = b[15].view.len / 4;
    if (nu < 2 || nu % 2 != 0 || horizon > MAX_NODES || nx < 3 || nx > MAX_X
            || ncols > MAX_V || ms < 1 || ms > MAX_ROWS || length(&b[6]) != ms * nqp
            || (ns != 1 && ns != horizon) || nz < nu || pad < 1
            || (length(&b[5]) != 0 && length(&b[5]) != nu)
            || (nlam != 0 && (n_p_last < nkl || n_p_last > ms
                              || nlam != nqp + n_p_last + horizon))) {
        PyErr_Format(PyExc_ValueError, "obstacle_qp: x0 %zd values (3 to %d), rates %zd "
                     "(2N, even, N at most %d), %zd state rows (1 to %d) of %zd values "
                     "(n_qp = n_z + n_s, n_z >= 2N), n_s %zd (1 or N), plan %zd (0 or 2N), "
                     "pad %zd (>= 1), lam %zd (0 or n_qp + n_p_last + N), keep_last %zd (at "
                     "most n_p_last %zd, "
                     "at most the state rows)", nx, MAX_X, nu, MAX_NODES, ms, MAX_ROWS,
                     ms > 0 ? length(&b[6]) / ms : 0, ns, length(&b[5]), pad, nlam, nkl,
                     n_p_last);
        goto done;
    }
    if (get(args[0], &b[0], ncols * nu, 0, names[0]) || get(args[1], &b[1], nu * nu, 0, names[1])
            || get(args[2], &b[2], 4, 0, names[2]) || get(args[4], &b[4], ND_, 0, names[4])
            || get(args[8], &b[8], ms, 0, names[8]) || get(args[9], &b[9], ms, 0, names[9])
            || get(args[10], &b[10], nqp, 0, names[10])
            || get(args[11], &b[11], nqp, 0, names[11])
            || get(args[19], &b[19], nu, 0, names[19])
            || get_i32(args[16], &b[16], ms, 0, names[16])
            || get(args[20], &b[20], -1, 1, names[20]) || get(args[21], &b[21], -1, 1, names[21])
            || get(args[22], &b[22], -1, 1, names[22])
            || get_i32(args[23], &b[23], ms, 1, names[23])
            || get_i32(args[24], &b[24], -1, 1, names[24])) goto done;
    Py_ssize_t total = nqp + ms + horizon;
    if (length(&b[20]) < (ms + horizon) * nqp || length(&b[21]) < total
            || length(&b[22]) < total || b[24].view.len / 4 < total) {
        PyErr_Format(PyExc_ValueError, "obstacle_qp: c %zd, lower %zd, upper %zd, start %zd "
                     "values: at least %zd, %zd, %zd, %zd", length(&b[20]), length(&b[21]),
                     length(&b[22]), b[24].view.len / 4, (ms + horizon) * nqp, total, total,
                     total);
        goto done;
    }
    const int *keep_last = (const int *)b[15].view.buf, *row_src = (const int *)b[16].view.buf;
    for (Py_ssize_t j = 0; j < nkl; ++j) {
        if (keep_last[j] < 0 || keep_last[j] >= ms) {
            PyErr_Format(PyExc_ValueError, "obstacle_qp: keep_last[%zd] = %d: a state row "
                         "(0 to %zd)", j, keep_last[j], ms - 1);
            goto done;
        }
    }
    for (Py_ssize_t j = 0; j < ms; ++j) {
        if (row_src[j] < 0 || row_src[j] >= ms) {
            PyErr_Format(PyExc_ValueError, "obstacle_qp: row_src[%zd] = %d: a state row "
                         "(0 to %zd)", j, row_src[j], ms - 1);
            goto done;
        }
    }
    const double *x0 = data(&b[3]), *d = data(&b[4]), *plan = data(&b[5]);
    const double *consts = data(&b[2]), *rates = data(&b[18]), *umax = data(&b[19]);
    const double *lo_s = data(&b[8]), *hi_s = data(&b[9]), *reach = data(&b[7]);
    const double *Cs = data(&b[6]), *Su = data(&b[1]), *Pt = data(&b[0]);
    const double *lam = data(&b[14]), *box_lo = data(&b[10]), *box_hi = data(&b[11]);
    double *c = data(&b[20]), *lower = data(&b[21]), *upper = data(&b[22]);
    int *keep = (int *)b[23].view.buf, *start = (int *)b[24].view.buf;
    long status = -1;
    if (!all_finite(x0, nx) || !all_finite(d, ND_) || !all_finite(plan, length(&b[5]))
            || !all_finite(consts, 3) || !all_finite(rates, nu)) goto finish;
    const double clip = consts[3];
    double nrm[2 * MAX_NODES], klow[MAX_NODES];
    if (keepout_core(Pt, consts, x0, nx, d, plan, length(&b[5]), nu, nrm, klow)) goto finish;
    /* The box, then the state rows that some rate can violate, padded with idle ones. */
    for (Py_ssize_t j = 0; j < nqp; ++j) {
        lower[j] = clamp(box_lo[j], -clip, clip);
        upper[j] = clamp(box_hi[j], -clip, clip);
    }
    double *lo = lower + nqp, *hi = upper + nqp;
    Py_ssize_t nk = 0;
    for (Py_ssize_t i = 0; i < ms; ++i) {
        if (lo_s[i] > -reach[i] || hi_s[i] < reach[i]) keep[nk++] = (int)i;
    }
    Py_ssize_t np_ = (nk + pad - 1) / pad * pad;
    if (np_ > ms) np_ = ms;
    for (Py_ssize_t j = 0; j < nk; ++j) {
        memcpy(c + j * nqp, Cs + (Py_ssize_t)keep[j] * nqp, (size_t)nqp * sizeof(double));
        lo[j] = clamp(lo_s[keep[j]], -clip, clip);
        hi[j] = clamp(hi_s[keep[j]], -clip, clip);
    }
    for (Py_ssize_t j = nk; j < np_; ++j) {
        memcpy(c + j * nqp, Cs, (size_t)nqp * sizeof(double));
        lo[j] = -clip;
        hi[j] = clip;
    }
    /* The keep-out rows: n_i^T (Su_pos u)_i + s_i >= lower_i. */
    for (Py_ssize_t i = 0; i < horizon; ++i) {
        double *row = c + (np_ + i) * nqp;
        const double *sx = Su + 2 * i * nu, *sy = sx + nu;
        for (Py_ssize_t j = 0; j < nu; ++j)
            row[j] = keepout_entry(sx, sy, nrm[2 * i], nrm[2 * i + 1], j);
        for (Py_ssize_t j = nu; j < nqp; ++j) row[j] = 0.0;
        row[nz + (ns == 1 ? 0 : i)] = 1.0;
        lo[np_ + i] = clamp(klow[i], -clip, clip);
        hi[np_ + i] = clip;
    }
    /* DAQP's start: the last QP's working set shifted by one tick, unless the plan turned
     * (ObstacleMPC._obstacle_start), else the unconstrained plan's. */
    Py_ssize_t nstart = nqp + np_ + horizon;
    memset(start, 0, (size_t)nstart * sizeof(int));
#define FLAG(l) ((l) > 0.0 ? UPPER_ : ((l) < 0.0 ? LOWER_ : 0))
    int shifted = 0;
    if (nlam) {
        shifted = 1;
        for (Py_ssize_t j = 0; j + ND_ < nu && shifted; ++j) {
            double held = lam[j + ND_];
            if ((rates[j] >= umax[j] && held < 0.0) || (rates[j] <= -umax[j] && held > 0.0))
                shifted = 0;
        }
    }
    if (shifted) {
        for (Py_ssize_t j = 0; j < nu; ++j) start[j] = FLAG(lam[j + ND_ < nu ? j + ND_ : j]);
        for (Py_ssize_t j = nu; j < nqp; ++j) start[j] = FLAG(lam[j]);   /* the slacks */
        if (nk && nkl) {
            int rows[MAX_ROWS];
            memset(rows, 0, (size_t)ms * sizeof(int));
            for (Py_ssize_t j = 0; j < nkl; ++j) rows[keep_last[j]] = FLAG(lam[nqp + j]);
            for (Py_ssize_t j = 0; j < nk; ++j) start[nqp + j] = rows[row_src[keep[j]]];
        }
        for (Py_ssize_t i = 0; i < horizon; ++i)     /* the keep-out rows: their node */
            start[nqp + np_ + i] = FLAG(lam[nqp + n_p_last + i]);
    } else {
        for (Py_ssize_t j = nu; j < nqp; ++j) start[j] = LOWER_;
        for (Py_ssize_t j = 0; j < nu; ++j) {
            if (rates[j] <= -umax[j]) start[j] = LOWER_;
            else if (rates[j] >= umax[j]) start[j] = UPPER_;
        }
    }
#undef FLAG
    status = (long)nk;
finish:
    result = PyLong_FromLong(status);
done:
    release(b, 25);
    return result;
}

static PyMethodDef methods[] = {
    {"mhe_fused", (PyCFunction)(void (*)(void))mhe_fused, METH_FASTCALL, mhe_fused_doc},
    {"affine_check", (PyCFunction)(void (*)(void))affine_check, METH_FASTCALL,
     affine_check_doc},
    {"kf_predict", (PyCFunction)(void (*)(void))kf_predict, METH_FASTCALL, kf_predict_doc},
    {"kf_correct", (PyCFunction)(void (*)(void))kf_correct, METH_FASTCALL, kf_correct_doc},
    {"window_gate", (PyCFunction)(void (*)(void))window_gate, METH_FASTCALL,
     window_gate_doc},
    {"kf_step", (PyCFunction)(void (*)(void))kf_step, METH_FASTCALL, kf_step_doc},
    {"mpc_tick", (PyCFunction)(void (*)(void))mpc_tick, METH_FASTCALL, mpc_tick_doc},
    {"mpc_qp_data", (PyCFunction)(void (*)(void))mpc_qp_data, METH_FASTCALL,
     mpc_qp_data_doc},
    {"mpc_qp_finish", (PyCFunction)(void (*)(void))mpc_qp_finish, METH_FASTCALL,
     mpc_qp_finish_doc},
    {"obstacle_qp", (PyCFunction)(void (*)(void))obstacle_qp, METH_FASTCALL,
     obstacle_qp_doc},
    {"obstacle_keeps", (PyCFunction)(void (*)(void))obstacle_keeps, METH_FASTCALL,
     obstacle_keeps_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "stewart.control._fastpath",
    "The control tick's numeric fast paths in C (see control/fastpath.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fastpath(void) { return PyModule_Create(&module); }
