/* kernels.c after its prelude (c_main.c_prelude: VXP_N, VXP_W, NN, VXP_MODULE) and functions.h
   (c_main.c_functions_header: VXP_FUNCTIONS): batch entry points, CPython wrappers. */
/* Exported batch entry points (also used through ctypes when no Python headers exist).
   States are processed VXP_W at a time by the lane kernels; a batch of at least
   2 * VXP_MIN_PER_THREAD states is split over up to vxp_threads POSIX threads (created per call
   and joined before returning: nothing outlives the call, so it is safe with fork()). */
#include <pthread.h>
#define EXPORT __attribute__((visibility("default")))
#define LANES(N, i) ((N) - (i) < VXP_W ? (int)((N) - (i)) : VXP_W)
#define VXP_MIN_PER_THREAD 2048
#define VXP_MAX_THREADS 256
static int vxp_threads = 1;
EXPORT int vxp_n(void) { return VXP_N; }
EXPORT void vxp_set_threads(int t) { vxp_threads = t < 1 ? 1 : (t > VXP_MAX_THREADS ? VXP_MAX_THREADS : t); }
EXPORT int vxp_get_threads(void) { return vxp_threads; }

typedef void (*range_fn)(const double *const *in, double *const *out, long lo, long hi);
typedef struct { range_fn fn; const double *const *in; double *const *out; long lo, hi; } job_t;
static void *job_run(void *p) { job_t *j = (job_t *)p; j->fn(j->in, j->out, j->lo, j->hi); return NULL; }
static void run_batch(range_fn fn, const double *const *in, double *const *out, long N) {
  long T = vxp_threads;
  if (T > N / VXP_MIN_PER_THREAD) T = N / VXP_MIN_PER_THREAD;
  if (T <= 1) { fn(in, out, 0, N); return; }
  job_t jobs[VXP_MAX_THREADS];
  pthread_t tid[VXP_MAX_THREADS];
  int started[VXP_MAX_THREADS];
  const long chunk = ((N + T - 1) / T + VXP_W - 1) / VXP_W * VXP_W; /* lane-aligned chunks */
  for (long t = 0; t < T; ++t) {
    const long lo = t * chunk < N ? t * chunk : N, hi = (t + 1) * chunk < N ? (t + 1) * chunk : N;
    jobs[t] = (job_t){fn, in, out, lo, hi};
  }
  for (long t = 1; t < T; ++t) started[t] = pthread_create(&tid[t], NULL, job_run, &jobs[t]) == 0;
  job_run(&jobs[0]);
  for (long t = 1; t < T; ++t) {
    if (started[t]) pthread_join(tid[t], NULL);
    else job_run(&jobs[t]); /* no thread available: do that chunk here */
  }
}

/* Every function of dynamics.eom.c_main.FUNCTIONS comes from the X-macro VXP_FUNCTIONS that the
   build writes before this file (c_main.c_functions_header); nothing below names one by hand. */
#define VXP_UNPAREN(...) __VA_ARGS__

/* The batch loops over the lane kernels, vxp_r_<C name>, are defined beside their kernel in
   the segment files (so that a kernel used by one loop can be inlined into it). */
#define VXP_DECLARE_LOOP(py, c, params, ins, outs, names, mats, doc) \
  void vxp_r_##c(const double *const *in, double *const *out, long lo, long hi);
VXP_FUNCTIONS(VXP_DECLARE_LOOP)

/* vxp_<C name>(inputs..., outputs..., N): N states through the thread split. */
#define VXP_ENTRY(py, c, params, ins, outs, names, mats, doc) \
  EXPORT void vxp_##c(VXP_UNPAREN params, long N) { \
    const double *in[] = {VXP_UNPAREN ins}; double *out[] = {VXP_UNPAREN outs}; run_batch(vxp_r_##c, in, out, N); \
  }
VXP_FUNCTIONS(VXP_ENTRY)

#ifdef VXP_PYEXT
/* CPython wrappers: one call from Python per evaluation, no ctypes marshalling. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* Convert obj to a C-contiguous float64 array of shape (n,) or (N, n); *batch gets N or -1. */
static PyArrayObject *as_states(PyObject *obj, const char *what, npy_intp *batch) {
  PyArrayObject *a = (PyArrayObject *)PyArray_FROMANY(obj, NPY_DOUBLE, 0, 0, NPY_ARRAY_IN_ARRAY);
  if (!a) {
    PyErr_Clear();
    PyErr_Format(PyExc_TypeError, "%s must be an array of numbers of shape (%d,) or (N, %d)",
                 what, VXP_N, VXP_N);
    return NULL;
  }
  int nd = PyArray_NDIM(a);
  npy_intp *sh = PyArray_DIMS(a);
  if (nd == 1 && sh[0] == VXP_N) { *batch = -1; return a; }
  if (nd == 2 && sh[1] == VXP_N) { *batch = sh[0]; return a; }
  PyObject *shape = PyObject_GetAttrString((PyObject *)a, "shape");
  PyObject *text = shape ? PyObject_Repr(shape) : NULL;
  if (text)
    PyErr_Format(PyExc_ValueError, "%s must have shape (%d,) or (N, %d), got %U", what, VXP_N,
                 VXP_N, text);
  Py_XDECREF(text);
  Py_XDECREF(shape);
  Py_DECREF(a);
  return NULL;
}

static PyObject *new_out(npy_intp batch, int mat) {
  npy_intp dims[3];
  int nd = 0;
  if (batch >= 0) dims[nd++] = batch;
  dims[nd++] = VXP_N;
  if (mat) dims[nd++] = VXP_N;
  return PyArray_SimpleNew(nd, dims, NPY_DOUBLE);
}

