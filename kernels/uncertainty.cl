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
 * Defines: WH, WW (window size, WW a multiple of 8).
 */

#define NC (WW / 8)      /* float8 chunks per window row */
#define PW (WW + 16)     /* a padded row of contributions: 8 zeros, WW values, 8 zeros */
#if PAIRS_POCL
#define LOADU8P(p) ((float8)(*(const f8u *)(p)))
#define STOREU8P(p, x) (*(f8u *)(p) = (f8u)(x))
#else
#define LOADU8P(p) vload8(0, (p))
#define STOREU8P(p, x) vstore8((x), 0, (p))
#endif

inline float hsum8(const float8 v)
{
    const float4 a = v.lo + v.hi;
    const float2 b = a.lo + a.hi;
    return b.x + b.y;
}

/* One work-item per window; the rows are float8 vectors (WW a multiple of 8).  Pass 1:
 * the means; pass 2: the sums and the contributions dC, kept in padded private rows;
 * pass 3: centred, their lag-0 and lag-1 products (the lags (0, 1), (1, -1), (1, 0),
 * (1, 1), each pair once, counted twice). */
__kernel void correlation_statistics(__global const float *img_a, __global const float *img_b,
                                     const int img_w, const int img_h,
                                     __global const int *oy, __global const int *ox,
                                     __global const float *weight, const int ntot,
                                     __global float *out)
{
    const int k = get_global_id(0);
    if (k >= ntot) return;
    const int y0 = oy[k], x0 = ox[k];
    __global const float *pa = img_a + y0 * img_w + x0;
    __global const float *pb = img_b + y0 * img_w + x0;
    float8 va = (float8)(0.0f), vb = (float8)(0.0f);
    for (int i = 0; i < WH; i++)
        for (int c = 0; c < NC; c++) {
            va += LOAD8(pa + i * img_w + 8 * c);
            vb += LOAD8(pb + i * img_w + 8 * c);
        }
    const float ma = hsum8(va) * (1.0f / (WH * WW)), mb = hsum8(vb) * (1.0f / (WH * WW));
    /* the column one past the window exists unless the window ends at the image edge */
    const int edge = x0 + WW >= img_w;

    float dxs[WH * PW], dys[WH * PW];
    float8 saa = (float8)(0.0f), sbb = (float8)(0.0f), c0 = (float8)(0.0f);
    float8 cpx = (float8)(0.0f), cmx = (float8)(0.0f), cpy = (float8)(0.0f),
           cmy = (float8)(0.0f);
    for (int i = 0; i < WH; i++) {
        const int yn = min(y0 + i + 1, img_h - 1) - y0; /* the next row, in the image */
        for (int c = 0; c < NC; c++) {
            const int o = i * img_w + 8 * c;
            const float8 w = LOAD8(weight + i * WW + 8 * c);
            const float8 a = LOAD8(pa + o) - ma, b = LOAD8(pb + o) - mb;
            float8 ax, bx;
            if (c == NC - 1 && edge) { /* clamped: the last pixel again */
                ax = (float8)(a.s1234, a.s567, a.s7);
                bx = (float8)(b.s1234, b.s567, b.s7);
            } else {
                ax = LOAD8(pa + o + 1) - ma;
                bx = LOAD8(pb + o + 1) - mb;
            }
            const float8 ay = LOAD8(pa + yn * img_w + 8 * c) - ma;
            const float8 by = LOAD8(pb + yn * img_w + 8 * c) - mb;
            const float8 wa = w * a;
            saa += wa * a;
            sbb += w * b * b;
            c0 += wa * b;
            const float8 px = wa * bx, mx = w * ax * b;
            const float8 py = wa * by, my = w * ay * b;
            cpx += px;
            cmx += mx;
            cpy += py;
            cmy += my;
            STOREU8P(dxs + i * PW + 8 + 8 * c, px - mx);
            STOREU8P(dys + i * PW + 8 + 8 * c, py - my);
        }
        STOREU8P(dxs + i * PW, (float8)(0.0f));
        STOREU8P(dxs + i * PW + 8 + WW, (float8)(0.0f));
        STOREU8P(dys + i * PW, (float8)(0.0f));
        STOREU8P(dys + i * PW + 8 + WW, (float8)(0.0f));
    }
    const float scpx = hsum8(cpx), scmx = hsum8(cmx), scpy = hsum8(cpy), scmy = hsum8(cmy);
    const float mdx = (scpx - scmx) * (1.0f / (WH * WW)), mdy = (scpy - scmy) * (1.0f / (WH * WW));
    for (int i = 0; i < WH; i++)
        for (int c = 0; c < NC; c++) {
            float *px = dxs + i * PW + 8 + 8 * c, *py = dys + i * PW + 8 + 8 * c;
            STOREU8P(px, LOADU8P(px) - mdx);
            STOREU8P(py, LOADU8P(py) - mdy);
        }
    float8 x0s = (float8)(0.0f), x1s = (float8)(0.0f), y0s = (float8)(0.0f),
           y1s = (float8)(0.0f);
    for (int i = 0; i < WH; i++) {
        const int last = i + 1 == WH;
        for (int c = 0; c < NC; c++) {
            const float *rx = dxs + i * PW + 8 + 8 * c, *ry = dys + i * PW + 8 + 8 * c;
            const float8 dx = LOADU8P(rx), dy = LOADU8P(ry);
            x0s += dx * dx;
            y0s += dy * dy;
            float8 nx = LOADU8P(rx + 1), ny = LOADU8P(ry + 1); /* (0, 1) */
            if (!last) {
                nx += LOADU8P(rx + PW - 1) + LOADU8P(rx + PW) + LOADU8P(rx + PW + 1);
                ny += LOADU8P(ry + PW - 1) + LOADU8P(ry + PW) + LOADU8P(ry + PW + 1);
            }
            x1s += dx * nx;
            y1s += dy * ny;
        }
    }
    const float energy = hsum8(saa) * hsum8(sbb);
    const float s = energy > 0.0f ? 1.0f / SQRTF(energy) : 0.0f;
    const float sx0 = hsum8(x0s), sx1 = hsum8(x1s), sy0 = hsum8(y0s), sy1 = hsum8(y1s);
    out[k] = hsum8(c0) * s;
    out[ntot + k] = scmx * s;
    out[2 * ntot + k] = scpx * s;
    out[3 * ntot + k] = SQRTF(sx0) * s;
    out[4 * ntot + k] = SQRTF(FMAXF(sx0 + 2.0f * sx1, 0.0f)) * s;
    out[5 * ntot + k] = scmy * s;
    out[6 * ntot + k] = scpy * s;
    out[7 * ntot + k] = SQRTF(sy0) * s;
    out[8 * ntot + k] = SQRTF(FMAXF(sy0 + 2.0f * sy1, 0.0f)) * s;
}
