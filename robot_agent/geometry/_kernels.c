/* A follower's reference over its horizon in C: the leader's virtual vehicle C along the newest
 * plan (robot_agent/formation/reference.py, leader_motion), and the follower's offsets, path
 * frame and eqs. 4-5 at C's arc lengths (robot_agent/geometry/follower_reference.py); and the
 * leader's view of the path at its own virtual vehicle (robot_agent/control/leader.py: the
 * pose's errors and the curvature's fit over the horizon's reach). Each replaces some sixty
 * (the leader's, a dozen) numpy calls a control cycle, which after the loop's sleep cost 0.8 ms
 * (0.2 ms) where their arithmetic is microseconds (docs/performance.md). The Python modules own the meaning and
 * the checks, and hold the same arithmetic in numpy (a test compares the two on random cases);
 * these functions take contiguous float64 buffers of the sizes their docstrings give, check the
 * sizes, and raise ValueError on a mismatch. No numpy C API: the buffer protocol only. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

static int check_size(Py_buffer *buffer, Py_ssize_t expected, const char *name)
{
    if (buffer->len != expected) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, buffer->len, expected);
        return -1;
    }
    return 0;
}

/* numpy's float remainder (np.mod): the sign of the divisor. */
static double py_mod(double a, double b)
{
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0.0) != (mod < 0.0))
            mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* Angles folded into (-π, π], as robot_agent.geometry.angles.wrap_angles. */
static double wrap_angle(double angle) { return M_PI - py_mod(M_PI - angle, 2.0 * M_PI); }

PyDoc_STRVAR(leader_motion_doc,
"leader_motion(now, step, stamp, s, dt, rates, out_s, out_rates)\n\n"
"C's arc length [m] and rate [m/s] at the fleet times now + j step [s], j = 0 ... n - 1, along a\n"
"plan stamped stamp [s] at arc length s [m] with the piecewise-constant rates (float64, m)\n"
"[m/s] of its dt [s] steps, the last one held beyond them: written to out_s and out_rates\n"
"(float64, n each).");

static PyObject *leader_motion(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer rates, out_s, out_rates;
    double now, grid, stamp, s0, dt;
    if (!PyArg_ParseTuple(args, "dddddy*w*w*", &now, &grid, &stamp, &s0, &dt, &rates, &out_s, &out_rates))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = out_s.len / (Py_ssize_t)sizeof(double), m = rates.len / (Py_ssize_t)sizeof(double);
    if (m < 1 || !(dt > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "rates: at least one, of a step dt > 0");
        goto done;
    }
    if (check_size(&out_rates, out_s.len, "out_rates"))
        goto done;
    const double *rate = rates.buf;
    double *s_out = out_s.buf, *rate_out = out_rates.buf;
    /* numpy's cumsum of rates · dt, in its order: the running sum of the first `summed` terms,
     * carried on from one time to the next (they come in order) and begun again otherwise. */
    double cumulative = 0.0;
    Py_ssize_t summed = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double elapsed = (now + grid * (double)i) - stamp;
        elapsed = elapsed > 0.0 || isnan(elapsed) ? elapsed : 0.0; /* np.maximum: NaN stays NaN */
        double step = floor(elapsed / dt + 1e-9); /* a time on a grid line starts its interval */
        Py_ssize_t index = isnan(step) ? 0 : (step > (double)(m - 1) ? m - 1 : (Py_ssize_t)step);
        if (index < summed) {
            cumulative = 0.0;
            summed = 0;
        }
        for (; summed < index; summed++)
            cumulative += rate[summed] * dt;
        s_out[i] = s0 + cumulative + rate[index] * (elapsed - (double)index * dt);
        rate_out[i] = rate[index];
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&rates);
    PyBuffer_Release(&out_s);
    PyBuffer_Release(&out_rates);
    return result;
}

