/* The simulated camera's per-frame loop in C (drivers/sim/camera.py): the 3 x 3 blur of a
 * frame at the pixels its consumer reads, from the drawn pixels around them, written into the
 * frame. It stands in for scattering every drawn pixel into a whole frame and blurring all of
 * it (OpenCV's GaussianBlur), which after the camera thread's sleep between frames took most
 * of a frame's render (docs/performance.md). The Python module owns the meaning and the checks;
 * this function takes contiguous buffers (numpy arrays) of the types and sizes its docstring
 * gives, checks them, and raises ValueError on a mismatch. No numpy C API: the buffer protocol
 * only. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

/* The kernel [1 2 1]^T [1 2 1] / 16 in the order of a pixel's neighbours row by row: (-1, -1),
 * (-1, 0), (-1, +1), (0, -1), ..., (+1, +1). */
static const uint16_t WEIGHTS[9] = {1, 2, 1, 2, 4, 2, 1, 2, 1};

PyDoc_STRVAR(blur_at_doc,
"blur_at(drawn, neighbours, pixels, frame) -> None\n\n"
"OpenCV's 3 x 3 Gaussian blur of a BGR uint8 image at chosen pixels (GaussianBlur(image, (3, 3),\n"
"0), bit for bit: (the kernel [1 2 1]^T [1 2 1] times the 9 pixels + 8) >> 4, per channel).\n"
"drawn is uint8 (M, 3): the drawn pixels; neighbours is int32 (N, 9): for each chosen pixel the\n"
"rows of drawn that hold its 9 neighbours, row by row from its upper left; pixels is int64\n"
"(N): where each goes in frame, a flat pixel index; frame is uint8 (P, 3), written there\n"
"(partly, if an index is out of range: ValueError).");

static PyObject *blur_at(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer drawn, neighbours, pixels, frame;
    if (!PyArg_ParseTuple(args, "y*y*y*w*", &drawn, &neighbours, &pixels, &frame))
        return NULL;
    PyObject *result = NULL;
    Py_ssize_t count = pixels.len / 8, drawn_count = drawn.len / 3, frame_count = frame.len / 3;
    if (pixels.len % 8 != 0 || drawn.len % 3 != 0 || frame.len % 3 != 0) {
        PyErr_SetString(PyExc_ValueError, "blur_at: int64 pixels, 3-byte drawn and frame pixels");
        goto done;
    }
    if (neighbours.len != count * 9 * 4) {
        PyErr_Format(PyExc_ValueError, "blur_at: neighbours %zd bytes, expected %zd", neighbours.len, count * 36);
        goto done;
    }
    const uint8_t *source = drawn.buf;
    const int32_t *around = neighbours.buf;
    const int64_t *where = pixels.buf;
    uint8_t *image = frame.buf;
    /* Each index checked where it is used (an error leaves the frame part written: the caller
     * gets the ValueError, not the frame). */
    for (Py_ssize_t i = 0; i < count; i++) {
        if (where[i] < 0 || where[i] >= frame_count) {
            PyErr_SetString(PyExc_ValueError, "blur_at: a pixel index is outside the frame");
            goto done;
        }
        unsigned b = 8, g = 8, r = 8;
        for (int k = 0; k < 9; k++) {
            int32_t at = around[9 * i + k];
            if (at < 0 || at >= drawn_count) {
                PyErr_SetString(PyExc_ValueError, "blur_at: a neighbour index is outside the drawn pixels");
                goto done;
            }
            const uint8_t *bgr = source + 3 * (Py_ssize_t)at;
            b += WEIGHTS[k] * bgr[0];
            g += WEIGHTS[k] * bgr[1];
            r += WEIGHTS[k] * bgr[2];
        }
        uint8_t *out = image + 3 * where[i];
        out[0] = (uint8_t)(b >> 4);
        out[1] = (uint8_t)(g >> 4);
        out[2] = (uint8_t)(r >> 4);
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&drawn);
    PyBuffer_Release(&neighbours);
    PyBuffer_Release(&pixels);
    PyBuffer_Release(&frame);
    return result;
}

static PyMethodDef methods[] = {
    {"blur_at", blur_at, METH_VARARGS, blur_at_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "drivers.sim._camera_kernels",
    "The simulated camera's per-frame loop in C (see drivers/sim/_camera_kernels.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__camera_kernels(void) { return PyModule_Create(&module); }
