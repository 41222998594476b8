/* correlate.cl: weighted circular FFT cross-correlation of interrogation windows.
 *
 * Defines: WH, WW (window height/width, powers of two), LOG2_WH, LOG2_WW, MASKED;
 * SUP_Y0, SUP_Y1, SUP_X0, SUP_X1 (the rows/columns whose mean is removed: the whole plane,
 * or a smaller interrogation window zero-padded in it - its weight is zero outside).
 * With MASKED=1 the image `fluid` (1 fluid, 0 masked) weights every pixel: the means are
 * taken over fluid pixels only and masked pixels enter the correlation with weight 0.
 * With ADAPTIVE=1 every window has its own separable weight (adaptive resolution): window
 * k takes row profile tab[NW*WW + widx[2k+1]*WH + i] and column profile
 * tab[widx[2k]*WW + j] (square roots of the weights) instead of sqrt_weight.
 * Windows are handled 8 at once, one per float8 lane, so every butterfly is an 8-wide
 * vector operation (PoCL runs kernels with inner loops scalar unless the vectors are
 * explicit).  Work-item g owns windows 16g .. 16g+15: two forward transforms (one per
 * 8 windows, each packing frames A and B as z = a + i b) and ONE inverse transform for
 * all 16, since both halves' correlations are real: IFFT(C1 + i C2) = R1 + i R2.
 * Plane blocks (WH*WW float8, lane = window): block 2g (the real part) ends holding the
 * planes of windows 16g..16g+7, block 2g+1 those of 16g+8..16g+15, so window k's plane
 * sits in block k/8, lane k%8; `aux` is per-work-item scratch of the same size.
 *
 * Steps per 8 windows: cut both windows, remove their means, multiply by sqrt(weight);
 * pack z = a + i b; 2-D FFT; split the spectra A = (Z(k) + Z*(-k))/2,
 * B = (Z(k) - Z*(-k))/2i; C = conj(A) B.  Then Y = C1 + i C2, inverse 2-D FFT,
 * R = part / (N sqrt(Sa Sb)).  Planes are in FFT order (shift s at index s mod n).
 */

#define NPIX (WH * WW)
#ifndef SUP_Y0
#define SUP_Y0 0
#define SUP_Y1 WH
#define SUP_X0 0
#define SUP_X1 WW
#endif
#define NSUP ((SUP_Y1 - SUP_Y0) * (SUP_X1 - SUP_X0))
#define IN_SUPPORT(i, j) ((i) >= SUP_Y0 && (i) < SUP_Y1 && (j) >= SUP_X0 && (j) < SUP_X1)

#define INLINE inline __attribute__((always_inline))
#define UNROLL _Pragma("unroll")

INLINE int bitrev(int k, const int logn)
{
    int r = 0;
    UNROLL for (int b = 0; b < logn; b++) {
        r = (r << 1) | (k & 1);
        k >>= 1;
    }
    return r;
}

/* In-place radix-2 DIT FFT of N float8-complex values at start + k*stride, fully
 * unrolled (N is a compile-time constant, so every index and twiddle index folds and the
 * values live in registers/stack slots rather than a dynamically indexed array).
 * twr/twi hold cos/-sin(2 pi j / N), j < N/2; DIR = +1 forward, -1 inverse. */
