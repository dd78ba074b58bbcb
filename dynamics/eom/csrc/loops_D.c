/* The batch loops over kernel kv_D, pasted after it in its last segment file. */
void vxp_r_D(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W) kv_D(LANES(hi, i), in[0] + i * VXP_N, out[0] + i * NN);
}