/* One offset coordinate (p or q) at s_c: value, d/ds_c, d²/ds_c² (OffsetProfile.evaluate). */
static void offset_at(double s, double initial, const double *ramps, Py_ssize_t count, double out[3])
{
    double value = initial, first = 0.0, second = 0.0;
    for (Py_ssize_t r = 0; r < count; r++) {
        double start = ramps[4 * r], end = ramps[4 * r + 1];
        double from = ramps[4 * r + 2], to = ramps[4 * r + 3];
        if (s > start && s < end) {
            double width = end - start, change = to - from;
            double sd = (s - start) / width;
            sd = sd < 0.0 ? 0.0 : (sd > 1.0 ? 1.0 : sd);
            double blend = pow(sd, 3.0) * (10.0 + sd * (-15.0 + 6.0 * sd)); /* eq. 3 */
            double blend_1 = 30.0 * (sd * sd) * ((1.0 - sd) * (1.0 - sd));
            double blend_2 = 60.0 * sd * (1.0 - sd) * (1.0 - 2.0 * sd);
            value = from + change * blend;
            first = change * blend_1 / width;
            second = change * blend_2 / (width * width);
        } else if (s >= end) {
            value = to;
        }
    }
    out[0] = value;
    out[1] = first;
    out[2] = second;
}

/* The path at arc length s (Path._evaluate): x, y, θ (folded), k, dk/ds. */
struct path_tables {
    const double *nodes, *spans, *coefficients; /* segments + 1, segments, segments × 5 × 6 */
    Py_ssize_t segments;
    double length;
    int closed;
    double start[3], end[3]; /* (x, y, θ) at the ends of an open path */
};

static void path_at(const struct path_tables *path, double s, double out[5])
{
    if (path->closed)
        s = py_mod(s, path->length);
    double clipped = s < 0.0 ? 0.0 : (s > path->length ? path->length : s);
    /* the last node at or before clipped (numpy's searchsorted, side "right", less one) */
    Py_ssize_t low = 0, high = path->segments + 1;
    while (low < high) {
        Py_ssize_t middle = (low + high) / 2;
        if (path->nodes[middle] <= clipped)
            low = middle + 1;
        else
            high = middle;
    }
    Py_ssize_t index = low - 1;
    if (index > path->segments - 1)
        index = path->segments - 1;
    if (index < 0)
        index = 0;
    double tau = (clipped - path->nodes[index]) / path->spans[index];
    const double *row = path->coefficients + 30 * index;
    for (int quantity = 0; quantity < 5; quantity++) {
        const double *c = row + 6 * quantity;
        double value = c[5];
        for (int k = 4; k >= 0; k--)
            value = value * tau + c[k];
        out[quantity] = value;
    }
    if (!path->closed && (s < 0.0 || s > path->length)) { /* straight on along the end tangent */
        const double *end = s < 0.0 ? path->start : path->end;
        double ds = s < 0.0 ? s : s - path->length;
        out[0] = end[0] + ds * cos(end[2]);
        out[1] = end[1] + ds * sin(end[2]);
        out[2] = end[2];
        out[3] = 0.0;
        out[4] = 0.0;
    }
    out[2] = wrap_angle(out[2]);
}

/* The path of the buffers (nodes, spans, coefficients, start, end) as the Python side gives
 * them (Path.tables), their sizes checked: 0, or -1 with ValueError set. */
static int path_of(struct path_tables *path, Py_buffer *nodes, Py_buffer *spans, Py_buffer *coefficients,
                   double length, int closed, Py_buffer *start, Py_buffer *end)
{
    const Py_ssize_t d = (Py_ssize_t)sizeof(double);
    Py_ssize_t segments = spans->len / d;
    if (check_size(nodes, (segments + 1) * d, "nodes") || check_size(coefficients, segments * 30 * d, "coefficients") ||
        check_size(start, 3 * d, "start") || check_size(end, 3 * d, "end"))
        return -1;
    if (segments < 1) {
        PyErr_SetString(PyExc_ValueError, "a path of at least one segment");
        return -1;
    }
    *path = (struct path_tables){nodes->buf, spans->buf, coefficients->buf, segments, length, closed, {0}, {0}};
    for (int k = 0; k < 3; k++) {
        path->start[k] = ((const double *)start->buf)[k];
        path->end[k] = ((const double *)end->buf)[k];
    }
    return 0;
}

