/* dense_rows.cl: the separable dense predictor in two halves (pairs_cl.predictor).
 *
 * grid_rows: every grid row interpolated along x to every pixel column,
 *   tu[r, x] = sum_t wx[x*NTAP + t] * cu[r, ix[x*NTAP + t]]  (tu, tv: (ny, W)),
 * with the per-pixel-column taps ix (mirrored grid columns) and weights wx;
 * dense_rows: each pixel (x, y) combines NTAP of those rows with the per-pixel-row taps
 *   iy[y*NTAP + t] (mirrored grid rows) and weights wy[y*NTAP + t].
 * (deform8 in interpolate.cl does the second half itself, without storing the field.)
 * NTAP is a define, so the kernels have no inner loop left and PoCL vectorises them across
 * work-items (x).  One work-item per output value.
 */

__kernel void grid_rows(__global const float *cu, __global const float *cv, const int nx,
                        const int w, __global const int *ix, __global const float *wx,
                        __global float *tu, __global float *tv)
{
    const int x = get_global_id(0), r = get_global_id(1);
    if (x >= w) return;
    float su = 0.0f, sv = 0.0f;
#pragma unroll
    for (int t = 0; t < NTAP; t++) {
        const int i = r * nx + ix[x * NTAP + t];
        const float wt = wx[x * NTAP + t];
        su += wt * cu[i];
        sv += wt * cv[i];
    }
    tu[r * w + x] = su;
    tv[r * w + x] = sv;
}

__kernel void dense_rows(__global const float *tu, __global const float *tv,
                         const int w, __global const int *iy, __global const float *wy,
                         __global float *u, __global float *v)
{
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= w) return;
    float su = 0.0f, sv = 0.0f;
#pragma unroll
    for (int t = 0; t < NTAP; t++) {
        const int r = iy[y * NTAP + t];
        const float wt = wy[y * NTAP + t];
        su += wt * tu[r * w + x];
        sv += wt * tv[r * w + x];
    }
    u[y * w + x] = su;
    v[y * w + x] = sv;
}
