/* interpolate.cl: the interpolation kinds of pairs-cl and the two per-pixel kernels that
 * sample them: deform (both frames resampled along half the dense predictor) and
 * dense_predictor (the vector field of a grid interpolated to every pixel).  One
 * definition of each kind serves both, as pairs_cl.interpolation documents them:
 *
 *   KIND_BILINEAR  2 taps, (1 - t, t)
 *   KIND_BICUBIC   Keys cubic convolution a = -0.5, taps floor-1 .. floor+2
 *   KIND_SIMPLEX   linear on the two triangles of each pixel square, split along the
 *                  diagonal (i, j) - (i+1, j+1) (not separable)
 *   KIND_FFT       FFT shift of the 8 x 8 block floor-3 .. floor+4: periodic Dirichlet
 *                  weights sin(pi s) / (8 tan(pi s / 8)), s = t - k (separable)
 *   KIND_SINC      Lanczos-4 windowed sinc, sinc(s) sinc(s / 4), taps floor-3 .. floor+4,
 *                  weights normalised to sum 1
 *   KIND_BSPLINE   B-spline of degree ORDER (2..7), ORDER + 1 taps from floor(p + SHIFT)
 *                  - ORDER/2 with SHIFT = 1/2 for even degrees, on the coefficients of
 *                  prefilter.cl
 *   KIND_CONSTANT  (dense_predictor only) one vector everywhere
 *
 * Separable kinds: a sample at p (per axis) is sum_j w_j(t) c[floor(p + SHIFT) + TAP0 + j],
 * t = p + SHIFT - floor(p + SHIFT), SHIFT = 1/2 for even B-spline degrees, else 0.
 * Taps off the coefficient array are mirrored
 * (scipy.ndimage mode 'mirror').  Each row of taps is one contiguous vector load of VW
 * floats (VW >= NTAP, extra lanes weighted 0) where the taps lie inside the array; only
 * samples whose taps leave it take the mirrored path, tap by tap.
 *
 * Host defines: H, W (image shape), KIND, ORDER (B-spline degree, 0 otherwise), LOCAL_X
 * (work-group width).  Global size (W rounded up to LOCAL_X, H); one work-item per pixel
 * (deform8 below: eight).
 */

#define KIND_CONSTANT 0
#define KIND_BILINEAR 1
#define KIND_BICUBIC 2
#define KIND_SIMPLEX 3
#define KIND_FFT 4
#define KIND_SINC 5
#define KIND_BSPLINE 6

#ifndef KIND
#define KIND KIND_BSPLINE
#endif
#ifndef ORDER
#define ORDER 3
#endif


#if KIND == KIND_CONSTANT
#define NTAP 1
#define TAP0 0
#elif KIND == KIND_BILINEAR || KIND == KIND_SIMPLEX
#define NTAP 2
#define TAP0 0
#elif KIND == KIND_BICUBIC
#define NTAP 4
#define TAP0 (-1)
#elif KIND == KIND_FFT || KIND == KIND_SINC
#define NTAP 8
#define TAP0 (-3)
#elif KIND == KIND_BSPLINE
#if ORDER < 2 || ORDER > 7
#error "B-spline ORDER must be 2 to 7"
#endif
#define NTAP (ORDER + 1)
#define TAP0 (-(ORDER / 2))
#else
#error "unknown KIND"
#endif

/* SPLIT(p, f, t): f = floor(p + SHIFT), t = p + SHIFT - f, exactly in float32 (for even
 * B-spline degrees SHIFT = 1/2 is added to the exact fraction, not to p) */
#if KIND == KIND_BSPLINE && ORDER % 2 == 0
#define SPLIT(p, f, t)                                                              \
    do {                                                                            \
        const float fl_ = FLOORF(p);                                                \
        const float th_ = ((p) - fl_) + 0.5f;                                       \
        (f) = th_ >= 1.0f ? fl_ + 1.0f : fl_;                                       \
        (t) = th_ >= 1.0f ? th_ - 1.0f : th_;                                       \
    } while (0)
