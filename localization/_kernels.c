/* The per-frame loops of the localization in C: a frame's line crossings along the extractor's
 * rays (localization/lines.py), the edge of the robot's body along rays (localization/mirror.py),
 * and the particle filter's motion update, weighting by the likelihood field and cluster
 * estimate (localization/mcl.py). Each replaces a few dozen numpy and OpenCV calls by one loop,
 * which matters after the camera thread's sleep between frames, when every call's first run is
 * slow (docs/performance.md). The Python modules own the meaning and the checks; these functions
 * take contiguous buffers (numpy arrays) of the types and sizes their docstrings give, check the
 * sizes, and raise ValueError on a mismatch. No numpy C API: the buffer protocol only. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

static int check_size(Py_buffer *buffer, Py_ssize_t expected, const char *name)
{
    if (buffer->len != expected) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, buffer->len, expected);
        return -1;
    }
    return 0;
}

static inline uint8_t u8_min(uint8_t a, uint8_t b) { return a < b ? a : b; }
static inline uint8_t u8_max(uint8_t a, uint8_t b) { return a > b ? a : b; }

PyDoc_STRVAR(crossings_doc,
"crossings(frame, pixels, rays, samples, white_min, white_max_spread, green_min, green_margin,\n"
"          max_run, gap, distances, cos, sin, out_rays, out_centres, out_points)\n"
"          -> (crossings, points, brightness)\n\n"
"The line crossings of a BGR uint8 frame along rays of samples: pixels is int64 (rays, samples)\n"
"flat pixel indices into the frame; a sample is white when every channel >= white_min and the\n"
"channels' spread <= white_max_spread, green when G >= green_min and G - max(B, R) >=\n"
"green_margin (saturating at 0; with a margin of 0, G >= max(B, R)). A crossing is a run of\n"
"white samples [start, stop) no longer than max_run[min(start, samples - 1)] (float64,\n"
"samples), with a green sample within gap samples before start and one within gap samples from\n"
"stop, on the same ray. Writes each crossing's ray (int64) and centre 0.5 (start + stop - 1)\n"
"(float64, a sample index) to out_rays and out_centres (each rays * samples long), ray by ray\n"
"and along each ray. Each crossing's ground distance, distances (float64, samples) at its centre\n"
"(linear between samples), gives with its ray's cos and sin (float64, rays) a point (x, y) [m] in\n"
"the robot frame: those of a finite distance are written to out_points (float64, rays * samples\n"
"* 2). Returns the counts of crossings and points and the mean of the samples' B, G and R.");

static PyObject *crossings(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer frame, pixels, max_run, distances, cosines, sines, out_rays, out_centres, out_points;
    Py_ssize_t rays, samples, gap;
    int white_min, white_spread, green_min, green_margin;
    if (!PyArg_ParseTuple(args, "y*y*nniiiiy*ny*y*y*w*w*w*", &frame, &pixels, &rays, &samples, &white_min,
                          &white_spread, &green_min, &green_margin, &max_run, &gap, &distances, &cosines,
                          &sines, &out_rays, &out_centres, &out_points))
        return NULL;
    PyObject *result = NULL;
    uint8_t *classes = NULL;
    Py_ssize_t total = rays * samples;
    if (rays < 0 || samples < 1 || gap < 0) {
        PyErr_SetString(PyExc_ValueError, "crossings: rays >= 0, samples >= 1 and gap >= 0");
        goto done;
    }
    if (check_size(&pixels, total * 8, "pixels") || check_size(&max_run, samples * 8, "max_run")
        || check_size(&distances, samples * 8, "distances") || check_size(&cosines, rays * 8, "cos")
        || check_size(&sines, rays * 8, "sin") || check_size(&out_rays, total * 8, "out_rays")
        || check_size(&out_centres, total * 8, "out_centres") || check_size(&out_points, total * 16, "out_points"))
        goto done;
    if (frame.len % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "crossings: the frame is not of 3-byte pixels");
        goto done;
    }
    classes = PyMem_Malloc(total > 0 ? (size_t)total : 1);  /* bit 0 white, bit 1 green (both may be set) */
    if (classes == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const uint8_t *image = frame.buf;
    const int64_t *index = pixels.buf;
    const double *longest = max_run.buf;
    int64_t *found_ray = out_rays.buf;
    double *found_centre = out_centres.buf, *point = out_points.buf;
    const double *distance = distances.buf, *cos_ray = cosines.buf, *sin_ray = sines.buf;
    Py_ssize_t pixel_count = frame.len / 3, count = 0, points = 0;
    double channels = 0.0;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    uint64_t sum = 0;
    for (Py_ssize_t k = 0; k < total; k++) {
        int64_t at = index[k];
        if (at < 0 || at >= pixel_count) {
            bad = 1;
            break;
        }
        const uint8_t *p = image + 3 * at;
        uint8_t b = p[0], g = p[1], r = p[2];
        sum += (uint64_t)b + g + r;
        uint8_t low = u8_min(u8_min(b, g), r), high = u8_max(u8_max(b, g), r), other = u8_max(b, r);
        int white = low >= white_min && high - low <= white_spread;
        int greener = green_margin > 0 ? (g > other ? g - other : 0) >= green_margin : g >= other;
        classes[k] = (uint8_t)(white | (g >= green_min && greener) << 1);
    }
    if (!bad) {
        for (Py_ssize_t ray = 0; ray < rays; ray++) {
            const uint8_t *c = classes + ray * samples;
            Py_ssize_t start = 0;
            while (start < samples) {
                if (!(c[start] & 1)) {
                    start++;
                    continue;
                }
                Py_ssize_t stop = start;
                while (stop < samples && (c[stop] & 1))
                    stop++;
                int before = 0, after = 0;
                for (Py_ssize_t s = start - gap; s < start; s++)
                    before |= s >= 0 && (c[s] & 2);
                for (Py_ssize_t s = stop; s < stop + gap; s++)
                    after |= s < samples && (c[s] & 2);
                Py_ssize_t at = start < samples - 1 ? start : samples - 1;
                if (before && after && (double)(stop - start) <= longest[at]) {
                    double centre = 0.5 * (double)(start + stop - 1);
                    found_ray[count] = ray;
                    found_centre[count] = centre;
                    count++;
                    /* numpy.interp's value on samples spaced by one */
                    Py_ssize_t below = (Py_ssize_t)centre;
                    double part = centre - (double)below, ground = distance[below];
                    if (part > 0.0)
                        ground += part * (distance[below + 1] - distance[below]);
                    if (isfinite(ground)) {
                        point[2 * points] = ground * cos_ray[ray];
                        point[2 * points + 1] = ground * sin_ray[ray];
                        points++;
                    }
                }
                start = stop;
            }
        }
        channels = total > 0 ? (double)sum / (3.0 * (double)total) : 0.0;
    }
    Py_END_ALLOW_THREADS
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "crossings: a pixel index outside the frame");
        goto done;
    }
    result = Py_BuildValue("nnd", count, points, channels);
