#!/usr/bin/env bash
# One short GPU call: generation speed (paper config, DDIM 50, CFG; bf16 and float32) and the
# synthetic set's build rate (0.25 h, 16 cores). Everything it prints comes back in the tail.
T0=$(date +%s); source scripts/gpu/env.sh
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
python3 benchmarks/bench_generate.py --devices cuda --lengths 10 60 180 --precision bfloat16 float32 \
    --json $OUT/bench_generate_cuda.json 2>&1 | tail -8
echo "bench done at $(elapsed)s"
( time timeout ${SYNTH_S:-300} python3 -m elgar_phys.cli synth --out $W/rate --hours ${RATE_HOURS:-0.25} \
    --seed 5 --device cuda --jobs 15 --no-progress ) > $OUT/synth_rate.log 2>&1
tail -6 $OUT/synth_rate.log; echo "clips $(ls $W/rate/clips/*.npz 2>/dev/null | wc -l)"
echo "end at $(elapsed)s"