#else
#define SPLIT(p, f, t)                                                              \
    do {                                                                            \
        (f) = FLOORF(p);                                                            \
        (t) = (p) - (f);                                                            \
    } while (0)
#endif

#if NTAP <= 2
#define VW 2
#elif NTAP <= 4
#define VW 4
#else
#define VW 8
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define floatv CAT(float, VW)

#if PAIRS_POCL
typedef float fvu __attribute__((ext_vector_type(VW), aligned(4)));
typedef float f2u __attribute__((ext_vector_type(2), aligned(4)));
#define LOADV(p) ((floatv)(*(const __global fvu *)(p)))
#define LOAD2(p) ((float2)(*(const __global f2u *)(p)))
#define SINPI(x) sinpi(x)
#define TANPI(x) tanpi(x)
#else
#define LOADV(p) CAT(vload, VW)(0, (p))
#define LOAD2(p) vload2(0, (p))
#define SINPI(x) sinpi(x)
#define TANPI(x) tanpi(x)
#endif

/* Mirror of index i into [0, n): one reflection where i is within one period of the
 * array (always so for grid taps), the general mirror_index otherwise. */
inline __attribute__((always_inline)) int mirror_tap(int i, int n)
{
    if (i >= 1 - n && i <= 2 * n - 2) {
        i = i < 0 ? -i : i;
        return i > n - 1 ? 2 * n - 2 - i : i;
    }
    return mirror_index(i, n);
}

/* the VW taps of a row at offset o starting at column xb, mirrored into [0, n) by M: the
 * out-of-line mirror_index in deform (a rare branch that stays a branch), the inlined
 * mirror_tap in dense_predictor */
#if VW == 2
#define MROW(c, o, xb, n, M) ((float2)((c)[(o) + M((xb), (n))],                    \
                                    (c)[(o) + M((xb) + 1, (n))]))
#define PACK(w) ((float2)((w)[0], (w)[1]))
#define HSUM(p) ((p).x + (p).y)
#elif VW == 4
#define MROW(c, o, xb, n, M) ((float4)((c)[(o) + M((xb), (n))],                    \
                                    (c)[(o) + M((xb) + 1, (n))],                \
                                    (c)[(o) + M((xb) + 2, (n))],                \
                                    (c)[(o) + M((xb) + 3, (n))]))
#define PACK(w) ((float4)((w)[0], (w)[1], (w)[2], (w)[3]))
#define HSUM(p) (((p).x + (p).y) + ((p).z + (p).w))
#else
#define MROW(c, o, xb, n, M) ((float8)((c)[(o) + M((xb), (n))],                    \
                                    (c)[(o) + M((xb) + 1, (n))],                \
                                    (c)[(o) + M((xb) + 2, (n))],                \
                                    (c)[(o) + M((xb) + 3, (n))],                \
                                    (c)[(o) + M((xb) + 4, (n))],                \
                                    (c)[(o) + M((xb) + 5, (n))],                \
                                    (c)[(o) + M((xb) + 6, (n))],                \
                                    (c)[(o) + M((xb) + 7, (n))]))
#define PACK(w) ((float8)((w)[0], (w)[1], (w)[2], (w)[3], (w)[4], (w)[5], (w)[6], (w)[7]))
#define HSUM(p) ((((p).s0 + (p).s1) + ((p).s2 + (p).s3)) + (((p).s4 + (p).s5) + ((p).s6 + (p).s7)))
#endif

/* POLY_WEIGHTS(T, t, w): the weights w[0 .. VW-1] (type T: float, or float8 for eight
 * samples at once) of the polynomial kinds - bilinear, bicubic, B-splines - at the
 * fraction t in [0, 1); lanes j >= NTAP get 0. */
#if KIND == KIND_BILINEAR
#define POLY_WEIGHTS(T, t, w)                                                       \
    do {                                                                            \
        (w)[0] = 1.0f - (t);                                                        \
        (w)[1] = (t);                                                               \
    } while (0)
