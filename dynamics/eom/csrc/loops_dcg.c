/* The batch loops over kernel kv_dcg, pasted after it in its last segment file. */
void vxp_r_dcg(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W)
    kv_dcg(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, out[0] + i * NN, out[1] + i * NN,
           out[2] + i * VXP_N);
}
void vxp_r_C(const double *const *in, double *const *out, long lo, long hi) {
  double D[VXP_W * NN], G[VXP_W * VXP_N];
  for (long i = lo; i < hi; i += VXP_W)
    kv_dcg(LANES(hi, i), in[0] + i * VXP_N, in[1] + i * VXP_N, D, out[0] + i * NN, G);
}
