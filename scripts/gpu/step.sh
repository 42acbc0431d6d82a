#!/usr/bin/env bash
# One GPU call: finish (or resume) the 2-h synthetic set -> (first time: a 3-run throughput
# probe that sets the schedule's length) -> train the three ablations side by side until END
# seconds into the call -> export their EMA weights and the logs into $OUT.
# Env: END, SYNTH_END, TRAIN_S (training seconds planned over all calls), ABL, BATCH, STEPS (skip the
# probe), BENCH=1 (BENCH_ARGS, e.g. --warm), BATCH_FRAMES, PROBE_S,
# GPU_TESTS=1 (GPU_TEST_FILES), INIT=CHECKPOINT (a new run starts from its weights, e.g.
# elgar_phys/data/default_model), SEED (the synthetic set's seed), LR, HOVER_MM (the
# performer's finger hover; 13 for the sets of stages 1-3), W_HAND (the HICL weight; an ABL entry
# LOSSES:W, e.g. "hicl_bicl:4 hicl_bicl:8", gives one run its own, in runs/LOSSES_wW;
# LOSSES:W:WB also sets the BICL weight, in runs/LOSSES_wW_bWB; LOSSES:W:WB:MODE trains on the
# set's voice variants (MODE var), with feature augmentation (aug) or both (varaug), or the
# variants beside each window's own voice heard twice, half the windows augmented (mix), in
# runs/..._MODE; LOSSES:W:WB:MODE:PEN adds the penetration losses of x̂0 at weight PEN, in
# runs/..._pPEN), COMPILE=1 (train --compile), VARIANTS=FOLDER (voice variants rendered for
# this seed by experiments/render_voice_variants.py, merged into the set once it is built).
T0=$(date +%s); source scripts/gpu/env.sh
END=${END:-560}; DEVICE=${DEVICE:-cuda}; HOURS=${HOURS:-2}; DATA=$W/synth; B=${BATCH:-64}
ABL=${ABL:-"no_icl hicl hicl_bicl"}  # which loss sets to train side by side
if [ "${BENCH:-0}" = 1 ]; then  # the bench compares graph replay on/off and runs the GPU tests
  GPU_TESTS=${GPU_TESTS:-1}; BENCH_S=$(( ${BENCH_S:-0} > 150 ? ${BENCH_S:-0} : 150 ))
fi
run_name() {  # LOSSES[:W[:WB[:MODE[:PEN]]]] -> LOSSES[_wW[_bWB[_MODE[_pPEN]]]]
  local losses w wb mode pen; IFS=: read -r losses w wb mode pen <<< "$1"
  echo $losses${w:+_w$w}${wb:+_b$wb}${mode:+_$mode}${pen:+_p$pen}
}
AUG_ARGS="--aug-timbre-dropout 0.3 --aug-gain-db 12 --aug-tilt-db 12 --aug-eq-db 6 --aug-noise-floor-prob 0.3"
mode_args() {  # MODE -> the training flags it stands for
  case "$1" in
    var) echo --voice-variants ;; aug) echo $AUG_ARGS ;; varaug) echo --voice-variants $AUG_ARGS ;;
    mix) echo --voice-variants --own-voice-repeats 2 $AUG_ARGS --aug-share 0.5 ;;
    plain|"") ;;
  esac
}
train_one() {  # ablation[:w_hand[:w_bow[:mode[:w_penetration]]]] out seconds steps
  local losses w wb mode pen; IFS=: read -r losses w wb mode pen <<< "$1"; w=${w:-$W_HAND}
  python3 -m elgar_phys.cli train --data $DATA --out $2 --config compact --ablation $losses \
    --batch-size $B --steps $4 --lr ${LR:-4e-4} --warmup-steps 300 --ema-decay 0.999 \
    --checkpoint-every 500 --keep-checkpoints 2 --val-every 1000000 --log-every 25 \
    --num-workers 4 --device $DEVICE --seed 0 --time-limit $3 --no-progress \
    ${INIT:+--init-from $INIT} ${w:+--w-hand $w} ${wb:+--w-bow $wb} ${COMPILE:+--compile} \
    ${pen:+--w-penetration $pen} \
    $(mode_args "$mode")
}
left=$(( ${SYNTH_END:-$((END - 60))} - $(elapsed) ))
if [ $left -gt 20 ]; then
  timeout -s INT -k 20 $left python3 -m elgar_phys.cli synth --out $DATA --hours $HOURS --seed ${SEED:-0} \
      --device $DEVICE --jobs ${JOBS:-15} --batch-frames ${BATCH_FRAMES:-12000} \
      --clip-seconds ${CLIP_S:-30} ${ITER:+--iterations $ITER} ${HOVER_MM:+--hover-mm $HOVER_MM} --no-progress >> $W/synth.log 2>&1
  rc=$?; echo "synth rc=$rc at $(elapsed)s"; tail -2 $W/synth.log
  if [ $rc != 0 ] && [ "${PARTIAL_OK:-0}" = 1 ]; then  # train on the clips finished so far
    python3 -c "from elgar_phys.synth.dataset import BuildConfig, PerformerConfig as P, write_manifest as w; from pathlib import Path; h=float('${HOVER_MM:-0}') / 1e3 or P().hover_m; print(w(Path('$DATA'), BuildConfig(hours=$HOURS, seed=${SEED:-0}, clip_seconds=${CLIP_S:-30}, performer=P(hover_m=h))))"
  fi