#elif KIND == KIND_BICUBIC
/* Keys (1981), a = -0.5, at the distances 1 + t, t, 1 - t, 2 - t */
#define POLY_WEIGHTS(T, t, w)                                                       \
    do {                                                                            \
        const T t_ = (t);                                                           \
        (w)[0] = ((-0.5f * t_ + 1.0f) * t_ - 0.5f) * t_;                            \
        (w)[1] = (1.5f * t_ - 2.5f) * t_ * t_ + 1.0f;                               \
        (w)[2] = ((-1.5f * t_ + 2.0f) * t_ + 0.5f) * t_;                            \
        (w)[3] = (0.5f * t_ - 0.5f) * t_ * t_;                                      \
    } while (0)
#elif KIND == KIND_BSPLINE && ORDER == 3
#define POLY_WEIGHTS(T, t, w)                                                       \
    do {                                                                            \
        const T t_ = (t), s_ = 1.0f - t_, t2_ = t_ * t_;                            \
        (w)[0] = s_ * s_ * s_ * (1.0f / 6.0f);                                      \
        (w)[1] = (2.0f / 3.0f) + t2_ * (0.5f * t_ - 1.0f);                          \
        (w)[3] = t2_ * t_ * (1.0f / 6.0f);                                          \
        (w)[2] = 1.0f - (w)[0] - (w)[1] - (w)[3];                                   \
    } while (0)
#elif KIND == KIND_BSPLINE
/* B-spline of degree ORDER: a[m] = B_d(t + m) by the Cox-de Boor recursion
 * B_d(x) = (x B_{d-1}(x) + (d + 1 - x) B_{d-1}(x - 1)) / d, tap j gets a[ORDER - j] */
#define POLY_WEIGHTS(T, t, w)                                                       \
    do {                                                                            \
        const T t_ = (t);                                                           \
        T a_[ORDER + 1];                                                            \
        a_[0] = 1.0f;                                                               \
        _Pragma("unroll") for (int d = 1; d <= ORDER; ++d) {                        \
            const float r_ = 1.0f / (float)d;                                       \
            a_[d] = (1.0f - t_) * a_[d - 1] * r_;                                   \
            _Pragma("unroll") for (int m = d - 1; m >= 1; --m)                      \
                a_[m] = ((t_ + (float)m) * a_[m] + ((float)(d + 1 - m) - t_) * a_[m - 1]) * r_; \
            a_[0] = t_ * a_[0] * r_;                                                \
        }                                                                           \
        _Pragma("unroll") for (int j = 0; j < NTAP; ++j) (w)[j] = a_[ORDER - j];    \
        _Pragma("unroll") for (int j = NTAP; j < VW; ++j) (w)[j] = 0.0f;            \
    } while (0)
#endif

#if KIND != KIND_CONSTANT && KIND != KIND_SIMPLEX
/* Weights w[0 .. VW-1] of the taps floor(p + SHIFT) + TAP0 + j at the fraction t in [0, 1)
 * (lanes j >= NTAP get 0). */
inline __attribute__((always_inline)) void weights(const float t, float *w)
{
#if KIND == KIND_FFT || KIND == KIND_SINC
    /* sin(pi (t - k)) = (-1)^k sin(pi t); s = t - k is exact in float32 */
    const float st = SINPI(t);
    float sum = 0.0f;
#pragma unroll
    for (int j = 0; j < 8; ++j) {
        const int k = j + TAP0;
        const float s = t - (float)k;
        const float ss = s == 0.0f ? 1.0f : s; /* no 0/0 in the branch not taken */
        const float sk = (k & 1) ? -st : st;
#if KIND == KIND_FFT
        w[j] = s == 0.0f ? 1.0f : sk / (8.0f * TANPI(ss * 0.125f));
#else
        const float pi2 = 9.869604401089358f; /* pi^2 */
        w[j] = s == 0.0f ? 1.0f : sk * SINPI(ss * 0.25f) * (4.0f / pi2) / (ss * ss);
        sum += w[j];
#endif
    }
#if KIND == KIND_SINC
    const float inv = 1.0f / sum;
#pragma unroll
    for (int j = 0; j < 8; ++j) w[j] *= inv;
#endif
#else
    POLY_WEIGHTS(float, t, w);
#endif
}
#endif