#define DEFINE_FFT(NAME, N, LOGN, DIR)                                              \
INLINE void NAME(__global float8 *re, __global float8 *im, const int start,         \
                 const int stride, __constant const float *twr,                     \
                 __constant const float *twi)                                       \
{                                                                                   \
    float8 xr[N], xi[N];                                                            \
    UNROLL for (int k = 0; k < N; k++) {                                            \
        const int r = bitrev(k, LOGN);                                              \
        xr[r] = re[start + k * stride];                                             \
        xi[r] = im[start + k * stride];                                             \
    }                                                                               \
    /* stages in pairs (radix 2^2): four values loaded, two stages of butterflies, four  \
     * stored; an odd last stage runs alone */                                        \
    UNROLL for (int s = 1; s <= LOGN; s += 2) {                                     \
        const int h = 1 << (s - 1);                                                 \
        if (s == LOGN) {                                                            \
            UNROLL for (int j = 0; j < h; j++) {                                    \
                const float wr = twr[j * (N >> s)];                                 \
                const float wi = (DIR) * twi[j * (N >> s)];                         \
                const float8 tr = wr * xr[j + h] - wi * xi[j + h];                  \
                const float8 ti = wr * xi[j + h] + wi * xr[j + h];                  \
                xr[j + h] = xr[j] - tr;                                             \
                xi[j + h] = xi[j] - ti;                                             \
                xr[j] = xr[j] + tr;                                                 \
                xi[j] = xi[j] + ti;                                                 \
            }                                                                       \
        } else {                                                                    \
            UNROLL for (int k = 0; k < N; k += 4 * h) {                             \
                UNROLL for (int j = 0; j < h; j++) {                                \
                    const int p0 = k + j, p1 = p0 + h, p2 = p0 + 2 * h, p3 = p0 + 3 * h; \
                    float8 r0 = xr[p0], i0 = xi[p0], r1 = xr[p1], i1 = xi[p1];      \
                    float8 r2 = xr[p2], i2 = xi[p2], r3 = xr[p3], i3 = xi[p3];      \
                    /* stage s: (p0, p1) and (p2, p3), twiddle j of span 2h */      \
                    const float ar = twr[j * (N >> s)];                             \
                    const float ai = (DIR) * twi[j * (N >> s)];                     \
                    float8 tr = ar * r1 - ai * i1, ti = ar * i1 + ai * r1;          \
                    r1 = r0 - tr; i1 = i0 - ti; r0 = r0 + tr; i0 = i0 + ti;         \
                    tr = ar * r3 - ai * i3; ti = ar * i3 + ai * r3;                 \
                    r3 = r2 - tr; i3 = i2 - ti; r2 = r2 + tr; i2 = i2 + ti;         \
                    /* stage s+1: (p0, p2) twiddle j, (p1, p3) twiddle j+h, span 4h */ \
                    const float br = twr[j * (N >> (s + 1))];                       \
                    const float bi = (DIR) * twi[j * (N >> (s + 1))];               \
                    const float cr = twr[(j + h) * (N >> (s + 1))];                 \
                    const float ci = (DIR) * twi[(j + h) * (N >> (s + 1))];         \
                    tr = br * r2 - bi * i2; ti = br * i2 + bi * r2;                 \
                    xr[p2] = r0 - tr; xi[p2] = i0 - ti;                             \
                    xr[p0] = r0 + tr; xi[p0] = i0 + ti;                             \
                    tr = cr * r3 - ci * i3; ti = cr * i3 + ci * r3;                 \
                    xr[p3] = r1 - tr; xi[p3] = i1 - ti;                             \
                    xr[p1] = r1 + tr; xi[p1] = i1 + ti;                             \
                }                                                                   \
            }                                                                       \
        }                                                                           \
    }                                                                               \
    UNROLL for (int k = 0; k < N; k++) {                                            \
        re[start + k * stride] = xr[k];                                             \
        im[start + k * stride] = xi[k];                                             \
    }                                                                               \
}

/* 8-point DFT of private values in registers (natural order in and out). */
INLINE void dft8(float8 *xr, float8 *xi, const float dir)
{
    const float c = 0.70710678118654752f;
    const float wr8[4] = {1.0f, c, 0.0f, -c};
    const float wi8[4] = {0.0f, -c, -1.0f, -c};
    const int rev[8] = {0, 4, 2, 6, 1, 5, 3, 7};
    float8 ar[8], ai[8];
    UNROLL for (int k = 0; k < 8; k++) {
        ar[k] = xr[rev[k]];
        ai[k] = xi[rev[k]];
    }
    UNROLL for (int s = 1; s <= 3; s++) {
        const int h = 1 << (s - 1);
        UNROLL for (int k = 0; k < 8; k += 2 * h) {
            UNROLL for (int j = 0; j < h; j++) {
                const float wr = wr8[j * (4 >> (s - 1))];
                const float wi = dir * wi8[j * (4 >> (s - 1))];
                const int p = k + j, q = k + j + h;
                const float8 tr = wr * ar[q] - wi * ai[q];
                const float8 ti = wr * ai[q] + wi * ar[q];
                ar[q] = ar[p] - tr;
                ai[q] = ai[p] - ti;
                ar[p] = ar[p] + tr;
                ai[p] = ai[p] + ti;
            }
        }
    }
    UNROLL for (int k = 0; k < 8; k++) {
        xr[k] = ar[k];
        xi[k] = ai[k];
    }
}

