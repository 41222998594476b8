/* uncertainty.cl: the correlation statistics of each window (Wieneke 2015, Meas. Sci.
 * Technol. 26 074002) on the frames the last pass correlated (already deformed by the
 * predictor, so the correlation peak sits at shift 0).  Mirrors
 * pairs_cl.uncertainty.correlation_statistics_numpy.
 *
 * With a, b the window's pixels less their window means, w the effective weighting
 * window, e a one-pixel step along x or y, and N = sqrt(sum w a^2 sum w b^2):
 *
 *   C0 = sum_i w_i a_i b_i / N,   C+ = sum_i w_i a_i b_{i+e} / N,
 *   C- = sum_i w_i a_{i+e} b_i / N,   dC_i = w_i (a_i b_{i+e} - a_{i+e} b_i) / N,
 *   d_i = dC_i - mean dC,   S0 = sqrt(sum_i d_i^2),
 *   S1 = sqrt(sum_i d_i sum_(j in the 3x3 around i, inside the window) d_j)
 *
 * (pixels i + e one past the window's last row/column are read, clamped to the image).
 * Out: STAT_FIELDS rows of ntot floats (field f of window k at out[f * ntot + k]):
 * C0, C-x, C+x, S0x, S1x, C-y, C+y, S0y, S1y.
 * Defines: WH, WW (window size).  One work-item per window (the loops are short next to
 * the correlation's FFTs: a few per cent of one pass).
 */

__kernel void correlation_statistics(__global const float *img_a, __global const float *img_b,
                                     const int img_w, const int img_h,
                                     __global const int *oy, __global const int *ox,
                                     __global const float *weight, const int ntot,
                                     __global float *out)
{
    const int k = get_global_id(0);
    if (k >= ntot) return;
    const int y0 = oy[k], x0 = ox[k];
    float sa = 0.0f, sb = 0.0f;
    for (int i = 0; i < WH; i++) {
        __global const float *ra = img_a + (y0 + i) * img_w + x0;
        __global const float *rb = img_b + (y0 + i) * img_w + x0;
        for (int j = 0; j < WW; j++) {
            sa += ra[j];
            sb += rb[j];
        }
    }
    const float ma = sa * (1.0f / (WH * WW)), mb = sb * (1.0f / (WH * WW));
    const int xe = min(x0 + WW, img_w - 1) - x0; /* the column one past the window */
    float dxs[WH * WW], dys[WH * WW]; /* the contributions dC_i along x and y */
    float saa = 0.0f, sbb = 0.0f, c0 = 0.0f, cpx = 0.0f, cmx = 0.0f, cpy = 0.0f, cmy = 0.0f;
    for (int i = 0; i < WH; i++) {
        const int yn = min(y0 + i + 1, img_h - 1);
        __global const float *ra = img_a + (y0 + i) * img_w + x0;
        __global const float *rb = img_b + (y0 + i) * img_w + x0;
        __global const float *na = img_a + yn * img_w + x0; /* the next row */
        __global const float *nb = img_b + yn * img_w + x0;
        __global const float *wr = weight + i * WW;
        for (int j = 0; j < WW; j++) {
            const int jn = j + 1 < WW ? j + 1 : xe;
            const float w = wr[j];
            const float a = ra[j] - ma, b = rb[j] - mb;
            const float ax = ra[jn] - ma, bx = rb[jn] - mb;
            const float ay = na[j] - ma, by = nb[j] - mb;
            const float wa = w * a;
            saa += wa * a;
            sbb += w * b * b;
            c0 += wa * b;
            const float px = wa * bx, mx = w * ax * b;
            const float py = wa * by, my = w * ay * b;
            cpx += px;
            cmx += mx;
            cpy += py;
            cmy += my;
            dxs[i * WW + j] = px - mx;
            dys[i * WW + j] = py - my;
        }
    }
    /* S0^2 = sum d_i^2 and S1^2 = sum_i d_i sum_(3x3 around i) d_j, d = dC - mean dC:
     * the lags (0, 1), (1, -1), (1, 0), (1, 1) counted twice */
    const float mdx = (cpx - cmx) * (1.0f / (WH * WW)), mdy = (cpy - cmy) * (1.0f / (WH * WW));
    float x0s = 0.0f, x1s = 0.0f, y0s = 0.0f, y1s = 0.0f;
    for (int i = 0; i < WH; i++) {
        for (int j = 0; j < WW; j++) {
            const int p = i * WW + j;
            const float dx = dxs[p] - mdx, dy = dys[p] - mdy;
            x0s += dx * dx;
            y0s += dy * dy;
            float nx = 0.0f, ny = 0.0f;
            if (j + 1 < WW) { nx += dxs[p + 1] - mdx; ny += dys[p + 1] - mdy; }
            if (i + 1 < WH) {
                nx += dxs[p + WW] - mdx;
                ny += dys[p + WW] - mdy;
                if (j > 0) { nx += dxs[p + WW - 1] - mdx; ny += dys[p + WW - 1] - mdy; }
                if (j + 1 < WW) { nx += dxs[p + WW + 1] - mdx; ny += dys[p + WW + 1] - mdy; }
            }
            x1s += dx * nx;
            y1s += dy * ny;
        }
    }
    const float energy = saa * sbb;
    const float s = energy > 0.0f ? 1.0f / SQRTF(energy) : 0.0f;
    out[k] = c0 * s;
    out[ntot + k] = cmx * s;
    out[2 * ntot + k] = cpx * s;
    out[3 * ntot + k] = SQRTF(x0s) * s;
    out[4 * ntot + k] = SQRTF(FMAXF(x0s + 2.0f * x1s, 0.0f)) * s;
    out[5 * ntot + k] = cmy * s;
    out[6 * ntot + k] = cpy * s;
    out[7 * ntot + k] = SQRTF(y0s) * s;
    out[8 * ntot + k] = SQRTF(FMAXF(y0s + 2.0f * y1s, 0.0f)) * s;
}