#if KIND != KIND_CONSTANT
/* The interpolant of the image coefficients c (H, W) at (x + dx, y + dy).  The sample
 * position is split as (integer pixel) + floor(d) + t, so the fraction t is exact in
 * float32 however large x is.  Each work-item runs scalar on PoCL (the work-item loop does
 * not vectorise over gathers), hence the contiguous row loads. */
inline __attribute__((always_inline))
float sample(__global const float *c, int x, int y, float dx, float dy)
{
#if KIND == KIND_BILINEAR || KIND == KIND_SIMPLEX
    const float fx = FLOORF(dx), fy = FLOORF(dy);
    const float tx = dx - fx, ty = dy - fy;
    const int xb = x + (int)fx, yb = y + (int)fy;
    const bool in_x = xb >= 0 && xb + 1 < W;
    const bool in_y = yb >= 0 && yb + 1 < H;
    const int o0 = (in_y ? yb : mirror_index(yb, H)) * W;
    const int o1 = (in_y ? yb + 1 : mirror_index(yb + 1, H)) * W;
    const float2 r0 = in_x ? LOAD2(c + o0 + xb) : MROW(c, o0, xb, W, mirror_index);
    const float2 r1 = in_x ? LOAD2(c + o1 + xb) : MROW(c, o1, xb, W, mirror_index);
#if KIND == KIND_BILINEAR
    const float2 r = r0 + ty * (r1 - r0);
    return r.x + tx * (r.y - r.x);
#else
    /* triangle (0,0) (1,0) (1,1) where tx >= ty, else (0,0) (0,1) (1,1) */
    return tx >= ty ? r0.x + tx * (r0.y - r0.x) + ty * (r1.y - r0.y)
                    : r0.x + ty * (r1.x - r0.x) + tx * (r1.y - r1.x);
#endif
#else
    float fx, fy, tx, ty;
    SPLIT(dx, fx, tx);
    SPLIT(dy, fy, ty);
    const int xb = x + (int)fx + TAP0, yb = y + (int)fy + TAP0;
    float wx[VW], wy[VW];
    weights(tx, wx);
    weights(ty, wy);
    floatv r;
    if (xb >= 0 && xb + VW <= W && yb >= 0 && yb + NTAP <= H) {
        const __global float *q = c + yb * W + xb;
        r = wy[0] * LOADV(q);
#pragma unroll
        for (int j = 1; j < NTAP; ++j) r += wy[j] * LOADV(q + j * W);
    } else {
        r = wy[0] * MROW(c, mirror_index(yb, H) * W, xb, W, mirror_index);
#pragma unroll
        for (int j = 1; j < NTAP; ++j)
            r += wy[j] * MROW(c, mirror_index(yb + j, H) * W, xb, W, mirror_index);
    }
    const floatv p = r * PACK(wx);
    return HSUM(p);
#endif
}

/* deform: frame A sampled at (x - u/2, y - v/2) and frame B at (x + u/2, y + v/2) from
 * the dense predictor u, v; one work-item per pixel (the kinds deform8 does not take) */
__kernel __attribute__((reqd_work_group_size(LOCAL_X, 1, 1)))
void deform(__global const float *coef_a, __global const float *coef_b,
            __global const float *u, __global const float *v,
            __global float *def_a, __global float *def_b)
{
    const int x = get_global_id(0), y = get_global_id(1);
    const int xc = x < W ? x : W - 1; /* the padding computes the last column again */
    const int p = y * W + xc;
    const float hu = 0.5f * u[p], hv = 0.5f * v[p];
    const float a = sample(coef_a, xc, y, -hu, -hv);
    const float b = sample(coef_b, xc, y, hu, hv);
    if (x < W) {
        def_a[p] = a;
        def_b[p] = b;
    }
}

/* remap: the image (the coefficients of KIND) sampled at n absolute positions
 * (mx[i], my[i]) = (column, row) px; one work-item per sample (stereo dewarping on a
 * grid of the measurement plane).  Taps off the image are mirrored as everywhere. */
