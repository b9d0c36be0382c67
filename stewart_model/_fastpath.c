/* The physics' numeric fast paths in C (optional; stewart_model/fastpath.py).
 *
 * servo_ik: the corrected analytic IK (eq. 6) of stewart_model/kinematics/analytic.py for
 * one pose, the control tick's last step; chart_stage: a stage of the full model's RK4 on
 * the configuration space (stewart_model/dynamics/integrators.py, twelve per 5 ms of
 * simulated time). Each is the same arithmetic as lines of numpy, in one call instead of
 * ten to forty numpy calls: on this project's target (CPython, small matrices) each numpy
 * call costs 1-3 us of interpreter and dispatch, more than its arithmetic. Results agree
 * with the numpy code to rounding; tests/test_fastpath.py and tests/stewart_model/test_integrators.py
 * check them against it. The control kernels are in control/_fastpath.c.
 */
#include "_fastpath.h"

/* numpy's float remainder (the sign of the divisor), as np.remainder */
static double py_mod(double a, double b) {
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

PyDoc_STRVAR(servo_ik_doc,
"servo_ik(pose, plate, base, sin_rt, cos_rt, c0, inv_2arm, phi_sign, low, high, out)"
" -> bool\n"
"\n"
"The corrected eq. 6 for one pose (CorrectedIK.servo_angles): writes the six crank\n"
"angles into out (6,) and returns True, or False if a leg has no solution or an angle\n"
"is beyond [low, high] (out is then undefined). plate, base: (6, 3) row-major.");

static PyObject *servo_ik(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "servo_ik takes 11 arguments (%zd given)", nargs);
        return NULL;
    }
    double low = PyFloat_AsDouble(args[8]), high = PyFloat_AsDouble(args[9]);
    if ((low == -1.0 || high == -1.0) && PyErr_Occurred()) return NULL;
    Buf b[11] = {0};
    static const char *names[8] = {"pose", "plate", "base", "sin_rt", "cos_rt", "c0",
                                   "inv_2arm", "phi_sign"};
    static const Py_ssize_t sizes[8] = {6, 18, 18, 6, 6, 6, 6, 6};
    PyObject *result = NULL;
    for (int i = 0; i < 8; ++i) {
        if (get(args[i], &b[i], sizes[i], 0, names[i])) goto done;
    }
    if (get(args[10], &b[10], 6, 1, "out")) goto done;
    const double *pose = data(&b[0]), *plate = data(&b[1]), *base = data(&b[2]);
    const double *sin_rt = data(&b[3]), *cos_rt = data(&b[4]), *c0 = data(&b[5]);
    const double *inv_2arm = data(&b[6]), *phi_sign = data(&b[7]);
    double *q = data(&b[10]);
    double ca = cos(pose[3]), sa = sin(pose[3]), cb = cos(pose[4]), sb = sin(pose[4]);
    double cg = cos(pose[5]), sg = sin(pose[5]);
    double rot[9] = {cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa,
                     sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa,
                     -sb, cb * sa, cb * ca};
    int ok = 1;
    for (int leg = 0; leg < 6 && ok; ++leg) {
        double l[3];
        for (int r = 0; r < 3; ++r) {
            l[r] = rot[3 * r] * plate[3 * leg] + rot[3 * r + 1] * plate[3 * leg + 1]
                   + rot[3 * r + 2] * plate[3 * leg + 2] + pose[r] - base[3 * leg + r];
        }
        double a = -l[2];
        double bb = l[0] * sin_rt[leg] - l[1] * cos_rt[leg];
        double c = c0[leg] - (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]) * inv_2arm[leg];
        double ratio = c / hypot(a, bb);
        if (!(fabs(ratio) <= 1.0)) {
            ok = 0;
            break;
        }
        double angle = M_PI - asin(ratio) - phi_sign[leg] * atan2(bb, a);
        angle = py_mod(angle + M_PI, 2 * M_PI) - M_PI;
        if (!(angle >= low && angle <= high)) ok = 0;
        q[leg] = angle;
    }
    result = PyBool_FromLong(ok);
done:
    release(b, 11);
    return result;
}

PyDoc_STRVAR(chart_stage_doc,
"chart_stage(q0, x, v, q_out, u_out, lin_q, lin_v, n_lin, ff_q, ff_v, n_ff)\n"
"\n"
"One stage of RK4 on the configuration space (stewart_model/integrators.py,\n"
"ConfigurationChart.stage): q_out (nq,) = the configuration at chart coordinates x (nv,)\n"
"around q0 (nq,); u_out (nv,) = dx/dt for the velocity v (nv,) there. The joints with one\n"
"angle are q[lin_q + k], v[lin_v + k], k < n_lin; free-flyer j has q[ff_q[j] ..+7]\n"
"(position, quaternion x y z w) and v[ff_v[j] ..+6] (body linear, body angular);\n"
"ff_q, ff_v: float64 arrays of n_ff indices.");

