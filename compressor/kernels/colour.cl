// Colour conversion: linear RGB -> luminance + chroma (btfcore/colour.py, the reference).
// Operation order mirrors the numpy code exactly and contraction is off, so both give the
// same float32 bits (tests/test_colour.py).
#pragma OPENCL FP_CONTRACT OFF

// model 0: ycbcr-ratio (BT.601 Y, chroma Cb/Y, Cr/Y); model 1: luv-ratio (CIE Y, u', v').
__kernel void rgb_to_lum_chroma(__global const float *rgb,   // (n, 3)
                                __global float *lum,         // (n,)
                                __global float *chroma,      // (n, 2)
                                const int model,
                                const float3 m0, const float3 m1, const float3 m2,  // matrix rows
                                const float2 neutral)
{
    size_t i = get_global_id(0);
    float r = fmax(rgb[3 * i + 0], 0.0f);
    float g = fmax(rgb[3 * i + 1], 0.0f);
    float b = fmax(rgb[3 * i + 2], 0.0f);
    float y, c1, c2;
    if (model == 0) {
        y = m0.x * r + m0.y * g + m0.z * b;
        float inv = (y > 0.0f) ? 1.0f / y : 0.0f;
        c1 = (b - y) * m1.x * inv;     // m1.x = 1 / 1.772
        c2 = (r - y) * m1.y * inv;     // m1.y = 1 / 1.402
    } else {
        float X = m0.x * r + m0.y * g + m0.z * b;
        y = m1.x * r + m1.y * g + m1.z * b;
        float Z = m2.x * r + m2.y * g + m2.z * b;
        float d = X + 15.0f * y + 3.0f * Z;
        int ok = (y > 0.0f) && (d > 0.0f);
        float inv = ok ? 1.0f / d : 0.0f;
        c1 = ok ? 4.0f * X * inv : neutral.x;
        c2 = ok ? 9.0f * y * inv : neutral.y;
    }
    lum[i] = y;
    chroma[2 * i + 0] = c1;
    chroma[2 * i + 1] = c2;
}