__kernel __attribute__((reqd_work_group_size(LOCAL_X, 1, 1)))
void remap(__global const float *coef, __global const float *mx, __global const float *my,
           __global float *out, const int n)
{
    const int i = get_global_id(0);
    const int ic = i < n ? i : n - 1; /* the padding computes the last sample again */
    const float r = sample(coef, 0, 0, mx[ic], my[ic]);
    if (i < n) out[i] = r;
}
#endif

/* For every pixel (x, y) the grid coordinates gx = clamp((x - x0) / dx, 0, nx - 1) and
 * gy = clamp((y - y0) / dy, 0, ny - 1) (the field continues with its edge values outside
 * the grid) and the interpolant of the coefficients cu, cv (ny, nx) there, as
 * pairs_cl.predictor.sample_field_numpy. */
__kernel __attribute__((reqd_work_group_size(LOCAL_X, 1, 1)))
void dense_predictor(__global const float *cu, __global const float *cv,
                     __global float *u, __global float *v,
                     const float x0, const float y0, const float inv_dx, const float inv_dy,
                     const int nx, const int ny)
{
    const int x = get_global_id(0), y = get_global_id(1);
    const int xc = x < W ? x : W - 1;
#if KIND == KIND_CONSTANT
    const float ru = cu[0], rv = cv[0];
#else
    const float gx = FMINF(FMAXF(((float)xc - x0) * inv_dx, 0.0f), (float)(nx - 1));
    const float gy = FMINF(FMAXF(((float)y - y0) * inv_dy, 0.0f), (float)(ny - 1));
#if KIND == KIND_BILINEAR || KIND == KIND_SIMPLEX
    const float fx = FLOORF(gx), fy = FLOORF(gy);
    const float tx = gx - fx, ty = gy - fy;
    const int ix = (int)fx, iy = (int)fy;
    /* ix + 1 <= nx: one reflection (clamped taps have zero weight: t = 0 at n - 1) */
    const int i0 = ix, i1 = ix + 1 < nx ? ix + 1 : nx - 1;
    const int j0 = iy * nx, j1 = (iy + 1 < ny ? iy + 1 : ny - 1) * nx;
#if KIND == KIND_BILINEAR
#define INTERP(c)                                                                   \
    ((1.0f - ty) * ((1.0f - tx) * c[j0 + i0] + tx * c[j0 + i1]) +                   \
     ty * ((1.0f - tx) * c[j1 + i0] + tx * c[j1 + i1]))
#else
#define INTERP(c)                                                                   \
    (tx >= ty ? c[j0 + i0] + tx * (c[j0 + i1] - c[j0 + i0]) + ty * (c[j1 + i1] - c[j0 + i1]) \
              : c[j0 + i0] + ty * (c[j1 + i0] - c[j0 + i0]) + tx * (c[j1 + i1] - c[j1 + i0]))
#endif
    const float ru = INTERP(cu), rv = INTERP(cv);
#undef INTERP
#else
    float fx, fy, tx, ty;
    SPLIT(gx, fx, tx);
    SPLIT(gy, fy, ty);
    const int ix = (int)fx + TAP0, iy = (int)fy + TAP0;
    float wx[VW], wy[VW];
    weights(tx, wx);
    weights(ty, wy);
    floatv ru4, rv4;
    if (ix >= 0 && ix + VW <= nx && iy >= 0 && iy + NTAP <= ny) {
        /* inside the grid: each row of taps is one contiguous vector */
        const int o = iy * nx + ix;
        ru4 = wy[0] * LOADV(cu + o);
        rv4 = wy[0] * LOADV(cv + o);
#pragma unroll
        for (int j = 1; j < NTAP; ++j) {
            ru4 += wy[j] * LOADV(cu + o + j * nx);
            rv4 += wy[j] * LOADV(cv + o + j * nx);
        }
    } else {
        int o = mirror_tap(iy, ny) * nx;
        ru4 = wy[0] * MROW(cu, o, ix, nx, mirror_tap);
        rv4 = wy[0] * MROW(cv, o, ix, nx, mirror_tap);
#pragma unroll
        for (int j = 1; j < NTAP; ++j) {
            o = mirror_tap(iy + j, ny) * nx;
            ru4 += wy[j] * MROW(cu, o, ix, nx, mirror_tap);
            rv4 += wy[j] * MROW(cv, o, ix, nx, mirror_tap);
        }
    }
    const floatv wxv = PACK(wx);
    ru4 *= wxv;
    rv4 *= wxv;
    const float ru = HSUM(ru4), rv = HSUM(rv4);
#endif
#endif
    if (x < W) {
        u[y * W + x] = ru;
        v[y * W + x] = rv;
    }
}

