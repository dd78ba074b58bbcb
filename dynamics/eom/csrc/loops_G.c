/* The batch loops over kernel kv_G, pasted after it in its last segment file. */
void vxp_r_G(const double *const *in, double *const *out, long lo, long hi) {
  for (long i = lo; i < hi; i += VXP_W) kv_G(LANES(hi, i), in[0] + i * VXP_N, out[0] + i * VXP_N);
}