fi
echo "clips: $(ls $DATA/clips/*.npz 2>/dev/null | wc -l)"
if [ -n "${VARIANTS:-}" ] && [ -f $DATA/manifest.json ] && ! grep -q variant_voices $DATA/manifest.json; then
  python3 experiments/render_voice_variants.py merge --data $DATA --variants $VARIANTS \
    && echo "variants merged from $VARIANTS at $(elapsed)s"
fi
[ -n "${STEPS:-}" ] && [ ! -f $W/steps ] && echo $STEPS > $W/steps
if [ -f $DATA/manifest.json ] && [ ! -f $W/steps ]; then
  for ab in $ABL; do n=$(run_name $ab); train_one $ab $W/probe_$n ${PROBE_S:-40} 100000 > $W/probe_$n.log 2>&1 & done
  wait; tail -2 $W/probe_hicl_bicl.log
  python3 - > $W/steps <<'PY'
import json, os
from elgar_phys.model.train import wall_steps_per_s
rows = [json.loads(x) for x in open(os.environ["W"] + "/probe_hicl_bicl/log.jsonl") if x.strip()]
rows = [x for x in rows if x.get("split") == "train"]
steps_per_s = wall_steps_per_s(rows[-1], int(os.environ.get("BATCH", "64"))) if rows else 3.0
print(max(1000, int(steps_per_s * float(os.environ.get("TRAIN_S", "800")))))
PY
  echo "probe: $(tail -1 $W/probe_hicl_bicl/log.jsonl | cut -c1-200); STEPS=$(cat $W/steps) at $(elapsed)s"
fi
if [ -f $W/steps ]; then
  left=$(( END - ${PACK_S:-40} - ${BENCH_S:-0} - $(elapsed) ))
  if [ $left -gt 30 ]; then
    for ab in $ABL; do
      n=$(run_name $ab); train_one $ab $W/runs/$n $left $(cat $W/steps) >> $W/train_$n.log 2>&1 &
    done; wait
    echo "train done at $(elapsed)s"; for ab in $ABL; do tail -1 $W/train_$(run_name $ab).log; done
  fi
fi
for ab in $ABL; do
  ab=$(run_name $ab); c=$W/runs/$ab/checkpoints; [ -d $c ] || continue
  last=$(ls -d $c/step_* | sort | tail -1)
  python3 -m elgar_phys.cli checkpoint export $last $OUT/$ab > /dev/null && echo "$ab: $last"
done
if [ "${GPU_TESTS:-0}" = 1 ]; then  # the tests that need a GPU (skipped on the CPU)
  python3 -m pytest -q -p no:cacheprovider ${GPU_TEST_FILES:-tests/test_cuda_graph.py} 2>&1 | tail -5
fi
if [ "${BENCH:-0}" = 1 ]; then
  python3 benchmarks/bench_generate.py --devices ${BENCH_DEV:-cuda} --lengths ${BENCH_LEN:-10 60 180} \
      --cuda-graphs ${BENCH_GRAPHS:-on off} ${BENCH_ARGS:-} --json $W/bench.json 2>&1 | tail -12
  for t in "" 1 4; do  # the host's share, on this host, at its default torch threads and fewer
    python3 benchmarks/bench_host.py --seconds 10 ${t:+--threads $t} 2>&1 | tail -1
  done
fi
tar czf $OUT/logs.tgz -C $W $(cd $W; ls -d *.log runs/*/log.jsonl steps bench.json 2>/dev/null)
echo "end at $(elapsed)s"