#if KIND == KIND_BILINEAR || KIND == KIND_BICUBIC || KIND == KIND_BSPLINE
/* deform8: deform for the polynomial kinds, eight pixels of a row per work-item.
 *
 * The taps of eight neighbouring samples overlap: where the integer parts of their
 * displacements differ by at most 1 (any field smoother than 1/8 px per px), lane l's tap j
 * along x is column xb + l + sx_l + j with sx_l in {0, 1}, which is lane l of one of two
 * contiguous float8 loads, and likewise along y; so each sample takes NTAP + 1 rows of
 * NTAP + 1 vector loads and per-lane selects, the weights computed for all lanes at once.
 * Blocks that break the rule or touch the border (mirrored taps) and the last, partial
 * block of a row take the scalar sample() lane by lane.  The sums run along x then y
 * (sample() goes y then x): the results agree to float32 rounding.
 *
 * The predictor comes from the dense fields u, v or, with PRED_ROWS, is finished from the
 * rows of pairs_cl.predictor.PredictorRows, u = sum_t wy[y, t] tu[iy[y, t], x] over PNTAP
 * taps (the sums of dense_rows.cl), so the dense fields are never stored.  Every buffer
 * read by rows of eight (u, v, tu, tv) has 8 floats of padding after its end.
 * Host defines as for deform plus LOCAL8 (work-group width) and PRED_ROWS, PNTAP.
 * Global size (ceil(W / 8) rounded up to LOCAL8, H).
 */

#ifndef PRED_ROWS
#define PRED_ROWS 0
#endif

#if PAIRS_POCL
#define CONVERT_INT8(x) __builtin_convertvector((x), int8)
#define CONVERT_FLOAT8(x) __builtin_convertvector((x), float8)
#else
#define CONVERT_INT8(x) convert_int8(x)
#define CONVERT_FLOAT8(x) convert_float8(x)
#endif

/* SPLIT8: SPLIT of eight values, the floor by truncation corrected where it rounded up */
#if KIND == KIND_BSPLINE && ORDER % 2 == 0
#define SPLIT8(p, fi, t)                                                            \
    do {                                                                            \
        const int8 ti_ = CONVERT_INT8(p);                                           \
        const float8 tf_ = CONVERT_FLOAT8(ti_);                                     \
        const int8 up_ = (p) < tf_;                                                 \
        const float8 th_ = ((p) - (tf_ + CONVERT_FLOAT8(up_))) + 0.5f;              \
        const int8 ge_ = th_ >= 1.0f;                                               \
        (fi) = ti_ + up_ - ge_;                                                     \
        (t) = ge_ ? th_ - 1.0f : th_;                                               \
    } while (0)
#else
#define SPLIT8(p, fi, t)                                                            \
    do {                                                                            \
        const int8 ti_ = CONVERT_INT8(p);                                           \
        const float8 tf_ = CONVERT_FLOAT8(ti_);                                     \
        const int8 up_ = (p) < tf_;                                                 \
        (fi) = ti_ + up_;                                                           \
        (t) = (p) - (tf_ + CONVERT_FLOAT8(up_));                                    \
    } while (0)
#endif

inline __attribute__((always_inline)) int hmin8(const int8 v)
{
    const int4 a = v.lo < v.hi ? v.lo : v.hi;
    const int2 b = a.lo < a.hi ? a.lo : a.hi;
    return b.x < b.y ? b.x : b.y;
}

