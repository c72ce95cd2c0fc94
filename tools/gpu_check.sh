#!/usr/bin/env bash
# tools/gpu_check.sh [OUT.txt]: the plugin on an NVIDIA GPU, figures into one file, in under 13 minutes.
#
#   1. checks for an NVIDIA GPU and a CUDA-capable Dr.Jit, and stops within seconds where there is none;
#   2. sets up nothing beyond the README: `make venv` (a no-op when .venv is current);
#   3. runs the plugin's tests in cuda_ad_rgb (MLVQ_TEST_VARIANTS / MLVQ_JIT_VARIANT, tests/plugin_variants.py);
#   4. runs bench/decode.py in cuda_ad_rgb beside llvm_ad_rgb (evaluations per second and gathers per eval of
#      every filter mode: exact bilinear, stochastic texels, stochastic texels+view, nearest, with their ratios
#      to the gather floors; bunny render times against diffuse, XML and load_dict scenes, warmed up until
#      stable), then bench/filter_error.py's equal-time error on a small synthesized material;
#   5. runs bench/compress.py with the OpenCL backend on the GPU if its driver exposes an OpenCL GPU device
#      (numpy beside it, a small wool material), else says so.
#
# Every step has its own time limit (they add up to about 12 minutes) and writes into OUT (default
# gpu_check-<host>-<date>.txt in the repository root).  Exit status: 0 all steps passed, 1 a step failed
# (the file says which), 2 no GPU here.  docs/plugin.md ("GPU") says what has been run and where.
set -u
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT" || exit 2
OUT=${1:-$ROOT/gpu_check-$(hostname 2>/dev/null || echo host)-$(date +%Y%m%d-%H%M%S).txt}
PY=.venv/bin/python
START=$(date +%s)
FAILED=()

say() { echo "$*" | tee -a "$OUT"; }
die() { say "gpu_check: $*"; exit 2; }

: > "$OUT" || { echo "gpu_check: cannot write $OUT" >&2; exit 2; }
say "# tools/gpu_check.sh, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(hostname 2>/dev/null), commit $(git rev-parse --short HEAD 2>/dev/null || echo '?')"

# ---------------------------------------------------------------- 1. a GPU, quickly
command -v nvidia-smi > /dev/null 2>&1 || die "no NVIDIA GPU: nvidia-smi is not installed (run this on a machine with an NVIDIA GPU and its driver)"
GPU=$(timeout 20 nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>&1) \
    || die "no NVIDIA GPU: nvidia-smi failed: $GPU"
[ -n "$GPU" ] || die "no NVIDIA GPU: nvidia-smi lists none"
say "GPU: $GPU"

# ---------------------------------------------------------------- 2. the README's set-up, nothing else
step() {  # step NAME LIMIT_S COMMAND...: run, time-box, log; remember failures
    local name=$1 limit=$2; shift 2
    local t0; t0=$(date +%s)
    say ""
    say "## $name (limit ${limit} s): $*"
    timeout --kill-after=10 "$limit" "$@" >> "$OUT" 2>&1
    local rc=$?
    say "-- $name: exit $rc after $(( $(date +%s) - t0 )) s"
    [ $rc -eq 0 ] || FAILED+=("$name (exit $rc)")
    return $rc
}

step "make venv" 240 make venv || die "the README set-up (make venv) failed; see $OUT"

# Dr.Jit must see the GPU too (a driver without CUDA, or a Mitsuba build without cuda variants, is no GPU here).
CUDA_OK=$(timeout 120 $PY -c "
import mitsuba as mi, drjit as dr
ok = 'cuda_ad_rgb' in mi.variants() and dr.has_backend(dr.JitBackend.CUDA)
print('yes' if ok else 'no', mi.__version__, dr.__version__)" 2>&1 | tail -1)
say "Dr.Jit CUDA backend: $CUDA_OK"
case "$CUDA_OK" in yes*) ;; *) die "no CUDA backend in Dr.Jit/Mitsuba on this machine ($CUDA_OK)";; esac

# ---------------------------------------------------------------- 3. the plugin's tests in cuda_ad_rgb
export MLVQ_TEST_VARIANTS=cuda_ad_rgb MLVQ_JIT_VARIANT=cuda_ad_rgb
step "plugin tests, cuda_ad_rgb" 210 $PY -m pytest -q -p no:cacheprovider \
    tests/test_plugin_eval.py tests/test_plugin_filter.py tests/test_plugin_chi2.py tests/test_plugin_stochastic.py \
    tests/test_render.py \
    tests/test_regression_images.py tests/test_import_order.py
unset MLVQ_TEST_VARIANTS MLVQ_JIT_VARIANT

# ---------------------------------------------------------------- 4. decoding speed, CUDA beside LLVM
step "bench/decode.py (every filter mode), cuda_ad_rgb and llvm_ad_rgb" 150 \
    $PY bench/decode.py --variants cuda_ad_rgb,llvm_ad_rgb --n 4000000 --spp 16 --res 256 --max-rounds 6

# The stochastic modes' equal-time error in cuda_ad_rgb, on a small material made here (8 x 8 texels, 2d).
GPU_TMP=$(mktemp -d)
if timeout 120 .venv/bin/mlvq synth wool -o "$GPU_TMP/w.btfc" --texels 8 --no-progress >> "$OUT" 2>&1 \
   && timeout 60 .venv/bin/mlvq resample "$GPU_TMP/w.btfc" -o "$GPU_TMP/w-res.btfc" --no-progress >> "$OUT" 2>&1 \
   && timeout 120 .venv/bin/mlvq compress "$GPU_TMP/w-res.btfc" -o "$GPU_TMP/w.mlvq" >> "$OUT" 2>&1; then
    step "bench/filter_error.py (every filter mode), cuda_ad_rgb" 120 \
        $PY bench/filter_error.py --variant cuda_ad_rgb --btf "$GPU_TMP/w.mlvq" --texels 8 --res 128 \
        --spp 4 16 64 --ref-spp 512 --plot "$GPU_TMP/filter_equal_time.png"
else
    say "## bench/filter_error.py: skipped, the small material could not be made (see above)"
    FAILED+=("filter_error material")
fi

# ---------------------------------------------------------------- 5. the encoder's OpenCL backend on the GPU
HAS_CL_GPU=$(timeout 60 $PY -c "
import pyopencl as cl
gpus = [d.name for p in cl.get_platforms() for d in p.get_devices() if d.type & cl.device_type.GPU]
print(gpus[0] if gpus else '')" 2>/dev/null | tail -1)
if [ -n "$HAS_CL_GPU" ]; then
    say "OpenCL GPU device: $HAS_CL_GPU"
    export MLVQ_OPENCL_DEVICE=gpu
    step "bench/compress.py, OpenCL on the GPU beside numpy" 150 \
        $PY bench/compress.py --material wool --texels 4 --skip preselect,bands,sweep \
        --plot "$(mktemp -d)/rate_quality.png"
    unset MLVQ_OPENCL_DEVICE
else
    say ""
    say "## bench/compress.py: skipped, the NVIDIA driver exposes no OpenCL GPU device (pyopencl lists none)"
fi

say ""
if [ ${#FAILED[@]} -eq 0 ]; then
    say "# total $(( $(date +%s) - START )) s; every step passed"
    exit 0
fi
say "# total $(( $(date +%s) - START )) s; failed: ${FAILED[*]}"
exit 1
