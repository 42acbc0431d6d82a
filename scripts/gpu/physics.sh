#!/usr/bin/env bash
# The check and the refinement on CUDA: the GPU tests, then the figures of docs/gpu.md. Runs in
# the call that carries warp's last part (scripts/gpu/prepare.sh; the two calls before it carry
# the others, back to back on one warm machine) or any later call on that machine.
#   STEPS   what runs, in this order (default: tests check refine kernels): tests
#           (tests/test_gpu.py), check (bench_check on cuda), refine (bench_refine, 30 s on
#           cuda), kernels (tests/test_kernels.py, warp's default device: cuda), cpucheck
#           (bench_check on this machine's CPU), cpurefine, generate (bench_generate on cuda,
#           cold and warm)
#   END     seconds into the call by which every step must be done (default 560)
# Logs go to $OUT (they come back with the call's files), one per step.
T0=$(date +%s); export ELGAR_PHYS_CACHE=${ELGAR_PHYS_CACHE:-/root/elgar-cache}
source scripts/gpu/env.sh
mkdir -p $ELGAR_PHYS_CACHE $W/spd
[ -d .gpu/cache ] && cp -ru .gpu/cache/. $ELGAR_PHYS_CACHE/  # the check's f0 of the demo
[ -d .gpu/spd ] && cp -u .gpu/spd/* $W/spd/  # the real sample bench_check tiles on the CPU side
python3 -c "import warp, mujoco, trimesh" || exit 1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $OUT/device.txt
lscpu | grep -m1 "Model name" | tee -a $OUT/device.txt
END=${END:-560}
step() {  # name limit command...: run with the time that is left, its output kept in $OUT
  local name=$1 limit=$2 left; shift 2
  left=$(( END - $(elapsed) )); [ $left -lt $limit ] && limit=$left
  if [ $limit -lt 20 ]; then echo "== $name: skipped, $left s left"; return; fi
  echo "== $name (at most $limit s, at $(elapsed) s)"
  timeout -k 10 $limit "$@" > $OUT/$name.log 2>&1; echo "== $name rc=$? at $(elapsed) s"
  tail -${TAIL:-14} $OUT/$name.log
}
# The shared real sample where it was brought along (it stays outside the checkout), else the
# benchmark's own default motion.
SPD=""; [ -f $W/spd/cello01_smplx.npz ] && \
  SPD="--motion $W/spd/cello01_smplx.npz --bow $W/spd/cello01_bow_contact_instrument_frame.npz"
for s in ${STEPS:-tests check refine kernels}; do
  case $s in
    tests) TAIL=8 step test_gpu 300 python3 -m pytest -q -p no:cacheprovider -rs \
             tests/test_gpu.py ;;
    kernels) TAIL=8 step test_kernels 200 python3 -m pytest -q -p no:cacheprovider -rs \
               tests/test_kernels.py ;;
    check) step bench_check_cuda 200 python3 benchmarks/bench_check.py --device cuda \
             --trimesh-frames 0 $SPD ;;
    refine) step bench_refine_cuda 200 python3 benchmarks/bench_refine.py --seconds 30 \
              --device cuda --budget 300 ;;
    cpucheck) step bench_check_cpu 200 python3 benchmarks/bench_check.py --device cpu \
                --trimesh-frames 0 --repeats 1 $SPD ;;
    cpurefine) step bench_refine_cpu 200 python3 benchmarks/bench_refine.py --seconds 30 \
                 --device cpu --budget 300 ;;
    generate)
      step bench_generate_cold 240 python3 benchmarks/bench_generate.py --devices cuda \
        --lengths 10 60 180 --json $OUT/bench_generate_cold.json
      step bench_generate_warm 240 python3 benchmarks/bench_generate.py --devices cuda \
        --lengths 10 60 180 --warm --json $OUT/bench_generate_warm.json ;;
  esac
done
echo "end at $(elapsed) s"