PyDoc_STRVAR(follower_reference_doc,
"follower_reference(s_c, u_c, p_initial, p_ramps, q_initial, q_ramps, nodes, spans,\n"
"                   coefficients, length, closed, start, end, out)\n\n"
"A follower's reference (eqs. 4-5) where C is at s_c [m] moving at u_c [m/s] (float64, n each).\n"
"Its offsets p and q: an initial value [m] and ramps (float64, 4 per ramp: s_start, s_end [m],\n"
"start and end value [m]; eq. 3). The path: its nodes' arc lengths [m] (float64, segments + 1),\n"
"its segments' lengths (segments), their quintic coefficients in τ, lowest order first, for x,\n"
"y, θ, k and dk/ds (segments × 5 × 6), its length [m], closed (0 or 1), and the (x, y, θ) of\n"
"its start and end (float64, 3 each: an open path goes on straight beyond them). Writes the\n"
"rows σ, x, y, θ, u, ω, κ, p, q to out (float64, 9 × n). Returns whether x, y, θ, u and ω are\n"
"all finite.");

static PyObject *follower_reference(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer s_c, u_c, p_ramps, q_ramps, nodes, spans, coefficients, start, end, out;
    double p_initial, q_initial, length;
    int closed;
    if (!PyArg_ParseTuple(args, "y*y*dy*dy*y*y*y*dpy*y*w*", &s_c, &u_c, &p_initial, &p_ramps, &q_initial,
                          &q_ramps, &nodes, &spans, &coefficients, &length, &closed, &start, &end, &out))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t d = (Py_ssize_t)sizeof(double);
    Py_ssize_t n = s_c.len / d;
    struct path_tables path;
    if (check_size(&u_c, s_c.len, "u_c") || check_size(&out, 9 * n * d, "out") ||
        path_of(&path, &nodes, &spans, &coefficients, length, closed, &start, &end))
        goto done;
    if (p_ramps.len % (4 * d) || q_ramps.len % (4 * d)) {
        PyErr_SetString(PyExc_ValueError, "4 numbers a ramp");
        goto done;
    }
    const double *sc = s_c.buf, *uc = u_c.buf;
    double *o = out.buf;
    int finite = 1;
    for (Py_ssize_t i = 0; i < n; i++) {
        double p[3], q[3], frame[5];
        offset_at(sc[i], p_initial, p_ramps.buf, p_ramps.len / (4 * d), p);
        offset_at(sc[i], q_initial, q_ramps.buf, q_ramps.len / (4 * d), q);
        double progress = 1.0 + p[1]; /* dσ/ds_c */
        double sigma = sc[i] + p[0];
        double q1 = q[1] / progress;
        double q2 = (q[2] * progress - q[1] * p[2]) / pow(progress, 3.0); /* numpy's ** 3 */
        double u_p = uc[i] * progress;
        path_at(&path, sigma, frame);
        double k = frame[3], dk = frame[4];
        double along = 1.0 - k * q[0];
        double h_sq = along * along + q1 * q1;
        double h = sqrt(h_sq);
        double g = along * (-k * q1 - q[0] * dk) + q1 * q2;
        double a = -2.0 * k * q1 - q[0] * dk - along * g / h_sq;
        double b = k - k * k * q[0] + q2 - q1 * g / h_sq;
        double sign = b > 0.0 ? 1.0 : (b < 0.0 ? -1.0 : (b == 0.0 ? 0.0 : b)); /* np.sign: NaN stays */
        double kappa = sign * sqrt(a * a + b * b) / h_sq;
        double u = h * u_p;       /* eq. 4 */
        double omega = kappa * u; /* eq. 5 */
        o[i] = sigma;
        o[n + i] = frame[0] - q[0] * sin(frame[2]);
        o[2 * n + i] = frame[1] + q[0] * cos(frame[2]);
        o[3 * n + i] = wrap_angle(frame[2] + atan2(q1, along));
        o[4 * n + i] = u;
        o[5 * n + i] = omega;
        o[6 * n + i] = kappa;
        o[7 * n + i] = p[0];
        o[8 * n + i] = q[0];
        for (int row = 1; row < 6; row++)
            finite = finite && isfinite(o[row * n + i]);
    }
    result = PyBool_FromLong(finite);
done:
    PyBuffer_Release(&s_c);
    PyBuffer_Release(&u_c);
    PyBuffer_Release(&p_ramps);
    PyBuffer_Release(&q_ramps);
    PyBuffer_Release(&nodes);
    PyBuffer_Release(&spans);
    PyBuffer_Release(&coefficients);
    PyBuffer_Release(&start);
    PyBuffer_Release(&end);
    PyBuffer_Release(&out);
    return result;
}