static PyObject *chart_stage(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    (void)self;
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "chart_stage takes 11 arguments (%zd given)", nargs);
        return NULL;
    }
    Py_ssize_t lin_q = PyLong_AsSsize_t(args[5]), lin_v = PyLong_AsSsize_t(args[6]);
    Py_ssize_t n_lin = PyLong_AsSsize_t(args[7]), n_ff = PyLong_AsSsize_t(args[10]);
    if (PyErr_Occurred()) return NULL;
    Buf b[11] = {0};
    PyObject *result = NULL;
    if (get(args[0], &b[0], -1, 0, "q0") || get(args[1], &b[1], -1, 0, "x")
            || get(args[2], &b[2], -1, 0, "v") || get(args[3], &b[3], -1, 1, "q_out")
            || get(args[4], &b[4], -1, 1, "u_out") || get(args[8], &b[8], n_ff, 0, "ff_q")
            || get(args[9], &b[9], n_ff, 0, "ff_v")) goto done;
    Py_ssize_t nq = length(&b[0]), nv = length(&b[1]);
    if (length(&b[2]) != nv || length(&b[3]) != nq || length(&b[4]) != nv) {
        PyErr_SetString(PyExc_ValueError, "chart_stage: q0, q_out have nq values; x, v, "
                        "u_out nv");
        goto done;
    }
    if (n_lin < 0 || lin_q < 0 || lin_v < 0 || lin_q + n_lin > nq || lin_v + n_lin > nv) {
        PyErr_SetString(PyExc_ValueError, "chart_stage: joint block outside q or v");
        goto done;
    }
    const double *q0 = data(&b[0]), *x = data(&b[1]), *v = data(&b[2]);
    const double *ffq = data(&b[8]), *ffv = data(&b[9]);
    double *q = data(&b[3]), *u = data(&b[4]);
    for (Py_ssize_t k = 0; k < nq; ++k) q[k] = q0[k];
    for (Py_ssize_t k = 0; k < nv; ++k) u[k] = v[k];
    for (Py_ssize_t k = 0; k < n_lin; ++k) q[lin_q + k] += x[lin_v + k];
    for (Py_ssize_t j = 0; j < n_ff; ++j) {
        Py_ssize_t iq = (Py_ssize_t)ffq[j], iv = (Py_ssize_t)ffv[j];
        if (iq < 0 || iq + 7 > nq || iv < 0 || iv + 6 > nv) {
            PyErr_SetString(PyExc_ValueError, "chart_stage: free-flyer outside q or v");
            goto done;
        }
        const double *t = x + iv + 3, *w = v + iv + 3, *a = q0 + iq + 3;
        for (int i = 0; i < 3; ++i) q[iq + i] = q0[iq + i] + x[iv + i];
        /* R = R0 exp(theta): quaternion a * exp(theta / 2), normalised */
        double angle2 = t[0] * t[0] + t[1] * t[1] + t[2] * t[2], sh, ch;
        if (angle2 < 1e-12) {
            sh = 0.5 - angle2 / 48.0;
            ch = 1.0 - angle2 / 8.0;
        } else {
            double angle = sqrt(angle2);
            sh = sin(0.5 * angle) / angle;
            ch = cos(0.5 * angle);
        }
        double bx = sh * t[0], by = sh * t[1], bz = sh * t[2], bw = ch;
        double qx = a[3] * bx + a[0] * bw + a[1] * bz - a[2] * by;
        double qy = a[3] * by - a[0] * bz + a[1] * bw + a[2] * bx;
        double qz = a[3] * bz + a[0] * by - a[1] * bx + a[2] * bw;
        double qw = a[3] * bw - a[0] * bx - a[1] * by - a[2] * bz;
        double norm = sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
        qx /= norm; qy /= norm; qz /= norm; qw /= norm;
        q[iq + 3] = qx; q[iq + 4] = qy; q[iq + 5] = qz; q[iq + 6] = qw;
        double r[9] = {1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qz * qw),
                       2.0 * (qx * qz + qy * qw), 2.0 * (qx * qy + qz * qw),
                       1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qx * qw),
                       2.0 * (qx * qz - qy * qw), 2.0 * (qy * qz + qx * qw),
                       1.0 - 2.0 * (qx * qx + qy * qy)};
        const double *vl = v + iv;
        for (int i = 0; i < 3; ++i) {
            u[iv + i] = r[3 * i] * vl[0] + r[3 * i + 1] * vl[1] + r[3 * i + 2] * vl[2];
        }
        /* J_r(theta)^-1 w = w + [theta] w / 2 + c2 [theta]^2 w */
        double c2;
        if (angle2 < 1e-6) {
            c2 = 1.0 / 12.0 + angle2 / 720.0;
        } else {
            double angle = sqrt(angle2);
            c2 = 1.0 / angle2 - (1.0 + cos(angle)) / (2.0 * angle * sin(angle));
        }
        double c0 = t[1] * w[2] - t[2] * w[1], c1 = t[2] * w[0] - t[0] * w[2];
        double cz = t[0] * w[1] - t[1] * w[0];
        double d0 = t[1] * cz - t[2] * c1, d1 = t[2] * c0 - t[0] * cz;
        double d2 = t[0] * c1 - t[1] * c0;
        u[iv + 3] = w[0] + 0.5 * c0 + c2 * d0;
        u[iv + 4] = w[1] + 0.5 * c1 + c2 * d1;
        u[iv + 5] = w[2] + 0.5 * cz + c2 * d2;
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    release(b, 11);
    return result;
}

static PyMethodDef methods[] = {
    {"chart_stage", (PyCFunction)(void (*)(void))chart_stage, METH_FASTCALL,
     chart_stage_doc},
    {"servo_ik", (PyCFunction)(void (*)(void))servo_ik, METH_FASTCALL, servo_ik_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "stewart._fastpath",
    "The physics' numeric fast paths in C (see stewart_model/fastpath.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__fastpath(void) { return PyModule_Create(&module); }