/* 4-point DFT of private values in registers (natural order in and out). */
INLINE void dft4(float8 *xr, float8 *xi, const float dir)
{
    const float8 s0r = xr[0] + xr[2], s0i = xi[0] + xi[2];
    const float8 d0r = xr[0] - xr[2], d0i = xi[0] - xi[2];
    const float8 s1r = xr[1] + xr[3], s1i = xi[1] + xi[3];
    const float8 d1r = xr[1] - xr[3], d1i = xi[1] - xi[3];
    /* W4^1 = -i dir: (d1r + i d1i) (-i dir) = dir d1i - i dir d1r */
    xr[0] = s0r + s1r;
    xi[0] = s0i + s1i;
    xr[2] = s0r - s1r;
    xi[2] = s0i - s1i;
    xr[1] = d0r + dir * d1i;
    xi[1] = d0i - dir * d1r;
    xr[3] = d0r - dir * d1i;
    xi[3] = d0i + dir * d1r;
}

/* N = 8 M point FFT, four-step Cooley-Tukey (n = M n1 + n2, k = k1 + 8 k2): M 8-point
 * DFTs over n1, twiddles W_N^(n2 k1), eight M-point DFTs (DFTM) over n2.  Every small
 * DFT stays in registers; the fully unrolled radix-2 form of 64 points spilled so much
 * that it ran 4x slower per butterfly than at 32 points (32 = 8 x 4, 64 = 8 x 8). */
#define DEFINE_FOURSTEP(NAME, M, DFTM, DIR)                                         \
INLINE void NAME(__global float8 *re, __global float8 *im, const int start,         \
                 const int stride, __constant const float *twr,                     \
                 __constant const float *twi)                                       \
{                                                                                   \
    float8 yr[8 * (M)], yi[8 * (M)];                                                \
    UNROLL for (int n2 = 0; n2 < (M); n2++) {                                       \
        float8 ar[8], ai[8];                                                        \
        UNROLL for (int n1 = 0; n1 < 8; n1++) {                                     \
            ar[n1] = re[start + ((M) * n1 + n2) * stride];                          \
            ai[n1] = im[start + ((M) * n1 + n2) * stride];                          \
        }                                                                           \
        dft8(ar, ai, (DIR));                                                        \
        UNROLL for (int k1 = 0; k1 < 8; k1++) {                                     \
            const int j = n2 * k1, h = 4 * (M);                                     \
            const float wr = j < h ? twr[j] : -twr[j - h];                          \
            const float wi = (DIR) * (j < h ? twi[j] : -twi[j - h]);                \
            yr[(M) * k1 + n2] = wr * ar[k1] - wi * ai[k1];                          \
            yi[(M) * k1 + n2] = wr * ai[k1] + wi * ar[k1];                          \
        }                                                                           \
    }                                                                               \
    UNROLL for (int k1 = 0; k1 < 8; k1++) {                                         \
        DFTM(yr + (M) * k1, yi + (M) * k1, (DIR));                                  \
        UNROLL for (int k2 = 0; k2 < (M); k2++) {                                   \
            re[start + (k1 + 8 * k2) * stride] = yr[(M) * k1 + k2];                 \
            im[start + (k1 + 8 * k2) * stride] = yi[(M) * k1 + k2];                 \
        }                                                                           \
    }                                                                               \
}

#if WW == 64
DEFINE_FOURSTEP(fft_row_fwd, 8, dft8, 1.0f)
DEFINE_FOURSTEP(fft_row_inv, 8, dft8, -1.0f)
#elif WW == 32
DEFINE_FOURSTEP(fft_row_fwd, 4, dft4, 1.0f)
DEFINE_FOURSTEP(fft_row_inv, 4, dft4, -1.0f)
#else
DEFINE_FFT(fft_row_fwd, WW, LOG2_WW, 1.0f)
DEFINE_FFT(fft_row_inv, WW, LOG2_WW, -1.0f)
#endif
#if WH == 64
DEFINE_FOURSTEP(fft_col_fwd, 8, dft8, 1.0f)
DEFINE_FOURSTEP(fft_col_inv, 8, dft8, -1.0f)
#elif WH == 32
DEFINE_FOURSTEP(fft_col_fwd, 4, dft4, 1.0f)
DEFINE_FOURSTEP(fft_col_inv, 4, dft4, -1.0f)
#else
DEFINE_FFT(fft_col_fwd, WH, LOG2_WH, 1.0f)
DEFINE_FFT(fft_col_inv, WH, LOG2_WH, -1.0f)
#endif

inline void fft2(__global float8 *re, __global float8 *im, const int base,
                 __constant const float *twr_w, __constant const float *twi_w,
                 __constant const float *twr_h, __constant const float *twi_h, const float dir)
{
    if (dir > 0.0f) {
        for (int i = 0; i < WH; i++)
            fft_row_fwd(re, im, base + i * WW, 1, twr_w, twi_w);
        for (int j = 0; j < WW; j++)
            fft_col_fwd(re, im, base + j, WW, twr_h, twi_h);
    } else {
        for (int i = 0; i < WH; i++)
            fft_row_inv(re, im, base + i * WW, 1, twr_w, twi_w);
        for (int j = 0; j < WW; j++)
            fft_col_inv(re, im, base + j, WW, twr_h, twi_h);
    }
}

