// Exact scores of (candidate, entry) pairs: the encoder's decisions (compressor/vq/score.py and
// compressor/vq/chroma.py are the reference, compressor/ssim.py the definition of the SSIM).
//
// Candidates arrive scaled to mean one with their per-window moments; entries (the decoded
// reconstructions of the proposed entries) likewise.  One work item scores one pair.
// Inputs are float; products, sums and the SSIM formula are REAL (double where the device has
// it, like the reference).
#pragma OPENCL FP_CONTRACT OFF
#ifdef HAVE_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
#else
typedef float REAL;
#endif

#define WIN 11

// out[p] = SSIM(candidate rows[p], entry cols[p]); x (C, n), y (E, n); moments (., W).
// dots[p] = E[xy] over the whole row (the host forms the energy error |1 - E[xy] / E[x^2]| from it).
__kernel void ssim_pairs(__global const float *x, __global const REAL *mux, __global const REAL *ex2x,
                         __global const REAL *L,
                         __global const float *y, __global const REAL *muy, __global const REAL *ex2y,
                         __global const int *rows, __global const int *cols,
                         const int n, __global REAL *dots, __global REAL *out)
{
    size_t p = get_global_id(0);
    int W = n / WIN;
    size_t r = rows[p], c = cols[p];
    __global const float *xr = x + r * n;
    __global const float *yc = y + c * n;
    REAL c1 = (REAL)0.01 * L[r];
    REAL c2 = (REAL)0.03 * L[r];
    c1 *= c1;
    c2 *= c2;
    REAL acc = 0, exy_sum = 0;
    for (int w = 0; w < W; ++w) {
        REAL dot = 0;
        for (int i = 0; i < WIN; ++i)
            dot += (REAL)xr[w * WIN + i] * (REAL)yc[w * WIN + i];
        REAL exy = dot / (REAL)WIN;
        exy_sum += exy;
        REAL mx = mux[r * W + w], my = muy[c * W + w];
        REAL vx = ex2x[r * W + w] - mx * mx, vy = ex2y[c * W + w] - my * my;
        REAL cxy = exy - mx * my;
        acc += (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2));
    }
    out[p] = acc / (REAL)W;
    dots[p] = exy_sum / (REAL)W;
}

// out[p] = chroma error of candidate rows[p] against entry cols[p]; c (C, n, 2), w (C, n), rc (E, n, 2).
// mode 0: luminance-weighted RMS of the Euclidean chroma difference (weights sum to one per candidate);
// mode 1: largest absolute difference of a chroma coordinate;
// mode 2: max(|weighted mean difference|, weighted RMS / ratio).
__kernel void chroma_pairs(__global const float *c, __global const float *w, __global const float *rc,
                           __global const int *rows, __global const int *cols,
                           const int n, const int mode, const REAL ratio, __global REAL *out)
{
    size_t p = get_global_id(0);
    size_t r = rows[p], e = cols[p];
    __global const float *cr = c + r * 2 * n;
    __global const float *er = rc + e * 2 * n;
    REAL acc = 0, b0 = 0, b1 = 0;
    if (mode != 1) {
        __global const float *wr = w + r * n;
        for (int i = 0; i < n; ++i) {
            float d0 = cr[2 * i] - er[2 * i];
            float d1 = cr[2 * i + 1] - er[2 * i + 1];
            REAL e2 = (REAL)(d0 * d0) + (REAL)(d1 * d1);
            acc += (REAL)wr[i] * e2;
            b0 += (REAL)wr[i] * (REAL)d0;
            b1 += (REAL)wr[i] * (REAL)d1;
        }
        if (mode == 0)
            out[p] = sqrt(acc);
        else
            out[p] = fmax(sqrt(b0 * b0 + b1 * b1), sqrt(acc) / ratio);
    } else {
        float m = 0.0f;
        for (int i = 0; i < 2 * n; ++i)
            m = fmax(m, fabs(cr[i] - er[i]));
        out[p] = (REAL)m;
    }
}
