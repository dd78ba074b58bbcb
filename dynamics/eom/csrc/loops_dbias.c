/* The batch loops over kernel kv_dbias, pasted after it in its last segment file. */
/* Solve D x = b for symmetric positive definite D (n×n, row-major) by Cholesky; D is
   overwritten. Returns 0, or -1 if D is not positive definite (x is then NaN). */
static int chol_solve(double *D, const double *b, double *x) {
  for (int j = 0; j < VXP_N; ++j) {
    double d = D[j * VXP_N + j];
    for (int k = 0; k < j; ++k) d -= D[j * VXP_N + k] * D[j * VXP_N + k];
    if (!(d > 0.0)) { for (int i = 0; i < VXP_N; ++i) x[i] = NAN; return -1; }
    d = sqrt(d);
    D[j * VXP_N + j] = d;
    for (int i = j + 1; i < VXP_N; ++i) {
      double s = D[i * VXP_N + j];
      for (int k = 0; k < j; ++k) s -= D[i * VXP_N + k] * D[j * VXP_N + k];
      D[i * VXP_N + j] = s / d;
    }
  }
  double y[VXP_N];
  for (int i = 0; i < VXP_N; ++i) {
    double s = b[i];
    for (int k = 0; k < i; ++k) s -= D[i * VXP_N + k] * y[k];
    y[i] = s / D[i * VXP_N + i];
  }
  for (int i = VXP_N - 1; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < VXP_N; ++k) s -= D[k * VXP_N + i] * x[k];
    x[i] = s / D[i * VXP_N + i];
  }
  return 0;
}

void vxp_r_bias(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN];
  for (long i = lo; i < hi; i += VXP_W)
    kv_dbias(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, D, out[0] + i * VXP_N);
}
void vxp_r_dbias(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W)
    kv_dbias(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, out[0] + i * NN, out[1] + i * VXP_N);
}
void vxp_r_inverse(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN];
  for (long i = lo; i < hi; i += VXP_W) {
    const int lanes = LANES(hi, i);
    double *tau = out[0] + i * VXP_N;
    kv_dbias(lanes, in[0] + i * VXP_N, in[1] + i * VXP_N, D, tau);
    for (int l = 0; l < lanes; ++l) {
      const double *a = in[2] + (i + l) * VXP_N;
      for (int r = 0; r < VXP_N; ++r)
        for (int c = 0; c < VXP_N; ++c) tau[l * VXP_N + r] += D[l * NN + r * VXP_N + c] * a[c];
    }
  }
}
void vxp_r_forward(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN], h[VXP_W * VXP_N];
  for (long i = lo; i < hi; i += VXP_W) {
    const int lanes = LANES(hi, i);
    kv_dbias(lanes, in[0] + i * VXP_N, in[1] + i * VXP_N, D, h);
    for (int l = 0; l < lanes; ++l) {
      const double *tau = in[2] + (i + l) * VXP_N;
      for (int r = 0; r < VXP_N; ++r) h[l * VXP_N + r] = tau[r] - h[l * VXP_N + r];
      chol_solve(D + l * NN, h + l * VXP_N, out[0] + (i + l) * VXP_N);
    }
  }
}
