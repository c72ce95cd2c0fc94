// Decoding into the reconstruction caches: a new entry's reconstruction is its children's
// reconstructions, each times the entry's quantized scale for it (what the decoder computes).
// One float multiply per value, so the result is bit-identical to the numpy reference.
#pragma OPENCL FP_CONTRACT OFF

// out (d, m) = scale[j] * child_rl[idx[j], :]
__kernel void reconstruct(__global const float *child_rl, __global const int *idx,
                          __global const float *scale, const int m, __global float *out)
{
    int j = get_global_id(0), i = get_global_id(1);
    out[(size_t)j * m + i] = scale[j] * child_rl[(size_t)idx[j] * m + i];
}