done:
    PyMem_Free(classes);
    PyBuffer_Release(&frame);
    PyBuffer_Release(&pixels);
    PyBuffer_Release(&max_run);
    PyBuffer_Release(&distances);
    PyBuffer_Release(&cosines);
    PyBuffer_Release(&sines);
    PyBuffer_Release(&out_rays);
    PyBuffer_Release(&out_centres);
    PyBuffer_Release(&out_points);
    return result;
}

PyDoc_STRVAR(weigh_doc,
"weigh(particles, weights, points, dx, dy, dtheta, max_range, max_points, band_edges, rasters,\n"
"      rows, cols, x0, y0, inverse, log_floor, log_step) -> (used, average, sum_of_squares)\n\n"
"The measurement update of the particles' weights by the line points (eq. of the likelihood\n"
"field, localization/mcl.py): particles float64 (n, 3) x, y [m], theta [rad] in the world\n"
"frame; weights float64 (n), updated in place; points float64 (k, 2) [m] in the robot frame\n"
"of their frame's capture, carried into the robot's frame moved by (dx, dy, dtheta) since (in\n"
"the earlier frame: p' = R(-dtheta) (p - (dx, dy)), as localization/se2.py's into_later_frame;\n"
"not at all when the three are 0). The points used are those within max_range [m] of the\n"
"robot, in their order, and of more\n"
"than max_points of them the max_points evenly spaced (index j * (count - 1) // (max_points -\n"
"1)); each is looked up in the raster of its range band: the number of band_edges (float64,\n"
"ascending [m]) below its range. rasters uint8 (bands, rows, cols), the quantized\n"
"log-likelihood of a cell, log = log_floor + log_step * value; the raster's cell (0, 0) is at\n"
"(x0, y0) [m], inverse its cells per metre. Each point seen from each particle is looked up in\n"
"its band's raster at the nearest cell (rounded half to even; off the raster, its edge), and\n"
"summed per particle: its log-weight. Returns the count m of points used (0: the weights are\n"
"left as they were), the weighted mean, under the old weights, of each particle's per-point\n"
"likelihood exp(log_weight / m), and the sum of the squares of the new weights (normalized, or\n"
"all 1/n when their total is not positive and finite).");

