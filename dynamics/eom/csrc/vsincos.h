/* Vector sin/cos for the kernels' prologue (GCC/Clang vector extensions, any VXP_W); pasted into each kernel's first segment. */
typedef long long vl __attribute__((vector_size(VXP_W * sizeof(long long))));
/* sin and cos of every lane of x. |x| <= 1e5: reduction by k·π/2 with π/2 split into three
   parts (the first two with 33 significant bits, so k·part is exact for |k| < 2^20), then
   minimax polynomials on [-π/4, π/4]; error about 1 ulp. Other lanes (huge, inf, NaN) use libm. */
static inline void vsincos(vd x, vd *s_out, vd *c_out) {
  const vd zero = {0.0};
  const vd magic = zero + 6755399441055744.0; /* 1.5·2^52: adding it rounds to an integer */
  vd t = x * 0.63661977236758134308 + magic;     /* 2/π */
  vl k = (vl)t;                                   /* low mantissa bits hold k (two's complement) */
  t = t - magic;                                  /* k as a double */
  vd r = x - t * 1.57079632673412561417e+00;
  r = r - t * 6.07710050630396597660e-11;
  r = r - t * 2.02226624879595063154e-21;
  const vd z = r * r;
  const vd ps = -1.66666666666666324348e-01 + z * (8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04
              + z * (2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10))));
  const vd pc = 4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * (2.48015872894767294178e-05
              + z * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09 + z * -1.13596475577881948265e-11))));
  const vd sr = r + r * z * ps;
  const vd cr = 1.0 - 0.5 * z + z * z * pc;
  const vl swap = (k & 1) != 0;                   /* odd quadrant: sin <-> cos */
  const vl signbit = (k & 0) + (-0x7fffffffffffffffLL - 1); /* 0x8000000000000000 in every lane */
  vl sv = ((vl)cr & swap) | ((vl)sr & ~swap);
  vl cv = ((vl)sr & swap) | ((vl)cr & ~swap);
  sv ^= ((k & 2) != 0) & signbit;                 /* quadrants 2, 3: sin < 0 */
  cv ^= (((k + 1) & 2) != 0) & signbit;           /* quadrants 1, 2: cos < 0 */
  vd s = (vd)sv, c = (vd)cv;
  for (int l = 0; l < VXP_W; ++l)
    if (!(__builtin_fabs(x[l]) <= 1e5)) { double a, b; sincos(x[l], &a, &b); s[l] = a; c[l] = b; }
  *s_out = s; *c_out = c;
}
