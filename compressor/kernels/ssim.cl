// Scoring candidates against every entry of a codebook (compressor/vq_reference.py is the
// reference, compressor/ssim.py the definition).
//
// Entries live on the device as their reconstructions `rl` (cap, n) with the factor `f` that
// scales each to mean 1 (f == 0: an all-zero entry, scored as all ones), the per-window means
// `mu` and second moments `ex2` (cap, W), squared norms `nrm2` and chroma `rc` (cap, n, 2).
// Candidates arrive already scaled to mean 1, with their window moments and the SSIM constants
// C1, C2 of their data range L (computed on the host, as the reference does).
// One work item scores one (candidate, entry) pair.  Window products accumulate in float
// (as the reference's float32 matmul); the SSIM formula runs in REAL (double where the
// device has it, like the reference).
#pragma OPENCL FP_CONTRACT OFF
#ifdef HAVE_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double REAL;
#else
typedef float REAL;
#endif

#define WIN 11

inline float entry_value(__global const float *rl, float f, size_t at)
{
    return (f == 0.0f) ? 1.0f : rl[at] * f;
}

inline REAL pair_ssim(__global const float *x, __global const REAL *mux, __global const REAL *ex2x,
                      REAL c1, REAL c2, __global const float *rl, float f,
                      __global const float *mu, __global const float *ex2, int W)
{
    REAL acc = 0;
    for (int w = 0; w < W; ++w) {
        float dot = 0.0f;
        for (int i = 0; i < WIN; ++i)
            dot += x[w * WIN + i] * entry_value(rl, f, (size_t)w * WIN + i);
        REAL exy = (REAL)(dot / (float)WIN);
        REAL mx = mux[w], my = mu[w];
        REAL vx = ex2x[w] - mx * mx, vy = (REAL)ex2[w] - my * my;
        REAL cxy = exy - mx * my;
        acc += (2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2));
    }
    return acc / W;
}

// out (C, stop): SSIM of every candidate against entries 0..stop.
__kernel void ssim_all(__global const float *x, __global const REAL *mux, __global const REAL *ex2x,
                       __global const REAL *cc, __global const float *rl, __global const float *f,
                       __global const float *mu, __global const float *ex2,
                       const int n, const int stop, __global REAL *out)
{
    int c = get_global_id(0), e = get_global_id(1);
    if (e >= stop) return;
    int W = n / WIN;
    REAL c1 = cc[2 * c], c2 = cc[2 * c + 1];
    out[(size_t)c * stop + e] = pair_ssim(x + (size_t)c * n, mux + (size_t)c * W, ex2x + (size_t)c * W, c1, c2,
                                          rl + (size_t)e * n, f[e], mu + (size_t)e * W, ex2 + (size_t)e * W, W);
}

// out (C, K): SSIM of candidate c against entries ids[c, :] (the L2 preselection's survivors).
__kernel void ssim_ids(__global const float *x, __global const REAL *mux, __global const REAL *ex2x,
                       __global const REAL *cc, __global const float *rl, __global const float *f,
                       __global const float *mu, __global const float *ex2, __global const int *ids,
                       const int n, const int K, __global REAL *out)
{
    int c = get_global_id(0), k = get_global_id(1);
    int W = n / WIN;
    int e = ids[(size_t)c * K + k];
    REAL c1 = cc[2 * c], c2 = cc[2 * c + 1];
    out[(size_t)c * K + k] = pair_ssim(x + (size_t)c * n, mux + (size_t)c * W, ex2x + (size_t)c * W, c1, c2,
                                       rl + (size_t)e * n, f[e], mu + (size_t)e * W, ex2 + (size_t)e * W, W);
}

// out (C, stop): squared L2 distance of mean-one vectors, as |x|^2 + |y|^2 - 2 x.y.
__kernel void l2_all(__global const float *x, __global const REAL *nx, __global const float *rl,
                     __global const float *f, __global const float *nrm2, const int n, const int stop,
                     __global REAL *out)
{
    int c = get_global_id(0), e = get_global_id(1);
    if (e >= stop) return;
    __global const float *xc = x + (size_t)c * n;
    __global const float *re = rl + (size_t)e * n;
    float fe = f[e];
    float dot = 0.0f;
    for (int i = 0; i < n; ++i)
        dot += xc[i] * entry_value(re, fe, i);
    out[(size_t)c * stop + e] = (REAL)nx[c] + (REAL)nrm2[e] - 2 * (REAL)dot;
}

// out (C, stop): largest absolute chroma difference (exact in any order).
__kernel void chroma_dist(__global const float *cand, __global const float *rc, const int m, const int stop,
                          __global float *out)
{
    int c = get_global_id(0), e = get_global_id(1);
    if (e >= stop) return;
    __global const float *a = cand + (size_t)c * m;
    __global const float *b = rc + (size_t)e * m;
    float d = 0.0f;
    for (int i = 0; i < m; ++i)
        d = fmax(d, fabs(a[i] - b[i]));
    out[(size_t)c * stop + e] = d;
}