static PyObject *weigh(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer particles, weights, points, edges, rasters;
    Py_ssize_t max_points, rows, cols;
    double dx, dy, dtheta, max_range, x0, y0, inverse, log_floor, log_step;
    if (!PyArg_ParseTuple(args, "y*w*y*ddddny*y*nnddddd", &particles, &weights, &points, &dx, &dy, &dtheta,
                          &max_range, &max_points, &edges, &rasters, &rows, &cols, &x0, &y0, &inverse, &log_floor,
                          &log_step))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = weights.len / 8, count = points.len / 16, edge_count = edges.len / 8;
    Py_ssize_t cells = rows * cols;
    uint8_t *band = NULL;
    Py_ssize_t *kept = NULL;
    double *all = NULL, *range = NULL, *seen = NULL, *log_weight = NULL;
    if (rows < 1 || cols < 1 || n < 1 || max_points < 1) {
        PyErr_SetString(PyExc_ValueError, "weigh: rows, cols, particles and max_points must be >= 1");
        goto done;
    }
    if (check_size(&particles, n * 24, "particles") || check_size(&weights, n * 8, "weights")
        || check_size(&points, count * 16, "points") || check_size(&edges, edge_count * 8, "band_edges"))
        goto done;
    if (rasters.len % cells != 0 || rasters.len / cells < edge_count + 1) {
        PyErr_SetString(PyExc_ValueError, "weigh: rasters are not of rows * cols cells, one per band");
        goto done;
    }
    const double *edge = edges.buf;
    /* The points carried into the later frame; those within range, then evenly thinned to
     * max_points: their indices into all. */
    kept = PyMem_Malloc((size_t)(count > 0 ? count : 1) * sizeof(Py_ssize_t));
    range = PyMem_Malloc((size_t)(count > 0 ? count : 1) * sizeof(double));
    all = PyMem_Malloc((size_t)(count > 0 ? count : 1) * 2 * sizeof(double));
    if (kept == NULL || range == NULL || all == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *given = points.buf;
    if (dx == 0.0 && dy == 0.0 && dtheta == 0.0) {
        for (Py_ssize_t j = 0; j < 2 * count; j++)
            all[j] = given[j];
    } else {
        double c = cos(dtheta), s = sin(dtheta);
        for (Py_ssize_t j = 0; j < count; j++) {
            double sx = given[2 * j] - dx, sy = given[2 * j + 1] - dy;
            all[2 * j] = c * sx + s * sy;
            all[2 * j + 1] = -s * sx + c * sy;
        }
    }
    Py_ssize_t within = 0;
    for (Py_ssize_t j = 0; j < count; j++) {
        double r = hypot(all[2 * j], all[2 * j + 1]);
        if (r <= max_range) {
            kept[within] = j;
            range[within++] = r;
        }
    }
    Py_ssize_t m = within > max_points ? max_points : within;
    if (m == 0) {
        result = Py_BuildValue("ndd", (Py_ssize_t)0, 0.0, 0.0);
        goto done;
    }
    seen = PyMem_Malloc((size_t)m * 2 * sizeof(double));  /* the points used, in raster cells */
    band = PyMem_Malloc((size_t)m);
    log_weight = PyMem_Malloc((size_t)n * sizeof(double));  /* each particle's */
    if (seen == NULL || band == NULL || log_weight == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t divisor = max_points - 1 > 1 ? max_points - 1 : 1;
    for (Py_ssize_t j = 0; j < m; j++) {
        Py_ssize_t pick = within > max_points ? (Py_ssize_t)((long long)j * (within - 1) / divisor) : j;
        Py_ssize_t b = 0;
        while (b < edge_count && edge[b] < range[pick])  /* numpy's searchsorted, side "left" */
            b++;
        band[j] = (uint8_t)b;
        seen[2 * j] = all[2 * kept[pick]] * inverse;
        seen[2 * j + 1] = all[2 * kept[pick] + 1] * inverse;
    }
    const double *pose = particles.buf;
    const uint8_t *raster = rasters.buf;
    double *w = weights.buf;
    double average = 0.0, squares = 0.0;
    Py_BEGIN_ALLOW_THREADS
    double highest = -INFINITY;
    for (Py_ssize_t i = 0; i < n; i++) {
        double c = cos(pose[3 * i + 2]), s = sin(pose[3 * i + 2]);
        double col0 = (pose[3 * i] - x0) * inverse, row0 = (pose[3 * i + 1] - y0) * inverse;
        uint64_t quantized = 0;
        for (Py_ssize_t j = 0; j < m; j++) {
            double px = seen[2 * j], py = seen[2 * j + 1];
            double u = c * px - s * py + col0, v = s * px + c * py + row0;
            /* lrint: to nearest, half to even (the default rounding mode); beyond a long's range
             * (a particle absurdly far off) clamped first */
            long col = lrint(u < -1e9 ? -1e9 : (u > 1e9 ? 1e9 : u));
            long row = lrint(v < -1e9 ? -1e9 : (v > 1e9 ? 1e9 : v));
            col = col < 0 ? 0 : (col >= cols ? cols - 1 : col);
            row = row < 0 ? 0 : (row >= rows ? rows - 1 : row);
            quantized += raster[band[j] * cells + row * cols + col];
        }
        log_weight[i] = (double)m * log_floor + log_step * (double)quantized;
        if (log_weight[i] > highest)
            highest = log_weight[i];
    }
    double total = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        average += w[i] * exp(log_weight[i] / (double)m);
        w[i] *= exp(log_weight[i] - highest);
        total += w[i];
    }
    int usable = total > 0.0 && isfinite(total);
    for (Py_ssize_t i = 0; i < n; i++) {
        w[i] = usable ? w[i] / total : 1.0 / (double)n;
        squares += w[i] * w[i];
    }
    Py_END_ALLOW_THREADS
    result = Py_BuildValue("ndd", m, average, squares);
done:
    PyMem_Free(kept);
    PyMem_Free(range);
    PyMem_Free(all);
    PyMem_Free(seen);
    PyMem_Free(band);
    PyMem_Free(log_weight);
    PyBuffer_Release(&particles);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&points);
    PyBuffer_Release(&edges);
    PyBuffer_Release(&rasters);
    return result;
}