inline float8 plane_scale(const float8 energy)
{
    float8 s;
    s.s0 = energy.s0 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s0)) : 0.0f;
    s.s1 = energy.s1 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s1)) : 0.0f;
    s.s2 = energy.s2 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s2)) : 0.0f;
    s.s3 = energy.s3 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s3)) : 0.0f;
    s.s4 = energy.s4 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s4)) : 0.0f;
    s.s5 = energy.s5 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s5)) : 0.0f;
    s.s6 = energy.s6 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s6)) : 0.0f;
    s.s7 = energy.s7 > 0.0f ? 1.0f / (NPIX * SQRTF(energy.s7)) : 0.0f;
    return s;
}

#define GATHER8(p, k) (float8)(p##0[k], p##1[k], p##2[k], p##3[k], p##4[k], p##5[k], p##6[k], p##7[k])

/* Cut, weight and transform windows w0 .. w0+7 (scratch: re, im); store their cross
 * spectra C = conj(A) B, normalised by N sqrt(sum(a^2) sum(b^2)), in (yr, yi), or add
 * i C to what is there (accumulate). */
inline void spectrum(__global const float *img_a, __global const float *img_b,
                       const int img_w, __global const int *oy, __global const int *ox,
                       __global const float *sqrt_weight,
                       __constant const float *twr_w, __constant const float *twi_w,
                       __constant const float *twr_h, __constant const float *twi_h,
                       __global float8 *re, __global float8 *im,
                       __global const float *fluid, __global const int *widx,
                       __global const float *tab, const int w0,
                       __global float8 *yr, __global float8 *yi, const int accumulate)
{
#define ORIGIN(l) (oy[w0 + l] * img_w + ox[w0 + l])
    __global const float *a0 = img_a + ORIGIN(0), *a1 = img_a + ORIGIN(1),
                         *a2 = img_a + ORIGIN(2), *a3 = img_a + ORIGIN(3),
                         *a4 = img_a + ORIGIN(4), *a5 = img_a + ORIGIN(5),
                         *a6 = img_a + ORIGIN(6), *a7 = img_a + ORIGIN(7);
    __global const float *b0 = img_b + ORIGIN(0), *b1 = img_b + ORIGIN(1),
                         *b2 = img_b + ORIGIN(2), *b3 = img_b + ORIGIN(3),
                         *b4 = img_b + ORIGIN(4), *b5 = img_b + ORIGIN(5),
                         *b6 = img_b + ORIGIN(6), *b7 = img_b + ORIGIN(7);
#if MASKED
    __global const float *f0 = fluid + ORIGIN(0), *f1 = fluid + ORIGIN(1),
                         *f2 = fluid + ORIGIN(2), *f3 = fluid + ORIGIN(3),
                         *f4 = fluid + ORIGIN(4), *f5 = fluid + ORIGIN(5),
                         *f6 = fluid + ORIGIN(6), *f7 = fluid + ORIGIN(7);
    float8 cnt = (float8)(0.0f);
#endif
#undef ORIGIN

    /* cut the windows and their means */
    float8 sa = (float8)(0.0f), sb = (float8)(0.0f);
    for (int i = 0; i < WH; i++) {
        for (int j = 0; j < WW; j++) {
            const int k = i * img_w + j;
            float8 va = GATHER8(a, k);
            float8 vb = GATHER8(b, k);
#if MASKED
            const float8 m = GATHER8(f, k);
            va *= m;
            vb *= m;
            if (IN_SUPPORT(i, j))
                cnt += m;
#endif
            if (IN_SUPPORT(i, j)) {
                sa += va;
                sb += vb;
            }
            re[i * WW + j] = va;
            im[i * WW + j] = vb;
        }
    }
#if MASKED
    const float8 inv = cnt > 0.0f ? 1.0f / cnt : (float8)(0.0f);
    const float8 ma = sa * inv, mb = sb * inv;
#else
    const float8 ma = sa * (1.0f / NSUP), mb = sb * (1.0f / NSUP);
#endif
    float8 ea = (float8)(0.0f), eb = (float8)(0.0f);
#if ADAPTIVE
#define WX(l) tab[widx[2 * (w0 + l)] * WW + j]
#define WY(l) tab[NW * WW + widx[2 * (w0 + l) + 1] * WH + i]
    float8 wx8[WW];
    for (int j = 0; j < WW; j++)
        wx8[j] = (float8)(WX(0), WX(1), WX(2), WX(3), WX(4), WX(5), WX(6), WX(7));
    for (int i = 0; i < WH; i++) {
        const float8 wy8 = (float8)(WY(0), WY(1), WY(2), WY(3), WY(4), WY(5), WY(6), WY(7));
        for (int j = 0; j < WW; j++) {
            const int p = i * WW + j;
            const float8 w = wy8 * wx8[j];
#undef WX
#undef WY
#else
    for (int p = 0; p < NPIX; p++) {
        {
            const float w = sqrt_weight[p];
#endif
#if MASKED
            /* masked pixels hold 0 (see above): keep them at 0 after the mean is removed */
            const float8 m = GATHER8(f, (p / WW) * img_w + p % WW);
            const float8 va = (re[p] - ma) * (w * m);
            const float8 vb = (im[p] - mb) * (w * m);
#else
            const float8 va = (re[p] - ma) * w;
            const float8 vb = (im[p] - mb) * w;
#endif
            ea += va * va;
            eb += vb * vb;
            re[p] = va;
            im[p] = vb;
        }
    }

    fft2(re, im, 0, twr_w, twi_w, twr_h, twi_h, 1.0f);

    /* C(k) = conj(A(k)) B(k), and C(-k) = conj(C(k)) since the correlation is real;
     * scaled here by 1 / (N sqrt(energy)) (the inverse FFT is linear), so the planes come
     * out normalised.  The first 8 windows store C1 in (yr, yi); the second 8
     * (accumulate) add i C2 to it, making Y = C1 + i C2 for the shared inverse. */
    const float8 energy = ea * eb;
    const float8 sc = plane_scale(energy);
    for (int ky = 0; ky < WH; ky++) {
        const int nky = (WH - ky) & (WH - 1);
        for (int kx = 0; kx < WW; kx++) {
            const int nkx = (WW - kx) & (WW - 1);
            const int p = ky * WW + kx, q = nky * WW + nkx;
            if (q < p) continue;
            const float8 zr = re[p], zi = im[p];
            const float8 wr = re[q], wi = im[q];
            const float8 ar = 0.5f * (zr + wr), ai = 0.5f * (zi - wi);
            const float8 br = 0.5f * (zi + wi), bi = 0.5f * (wr - zr);
            const float8 cr = sc * (ar * br + ai * bi);
            const float8 ci = sc * (ar * bi - ai * br);
            if (!accumulate) {
                yr[q] = cr;
                yi[q] = -ci;
                yr[p] = cr;
                yi[p] = ci;
            } else if (p == q) {
                yr[p] -= ci;
                yi[p] += cr;
            } else {
                yr[p] -= ci;
                yi[p] += cr;
                yr[q] += ci;
                yi[q] += cr;
            }
        }
    }
}

__kernel void correlate(__global const float *img_a, __global const float *img_b,
                        const int img_w,
                        __global const int *oy, __global const int *ox,
                        __global const float *sqrt_weight,
                        __constant const float *twr_w, __constant const float *twi_w,
                        __constant const float *twr_h, __constant const float *twi_h,
                        __global float8 *planes, __global float8 *aux,
                        __global const float *fluid,
                        __global const int *widx, __global const float *tab,
                        const int first)
{
    /* windows first + 16g .. first + 16g + 15 (the host correlates a large grid in
     * chunks that reuse the plane buffers); plane blocks are counted from the chunk */
    const int g = get_global_id(0);
    __global float8 *yr = planes + (2 * g) * NPIX, *yi = planes + (2 * g + 1) * NPIX;
    __global float8 *cr = aux + (2 * g) * NPIX, *ci = aux + (2 * g + 1) * NPIX;
    spectrum(img_a, img_b, img_w, oy, ox, sqrt_weight, twr_w, twi_w, twr_h, twi_h, yr, yi,
             fluid, widx, tab, first + 16 * g, yr, yi, 0);
    spectrum(img_a, img_b, img_w, oy, ox, sqrt_weight, twr_w, twi_w, twr_h, twi_h, cr, ci,
             fluid, widx, tab, first + 16 * g + 8, yr, yi, 1);
    /* Y = C1 + i C2: one inverse transform gives R1 (real part) and R2 (imaginary part) */
    fft2(yr, yi, 0, twr_w, twi_w, twr_h, twi_h, -1.0f);
}