inline __attribute__((always_inline)) int hmax8(const int8 v)
{
    const int4 a = v.lo > v.hi ? v.lo : v.hi;
    const int2 b = a.lo > a.hi ? a.lo : a.hi;
    return b.x > b.y ? b.x : b.y;
}

#define LANES8(F)                                                                   \
    F(0, s0) F(1, s1) F(2, s2) F(3, s3) F(4, s4) F(5, s5) F(6, s6) F(7, s7)

/* the interpolant at (x0 + l + dx_l, y + dy_l) for the eight lanes l; xc: the lanes'
 * columns clamped into the image (the scalar path's pixels) */
inline __attribute__((always_inline))
float8 sample8(__global const float *c, const int x0, const int y, const float8 dx,
               const float8 dy, const int8 xc)
{
    int8 kx, ky;
    float8 tx, ty;
    SPLIT8(dx, kx, tx);
    SPLIT8(dy, ky, ty);
    const int kx0 = hmin8(kx), ky0 = hmin8(ky);
    const int8 sx = kx - kx0, sy = ky - ky0;
    const int xb = x0 + kx0 + TAP0, yb = y + ky0 + TAP0;
    if (hmax8(sx | sy) <= 1 && x0 + 8 <= W && xb >= 0 && xb + NTAP + 8 <= W && yb >= 0 &&
        yb + NTAP + 1 <= H) {
        float8 wx[VW], wy[VW];
        POLY_WEIGHTS(float8, tx, wx);
        POLY_WEIGHTS(float8, ty, wy);
        const int8 hx = sx > 0, hy = sy > 0;
        float8 out = 0.0f, prev = 0.0f;
#pragma unroll
        for (int i = 0; i <= NTAP; ++i) {
            const __global float *q = c + (yb + i) * W + xb;
            float8 a = LOAD8(q), row = 0.0f;
#pragma unroll
            for (int j = 0; j < NTAP; ++j) {
                const float8 b = LOAD8(q + j + 1);
                row += wx[j] * (hx ? b : a);
                a = b;
            }
            if (i > 0) out += wy[i - 1] * (hy ? row : prev);
            prev = row;
        }
        return out;
    }
    float8 r;
#define LANE_(l, s) r.s = sample(c, xc.s, y, dx.s, dy.s);
    LANES8(LANE_)
#undef LANE_
    return r;
}

__kernel __attribute__((reqd_work_group_size(LOCAL8, 1, 1)))
void deform8(__global const float *coef_a, __global const float *coef_b,
#if PRED_ROWS
             __global const float *tu, __global const float *tv,
             __global const int *iy, __global const float *wy,
#else
             __global const float *u, __global const float *v,
#endif
             __global float *def_a, __global float *def_b)
{
    const int x0 = get_global_id(0) * 8, y = get_global_id(1);
    if (x0 >= W) return;
#if PRED_ROWS
    float8 su = 0.0f, sv = 0.0f;
#pragma unroll
    for (int t = 0; t < PNTAP; t++) {
        const int r = iy[y * PNTAP + t];
        const float wt = wy[y * PNTAP + t];
        su += wt * LOAD8(tu + r * W + x0);
        sv += wt * LOAD8(tv + r * W + x0);
    }
#else
    const float8 su = LOAD8(u + y * W + x0), sv = LOAD8(v + y * W + x0);
#endif
    const float8 hu = 0.5f * su, hv = 0.5f * sv;
    const int8 xs = x0 + (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    const int8 xc = xs < W ? xs : W - 1;
    const float8 a = sample8(coef_a, x0, y, -hu, -hv, xc);
    const float8 b = sample8(coef_b, x0, y, hu, hv, xc);
    const int p = y * W + x0;
    if (x0 + 8 <= W) {
        STORE8(def_a + p, a);
        STORE8(def_b + p, b);
    } else {
        const int n = W - x0;
#define LANE_(l, s)                                                                 \
        if (l < n) {                                                                \
            def_a[p + l] = a.s;                                                     \
            def_b[p + l] = b.s;                                                     \
        }
        LANES8(LANE_)
#undef LANE_
    }
}
#endif