/* numpy's pi - mod(pi - angle, 2 pi): the angle in (-pi, pi] (localization/mcl.py's _wrap) */
static inline double wrap(double angle)
{
    double turn = 2.0 * M_PI, rest = fmod(M_PI - angle, turn);
    if (rest != 0.0 && rest < 0.0)
        rest += turn;
    return M_PI - rest;
}

PyDoc_STRVAR(move_doc,
"move(particles, noise, dx, dy, dtheta, sigma_trans, sigma_strafe, sigma_rot)\n\n"
"The motion update of the particles (float64 (n, 3) x, y [m], theta [rad], world frame; in\n"
"place): each moves by the body-frame displacement (dx, dy, dtheta) plus its noise, the\n"
"standard normal draws noise (float64 (3, n)) scaled by the sigmas, in its own frame; its\n"
"heading wrapped to (-pi, pi].");

static PyObject *move(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer particles, noise;
    double dx, dy, dtheta, sigma_trans, sigma_strafe, sigma_rot;
    if (!PyArg_ParseTuple(args, "w*y*dddddd", &particles, &noise, &dx, &dy, &dtheta, &sigma_trans,
                          &sigma_strafe, &sigma_rot))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = particles.len / 24;
    if (check_size(&particles, n * 24, "particles") || check_size(&noise, n * 24, "noise"))
        goto done;
    double *pose = particles.buf;
    const double *draw = noise.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        double step_x = dx + sigma_trans * draw[i], step_y = dy + sigma_strafe * draw[n + i];
        double turn = dtheta + sigma_rot * draw[2 * n + i];
        double c = cos(pose[3 * i + 2]), s = sin(pose[3 * i + 2]);
        pose[3 * i] += c * step_x - s * step_y;
        pose[3 * i + 1] += s * step_x + c * step_y;
        pose[3 * i + 2] = wrap(pose[3 * i + 2] + turn);
    }
    Py_END_ALLOW_THREADS
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&particles);
    PyBuffer_Release(&noise);
    return result;
}

PyDoc_STRVAR(cluster_doc,
"cluster(particles, weights, radius, heading_tolerance, covariance) -> (best, total, dx, dy, dtheta)\n\n"
"The cluster about the heaviest particle (the first of the largest weight, its index best): the\n"
"particles (float64 (n, 3)) within radius [m] and heading_tolerance [rad] of it. total: the sum\n"
"of their weights (float64 (n)); (dx, dy) their weighted mean offset from it, dtheta the circular\n"
"mean of their heading offsets; covariance (float64 (3, 3), written) the weighted covariance of\n"
"their offsets about that mean. A cluster of no weight gives total 0 and not-a-number means.");