/* Parse up to three state arguments that must agree on single/batch and N. */
static int get_states(PyObject *args, int count, const char **names, PyArrayObject **arr, npy_intp *batch) {
  PyObject *obj[3] = {NULL, NULL, NULL};
  if (PyTuple_GET_SIZE(args) != count) {
    PyErr_Format(PyExc_TypeError, "expected %d arguments (%s%s%s%s%s), got %zd", count, names[0],
                 count > 1 ? ", " : "", count > 1 ? names[1] : "", count > 2 ? ", " : "",
                 count > 2 ? names[2] : "", PyTuple_GET_SIZE(args));
    return -1;
  }
  for (int i = 0; i < count; ++i) obj[i] = PyTuple_GET_ITEM(args, i);
  npy_intp b0 = 0;
  for (int i = 0; i < count; ++i) {
    npy_intp b;
    arr[i] = as_states(obj[i], names[i], &b);
    if (!arr[i]) { for (int k = 0; k < i; ++k) Py_DECREF(arr[k]); return -1; }
    if (i == 0) b0 = b;
    else if (b != b0) {
      PyErr_Format(PyExc_ValueError, "%s and %s must have the same shape (one state or the same batch size N)",
                   names[0], names[i]);
      for (int k = 0; k <= i; ++k) Py_DECREF(arr[k]);
      return -1;
    }
  }
  *batch = b0;
  return 0;
}

#define DATA(a) ((const double *)PyArray_DATA(a))
#define ODATA(o) ((double *)PyArray_DATA((PyArrayObject *)(o)))
#define COUNT(b) ((b) < 0 ? 1 : (long)(b))
/* Release the GIL only for real batches: for one state the release costs more than the work. */
#define NOGIL_BEGIN(b) { PyThreadState *_save = NULL; if ((b) >= 64) _save = PyEval_SaveThread();
#define NOGIL_END if (_save) PyEval_RestoreThread(_save); }

/* One wrapper for every function: parse nin states, allocate nout outputs (mats[k]: n×n, else n),
   run the batch loop fn, return the output (nout == 1) or a tuple of them. */
static PyObject *call_function(PyObject *args, int nin, const char **names, int nout, const int *mats,
                               range_fn fn) {
  PyArrayObject *a[3]; npy_intp b;
  if (get_states(args, nin, names, a, &b)) return NULL;
  PyObject *o[3] = {NULL, NULL, NULL}, *res = NULL;
  int ok = 1;
  for (int k = 0; k < nout; ++k) ok = (o[k] = new_out(b, mats[k])) != NULL && ok;
  if (ok) {
    const double *in[3]; double *out[3];
    for (int k = 0; k < nin; ++k) in[k] = DATA(a[k]);
    for (int k = 0; k < nout; ++k) out[k] = ODATA(o[k]);
    NOGIL_BEGIN(b) run_batch(fn, in, out, COUNT(b)); NOGIL_END
    if (nout == 1) { res = o[0]; o[0] = NULL; }
    else res = nout == 2 ? PyTuple_Pack(2, o[0], o[1]) : PyTuple_Pack(3, o[0], o[1], o[2]);
  }
  for (int k = 0; k < nout; ++k) Py_XDECREF(o[k]);
  for (int k = 0; k < nin; ++k) Py_DECREF(a[k]);
  return res;
}

/* py_<C name>: the wrapper of one function (its argument names and output shapes, 1: n×n, 0: n). */
#define VXP_PY(py, c, params, ins, outs, names, mats, doc) \
  static PyObject *py_##c(PyObject *self, PyObject *args) { \
    static const char *argn[] = {VXP_UNPAREN names}; \
    static const int shape[] = {VXP_UNPAREN mats}; \
    return call_function(args, (int)(sizeof argn / sizeof *argn), argn, (int)(sizeof shape / sizeof *shape), shape, \
                         vxp_r_##c); \
  }
VXP_FUNCTIONS(VXP_PY)

static PyObject *py_set_threads(PyObject *self, PyObject *arg) {
  long t = PyLong_AsLong(arg);
  if (t == -1 && PyErr_Occurred()) return NULL;
  if (t < 1) { PyErr_Format(PyExc_ValueError, "threads must be >= 1, got %ld", t); return NULL; }
  vxp_set_threads(t > VXP_MAX_THREADS ? VXP_MAX_THREADS : (int)t);
  Py_RETURN_NONE;
}
static PyObject *py_get_threads(PyObject *self, PyObject *unused) { return PyLong_FromLong(vxp_get_threads()); }

#define VXP_METHOD(py, c, params, ins, outs, names, mats, doc) {#py, py_##c, METH_VARARGS, doc},
static PyMethodDef methods[] = {
  {"set_threads", py_set_threads, METH_O, "set_threads(n): threads for batches of >= 4096 states"},
  {"get_threads", py_get_threads, METH_NOARGS, "get_threads() -> threads used for large batches"},
  VXP_FUNCTIONS(VXP_METHOD)
  {NULL, NULL, 0, NULL}};

static struct PyModuleDef moddef = {PyModuleDef_HEAD_INIT, VXP_MODULE, NULL, -1, methods};

#define VXP_CAT2(a, b) a##b
#define VXP_CAT(a, b) VXP_CAT2(a, b)
PyMODINIT_FUNC VXP_CAT(PyInit_, VXP_MODNAME)(void) {
  import_array();
  return PyModule_Create(&moddef);
}
#endif
