#!/usr/bin/env bash
# One device call for issue 5 (see docs/performance.md): installs the carried wheels, then runs
# the benchmark table, the GPU-vs-CPU check sweep and the full-length sweep timings.
# Wheels (Python 3.12 on the device): pip download --no-deps --only-binary=:all:
# --python-version 3.12 --platform manylinux_2_28_x86_64 -d .whl mujoco==3.17.0
# mujoco-mjx==3.17.0 trimesh glfw pyopengl websockets; carry .whl (git-excluded).
# Usage on the device machine: bash benchmarks/gpu_run.sh STAGE...  (stages: bench, check,
# sweep512, sweep4096, variants, ab, backends). Output under $OUT (or runs/gpu when unset).
# SITE (default /tmp/site) is where the wheels of WHEELS (default .whl) are installed;
# SITE=... WHEELS= (empty) uses an installed site as it is. OLD_SITE (default SITE) is the one
# the ab stage runs .bench_old with (e.g. mujoco 3.17 against this tree's 4.1).
# Issue 18 (docs/performance.md "MuJoCo 4.1 and the Warp backend"): wheels of mujoco 4.1.0,
# mujoco-core 4.1.0, mujoco-mjx 4.1.0, trimesh and warp-lang 1.19.0 (149 MB: more than one call
# can carry, so it travels in pieces and is put together on the warm machine), then
#   SITE=/tmp/site41 OLD_SITE=/tmp/site317 bash benchmarks/gpu_run.sh backends ab
set -uo pipefail
OUT=$(realpath -m "${OUT:-runs/gpu}")
SITE=${SITE:-/tmp/site}; WHEELS=${WHEELS-.whl}; OLD_SITE=${OLD_SITE:-$SITE}
if [ -n "$WHEELS" ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target "$SITE" "$WHEELS"/*.whl || exit 1
fi
export PYTHONPATH=$SITE:$PWD PYTHONUNBUFFERED=1 MJX_MOUSE_CACHE=/tmp/jaxcache
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
mm() { python3 -m mjx_mouse.cli "$@"; }
for stage in "$@"; do
  SECONDS=0
  case $stage in
    bench) mm bench --batches 1 256 4096 16384 --duration 0.5 --cpu-batch 256 \
             --memory-check --variant-batch 4096 --out "$OUT/bench" ;;
    variants) mm bench --kinds closed replay --batches 4096 --duration 0.5 --variant-batch 4096 \
             --variant it2:iterations=2,ls_iterations=4 --variant it1:iterations=1,ls_iterations=4 \
             --variant ms4:muscle_substeps=4 --variant u4:unroll=4 --out "$OUT/variants" ;;
    ab) # before/after of a code change, same machine: .bench_old holds the previous package,
        # e.g. (here) git archive 3cbe32d mjx_mouse models | tar -x -C .bench_old (before the
        # divergence-select change); carry .bench_old. Issue 18: git archive f4e13f6 (mujoco
        # 3.17) with OLD_SITE=/tmp/site317; the "after" is the backends stage.
        (cd .bench_old && PYTHONPATH=$OLD_SITE python3 -m mjx_mouse.cli bench --kinds closed \
          --batches ${AB_BATCHES:-4096} --duration ${AB_DURATION:-0.5} --out "$OUT/before")
        [ -n "${AB_NO_AFTER:-}" ] || mm bench --kinds closed --batches ${AB_BATCHES:-4096} \
          --duration ${AB_DURATION:-0.5} --out "$OUT/after" ;;
    backends) # issue 18: the closed loop with MJX's JAX and then its Warp backend, same device
        # (two processes: a Warp failure leaves the JAX table; one process: --backend jax warp)
        mm bench --kinds closed --batches 16384 65536 --duration 0.25 --backend jax --out "$OUT/jax"
        mm bench --kinds closed --batches 16384 65536 --duration 0.25 --backend warp --out "$OUT/warp" ;;
    check) rm -rf runs/gpu_check; mm sweep benchmarks/gpu_check.toml --no-progress && cp runs/gpu_check/dataset.nc "$OUT/gpu_check.nc" ;;
    sweep512) rm -rf runs/ratio_x_learning_rate; mm sweep sweeps/ratio_x_learning_rate.toml && mm summarize runs/ratio_x_learning_rate | tail -5 ;;
    sweep4096) rm -rf runs/ratio_x_learning_rate_4096; mm sweep sweeps/ratio_x_learning_rate_4096.toml && mm summarize runs/ratio_x_learning_rate_4096 | tail -3 ;;
  esac
  echo "STAGE $stage: rc=$? wall ${SECONDS} s"
done