PyDoc_STRVAR(path_window_doc,
"path_window(x, y, theta, s, reach, fractions, fit, nodes, spans, coefficients, length, closed,\n"
"            start, end, out)\n\n"
"The leader's view of the path at its virtual vehicle (robot_agent/control/leader.py): the\n"
"pose (x, y, theta) [m, m, rad] in the path frame at arc length s [m], and the curvature\n"
"k [1/m] over the arc [s, s + reach] fitted by a polynomial. fractions (float64, m) are the fit's\n"
"nodes as fractions of reach, fit (float64, d × m, row-major) the matrix from k at those nodes\n"
"to the d coefficients, written to out (float64, d). The path as follower_reference takes it.\n"
"Returns (x_e, y_e, θ_e, x_r, y_r, θ_r, k_r): the errors (eq. 2) [m, m, rad] and the path's\n"
"point, heading and curvature at s.");

static PyObject *path_window(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer fractions, fit, nodes, spans, coefficients, start, end, out;
    double x, y, theta, s, reach, length;
    int closed;
    if (!PyArg_ParseTuple(args, "dddddy*y*y*y*y*dpy*y*w*", &x, &y, &theta, &s, &reach, &fractions, &fit, &nodes,
                          &spans, &coefficients, &length, &closed, &start, &end, &out))
        return NULL;
    PyObject *result = NULL;
    const Py_ssize_t d = (Py_ssize_t)sizeof(double);
    Py_ssize_t m = fractions.len / d, count = out.len / d;
    struct path_tables path;
    if (check_size(&fit, count * m * d, "fit") ||
        path_of(&path, &nodes, &spans, &coefficients, length, closed, &start, &end))
        goto done;
    if (m < 1) {
        PyErr_SetString(PyExc_ValueError, "at least one node");
        goto done;
    }
    double frame[5];
    path_at(&path, s, frame);
    double c = cos(frame[2]), sn = sin(frame[2]), dx = x - frame[0], dy = y - frame[1];
    const double *f = fractions.buf, *matrix = fit.buf;
    double *o = out.buf;
    for (Py_ssize_t j = 0; j < count; j++)
        o[j] = 0.0;
    for (Py_ssize_t i = 0; i < m; i++) {
        double sample[5];
        path_at(&path, s + reach * f[i], sample);
        for (Py_ssize_t j = 0; j < count; j++)
            o[j] += matrix[j * m + i] * sample[3];
    }
    result = Py_BuildValue("(ddddddd)", c * dx + sn * dy, -sn * dx + c * dy, wrap_angle(theta - frame[2]), frame[0],
                           frame[1], frame[2], frame[3]);
done:
    PyBuffer_Release(&fractions);
    PyBuffer_Release(&fit);
    PyBuffer_Release(&nodes);
    PyBuffer_Release(&spans);
    PyBuffer_Release(&coefficients);
    PyBuffer_Release(&start);
    PyBuffer_Release(&end);
    PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"leader_motion", leader_motion, METH_VARARGS, leader_motion_doc},
    {"follower_reference", follower_reference, METH_VARARGS, follower_reference_doc},
    {"path_window", path_window, METH_VARARGS, path_window_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernels", "A follower's reference and the leader's path window in C (robot_agent/geometry/_kernels.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