static PyObject *cluster(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer particles, weights, covariance;
    double radius, tolerance;
    if (!PyArg_ParseTuple(args, "y*y*ddw*", &particles, &weights, &radius, &tolerance, &covariance))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t n = weights.len / 8;
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "cluster: no particles");
        goto done;
    }
    if (check_size(&particles, n * 24, "particles") || check_size(&weights, n * 8, "weights")
        || check_size(&covariance, 72, "covariance"))
        goto done;
    const double *pose = particles.buf, *w = weights.buf;
    double *cov = covariance.buf;
    Py_ssize_t best = 0;
    double total = 0.0, dx = NAN, dy = NAN, dtheta = NAN;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 1; i < n; i++)
        if (w[i] > w[best])
            best = i;
    const double bx = pose[3 * best], by = pose[3 * best + 1], bt = pose[3 * best + 2];
    double radius2 = radius * radius, sx = 0.0, sy = 0.0, ss = 0.0, sc = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double ox = pose[3 * i] - bx, oy = pose[3 * i + 1] - by, ot = wrap(pose[3 * i + 2] - bt);
        if (ox * ox + oy * oy < radius2 && fabs(ot) < tolerance) {
            total += w[i];
            sx += w[i] * ox, sy += w[i] * oy, ss += w[i] * sin(ot), sc += w[i] * cos(ot);
        }
    }
    for (int k = 0; k < 9; k++)
        cov[k] = 0.0;
    if (total > 0.0) {
        dx = sx / total, dy = sy / total, dtheta = atan2(ss / total, sc / total);
        for (Py_ssize_t i = 0; i < n; i++) {
            double ox = pose[3 * i] - bx, oy = pose[3 * i + 1] - by, ot = wrap(pose[3 * i + 2] - bt);
            if (!(ox * ox + oy * oy < radius2 && fabs(ot) < tolerance))
                continue;
            double share = w[i] / total, r[3] = {ox - dx, oy - dy, ot - dtheta};
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    cov[3 * a + b] += share * r[a] * r[b];
        }
    }
    Py_END_ALLOW_THREADS
    result = Py_BuildValue("ndddd", best, total, dx, dy, dtheta);
done:
    PyBuffer_Release(&particles);
    PyBuffer_Release(&weights);
    PyBuffer_Release(&covariance);
    return result;
}

PyDoc_STRVAR(first_bright_doc,
"first_bright(frame, pixels, rays, samples, brightness, out) -> found\n\n"
"Along rays of samples of a BGR uint8 frame (pixels int64 (rays, samples), flat pixel indices\n"
"into it), the first sample of each ray with a channel above brightness: its index along the\n"
"ray, or -1 for none, written to out (int64, rays). Returns how many rays found one (the edge of\n"
"the robot's dark body, localization/mirror.py).");

static PyObject *first_bright(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer frame, pixels, out;
    Py_ssize_t rays, samples;
    int brightness;
    if (!PyArg_ParseTuple(args, "y*y*nniw*", &frame, &pixels, &rays, &samples, &brightness, &out))
        return NULL;
    PyObject *result = NULL;
    if (rays < 0 || samples < 0) {
        PyErr_SetString(PyExc_ValueError, "first_bright: rays and samples must be >= 0");
        goto done;
    }
    if (check_size(&pixels, rays * samples * 8, "pixels") || check_size(&out, rays * 8, "out"))
        goto done;
    if (frame.len % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "first_bright: the frame is not of 3-byte pixels");
        goto done;
    }
    const uint8_t *image = frame.buf;
    const int64_t *index = pixels.buf;
    int64_t *first = out.buf;
    Py_ssize_t pixel_count = frame.len / 3, found = 0;
    for (Py_ssize_t k = 0; k < rays * samples; k++) {
        if (index[k] < 0 || index[k] >= pixel_count) {
            PyErr_SetString(PyExc_ValueError, "first_bright: a pixel index is outside the frame");
            goto done;
        }
    }
    for (Py_ssize_t r = 0; r < rays; r++) {
        first[r] = -1;
        for (Py_ssize_t j = 0; j < samples; j++) {
            const uint8_t *bgr = image + 3 * index[r * samples + j];
            if (bgr[0] > brightness || bgr[1] > brightness || bgr[2] > brightness) {
                first[r] = j;
                found++;
                break;
            }
        }
    }
    result = PyLong_FromSsize_t(found);
done:
    PyBuffer_Release(&frame);
    PyBuffer_Release(&pixels);
    PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"crossings", crossings, METH_VARARGS, crossings_doc},
    {"weigh", weigh, METH_VARARGS, weigh_doc},
    {"move", move, METH_VARARGS, move_doc},
    {"cluster", cluster, METH_VARARGS, cluster_doc},
    {"first_bright", first_bright, METH_VARARGS, first_bright_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "localization._kernels",
    "The localization's per-frame loops in C (see localization/_kernels.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&module); }
