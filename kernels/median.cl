/* median.cl: the neighbourhood statistics of the median tests (pairs_cl.validation).
 *
 * For every vector of an (ny, nx) grid and each component (u, v): the median of its valid
 * neighbours in the (2R+1)^2 - 1 neighbourhood (centre excluded, cells outside the grid
 * left out) and the median of their absolute residuals |neighbour - median|; the median of
 * an even count is the mean of the two middle values, as numpy's.  Neither exists (NaN
 * out) where no neighbour is valid.  The host passes finite values only where valid != 0.
 *
 * Missing neighbours become the sentinel BIG (the largest finite value: the program is
 * built with -cl-fast-relaxed-math, so no infinities or NaN are tested inside), sort last
 * and are never selected, since the median is taken at the valid count.  The sort is the
 * odd-even transposition network, branchless min/max, unrolled for the 3x3 case.
 *
 * REAL is double where the device has cl_khr_fp64 (PAIRS_FP64 = 1: the same values as
 * the float64 numpy reference), float otherwise.
 * Host defines: R (radius), PAIRS_FP64.  Out: (4, ny, nx) = median u, residual u,
 * median v, residual v.  One work-item per vector.
 */

#if PAIRS_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
#define BIG DBL_MAX
#else
typedef float REAL;
#define BIG FLT_MAX
#endif

#define K ((2 * R + 1) * (2 * R + 1) - 1)

/* s[0 .. K-1] sorted ascending in place */
inline __attribute__((always_inline)) void sort_k(REAL *s)
{
#if K <= 8
#pragma unroll
#endif
    for (int r = 0; r < K; ++r) {
#if K <= 8
#pragma unroll
#endif
        for (int i = r & 1; i + 1 < K; i += 2) {
            const REAL a = s[i], b = s[i + 1];
            s[i] = a < b ? a : b;
            s[i + 1] = a < b ? b : a;
        }
    }
}

/* the median of the first n (>= 1) values of the sorted s */
inline __attribute__((always_inline)) REAL median_k(const REAL *s, const int n)
{
    const int lo = (n - 1) / 2, hi = n / 2;
    REAL a = s[0], b = s[0];
#pragma unroll
    for (int k = 1; k < K; ++k) {
        a = k == lo ? s[k] : a;
        b = k == hi ? s[k] : b;
    }
    return (REAL)0.5 * (a + b);
}

/* median and median absolute residual of the n valid values in s (sorted in place) */
inline __attribute__((always_inline)) void stats_k(REAL *s, const int n, REAL *med, REAL *res)
{
    sort_k(s);
    if (n == 0) {
        *med = (REAL)NAN;
        *res = (REAL)NAN;
        return;
    }
    const REAL m = median_k(s, n);
#pragma unroll
    for (int k = 0; k < K; ++k) {
        const REAL d = s[k] - m;
        s[k] = k < n ? (d < (REAL)0 ? -d : d) : BIG;
    }
    sort_k(s);
    *med = m;
    *res = median_k(s, n);
}

__kernel void median_stats(__global const REAL *u, __global const REAL *v,
                           __global const uchar *valid, const int nx, const int ny,
                           __global REAL *out)
{
    const int i = get_global_id(0);
    const int n = nx * ny;
    if (i >= n) return;
    const int y = i / nx, x = i - y * nx;
    REAL su[K], sv[K];
    int cnt = 0, k = 0;
#pragma unroll
    for (int dy = -R; dy <= R; ++dy) {
#pragma unroll
        for (int dx = -R; dx <= R; ++dx) {
            if (dy == 0 && dx == 0) continue;
            const int yy = y + dy, xx = x + dx;
            const bool inside = yy >= 0 && yy < ny && xx >= 0 && xx < nx;
            const int j = inside ? yy * nx + xx : i;
            const bool ok = inside && valid[j] != 0;
            su[k] = ok ? u[j] : BIG;
            sv[k] = ok ? v[j] : BIG;
            cnt += ok ? 1 : 0;
            ++k;
        }
    }
    REAL mu, ru, mv, rv;
    stats_k(su, cnt, &mu, &ru);
    stats_k(sv, cnt, &mv, &rv);
    out[i] = mu;
    out[n + i] = ru;
    out[2 * n + i] = mv;
    out[3 * n + i] = rv;
}
