#!/usr/bin/env bash
# The exact recipe behind the shipped model: build the synthetic dataset, train, export.
#
#   scripts/train_default.sh short-data  # the 2-h set of stage 1 (GPU performer, seed 0)
#   scripts/train_default.sh short       # Table 1: the three loss sets, 4000 steps, side by side
#                                        # on one GPU -> runs/short_{no_icl,hicl,hicl_bicl}
#   scripts/train_default.sh stage1      # HICL + BICL, 20015 steps on it -> runs/stage1
#   scripts/train_default.sh polarity-data  # the 2.5-h set of stages 2 and 3 (seed 3)
#   scripts/train_default.sh stage2      # 2670 steps on the polarity set from stage 1's weights
#   scripts/train_default.sh stage3      # a 12000-step schedule on the polarity set from stage
#                                        # 2's weights -> runs/stage3
#   scripts/train_default.sh hover20-data  # the 1.25-h set of stage 4 (seed 4, 20-mm finger hover)
#   scripts/train_default.sh stage4      # 3400 steps on the hover20 set from stage 3's weights
#   scripts/train_default.sh stage5-data # the 1-h set of stage 5 (seed 5, 20-mm hover, grid SDF)
#   scripts/train_default.sh stage5      # 3000 steps on the stage-5 set from stage 4's weights,
#                                        # hand weight 8
#   scripts/train_default.sh stage6-data # the 1-h set of stage 6 (seed 8, 20-mm hover, grid SDF)
#   scripts/train_default.sh stage6      # 7000 steps on the stage-6 set from stage 5's weights,
#                                        # hand weight 8, bow weight 2
#   scripts/train_default.sh stage7-data # the 2-h set of stage 7 (seed 10, 20-mm hover, grid SDF)
#   scripts/train_default.sh shipped     # stage 7 (shipped before stage 8): 12000 steps on the
#                                        # stage-7 set from stage 6's weights, hand weight 8,
#                                        # bow weight 2, exported into the package
#   scripts/train_default.sh mixed-data  # the 1.5-h set of the mixed-voice runs (seed 13), its
#                                        # training-font variants rendered here, merged there
#   scripts/train_default.sh mixed       # three 3800-step runs from stage 7's weights, side by
#                                        # side: own voices + penetration losses (plain_p8),
#                                        # mixed voices + penetration losses (mix_p8), mixed
#                                        # voices alone (mix) -> runs/mixed_*; mix_p8 is stage
#                                        # 8, the shipped model, exported into the package
#   scripts/train_default.sh data        # synthetic dataset into $DATA (GPU performer)
#   scripts/train_default.sh default     # compact on the full schedule (90k steps) -> runs/default
#   scripts/train_default.sh export      # runs/$RUN/final (RUN=default) -> elgar_phys/data/default_model
#   scripts/train_default.sh paper       # ELGAR-size model (8 blocks, width 512) -> runs/paper
#   scripts/train_default.sh ablations   # no_icl / hicl / hicl_bicl at the paper size
#   scripts/train_default.sh cpu-data    # the 10-minute set of the CPU fallback (seed 1)
#   scripts/train_default.sh cpu         # the CPU fallback (the model shipped before) -> runs/cpu
#
# The sets of stages 1-3 (short-data, polarity-data) were built by commit 44f5970: since then
# the plan moves the left hand through rests over 0.2 s rather than in one frame, and the
# performer's default finger hover is 20 mm (their lines pin 13). To rebuild them exactly, run
# those lines from a checkout of 44f5970. Stage 4's set (hover20-data) was built by this
# code's performer with the grid SDF, as every GPU build is; so were those of stages 5-7.
#
# Every training command resumes exactly from its run folder's latest checkpoint when run
# again, so a run can be split over several sessions: STOP_AT=<step> or TIME_LIMIT=<seconds>
# ends a session with a checkpoint (so does SIGTERM), then run the same line again.
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=${BIN:-.venv/bin}
DATA=${DATA:-data/synth}
HOURS=${HOURS:-10}               # dataset length; 10 h = ~36k training windows (1-s hop)
SEED=${SEED:-0}
CPU_DATA=${CPU_DATA:-data/synth10}  # the CPU fallback's 10-minute set
SHORT_DATA=${SHORT_DATA:-data/synth2h}  # stage 1's 2-hour set
POLARITY_DATA=${POLARITY_DATA:-data/synth2h5}  # stage 2's 2.5-hour set
HOVER20_DATA=${HOVER20_DATA:-data/synth1h25_hover20}  # stage 4's 1.25-hour set
STAGE5_DATA=${STAGE5_DATA:-data/synth1h_stage5}  # stage 5's 1-hour set
STAGE1=${STAGE1:-runs/stage1/final}  # stage 1's export (see "stage1")
STAGE2=${STAGE2:-runs/stage2/final}  # stage 2's export (see "stage2")
STAGE3=${STAGE3:-runs/stage3/final}  # stage 3's export (see "stage3")
STAGE4=${STAGE4:-runs/stage4/final}  # stage 4's export (see "stage4")
STAGE5=${STAGE5:-runs/stage5/final}  # stage 5's export (see "stage5")
STAGE6_DATA=${STAGE6_DATA:-data/synth1h_stage6}  # stage 6's 1-hour set
STAGE6=${STAGE6:-runs/stage6/final}  # stage 6's export (see "stage6")
STAGE7_DATA=${STAGE7_DATA:-data/synth2h_stage7}  # stage 7's 2-hour set
STAGE7=${STAGE7:-runs/shipped/checkpoints/step_0012000}  # stage 7's last checkpoint ("shipped")
MIXED_DATA=${MIXED_DATA:-data/synth1h5_mixed}    # the mixed-voice runs' 1.5-hour set
MIXED_VARIANTS=${MIXED_VARIANTS:-data/variants13}  # its training-font variants
STEPS=${STEPS:-90000}            # ELGAR: 90k steps at batch 64
BATCH=${BATCH:-64}               # global batch, split over the GPUs (must divide by NGPU)
NGPU=${NGPU:-$( (nvidia-smi -L 2>/dev/null || true) | wc -l)}
WORKERS=${WORKERS:-4}            # data loader workers per GPU
DEVICE=${DEVICE:-cuda}
STOP=${STOP_AT:+--stop-at $STOP_AT}
LIMIT=${TIME_LIMIT:+--time-limit $TIME_LIMIT}   # seconds; the process ends with a checkpoint

train() {  # train RUN CONFIG ABLATION
    if [ "${NGPU}" -lt 1 ]; then
        echo "no GPU found (NGPU=0)" >&2
        exit 1
    fi
    "$BIN/torchrun" --standalone --nproc_per_node="$NGPU" -m elgar_phys.cli train \
        --data "$DATA" --out "runs/$1" --config "$2" --ablation "$3" \
        --batch-size "$BATCH" --steps "$STEPS" --lr 2e-4 --betas 0.9 0.99 \
        --weight-decay 0.01 --warmup-steps 1000 --min-lr-ratio 0.1 --grad-clip 1.0 \
        --ema-decay 0.9999 --checkpoint-every 2000 --keep-checkpoints 3 --val-every 5000 \
        --log-every 50 --seed "$SEED" --num-workers "$WORKERS" --device "$DEVICE" $STOP $LIMIT
}

short_train() {  # ABLATION OUT STEPS [ARGS]: compact (width 192), batch 64, on one GPU
    "$BIN/elgar-phys" train --data "${TRAIN_DATA:-$SHORT_DATA}" --out "$2" \
        --config compact --ablation "$1" --batch-size 64 --steps "$3" --lr "${LR:-4e-4}" \
        --warmup-steps 300 --ema-decay 0.999 --checkpoint-every 500 --keep-checkpoints 2 \
        --val-every 1000000 --log-every 25 --num-workers 4 --device "$DEVICE" --seed 0 \
        "${@:4}" $STOP $LIMIT
}

gpu_set() {  # OUT HOURS SEED [ARGS]: a set built on one GPU with 15 jobs, 80 clips per solve
    "$BIN/elgar-phys" synth --out "$1" --hours "$2" --seed "$3" --device cuda \
        --jobs 15 --batch-frames 72000 --clip-seconds 30 "${@:4}"
}

case "${1:-}" in
    short-data)
        # 240 clips of 30 s; 290 s on one H200 with 16 cores, 80 clips per solve (the solve
        # is bound by kernel launches: 14 clips took 45 s, 80 clips 86 s).
        gpu_set "$SHORT_DATA" 2 0 --hover-mm 13
        ;;
    short)
        for ablation in no_icl hicl hicl_bicl; do
            short_train "$ablation" "runs/short_$ablation" 4000 &
        done
        wait  # about 8 minutes on one H200
        ;;
    stage1)
        # One run alone, 20015 steps: the schedule scripts/gpu/step.sh's probe sized for 900 s
        # of training on one H200 (about 1500-2000 samples/s). It ran as three calls of at most
        # 10 minutes, each resuming from the last checkpoint (TIME_LIMIT=seconds per call).
        # It was the shipped model of commit 658ac4b, trained on features version 1 (no
        # polarity columns), which this code no longer builds sets of; its weights:
        #   mkdir -p runs/stage1/final && for f in config.json ema.safetensors; do
        #     git show 658ac4b:elgar_phys/data/default_model/$f > runs/stage1/final/$f; done
        short_train hicl_bicl runs/stage1 20015
        ;;
    polarity-data)
        # 300 clips of 30 s with the bow-following polarity in both voices; 397 s on one H200,
        # about 560 s on one H100 (stage 3's copy, built there again: the same manifest).
        gpu_set "$POLARITY_DATA" 2.5 3 --hover-mm 13
        ;;
    stage2)
        # Stage 1's weights with two zero input columns for the polarity (train --init-from),
        # AdamW at 3e-4 on an 18000-step cosine schedule, ended at step 2670 (the machine was
        # taken back after the first 10-minute call), exported from that checkpoint. It was
        # the shipped model of commit 0adc42f.
        TRAIN_DATA=$POLARITY_DATA LR=3e-4 STOP="--stop-at 2670" \
            short_train hicl_bicl runs/stage2 18000 --init-from "$STAGE1"
        "$BIN/elgar-phys" checkpoint export runs/stage2/checkpoints/step_0002670 \
            "$STAGE2"
        ;;
    stage3)
        # Stage 2's weights, AdamW at 3e-4 with 300 warmup steps on a 12000-step cosine to
        # 3e-5, on one H100: 5170 steps in the rest of the call that finished the set, the
        # other 6830 in the next call, resumed from the last checkpoint (about 17 steps/s).
        # It was the shipped model of commit c56a03b; its weights:
        #   mkdir -p runs/stage3/final && for f in config.json ema.safetensors; do
        #     git show c56a03b:elgar_phys/data/default_model/$f > runs/stage3/final/$f; done
        TRAIN_DATA=$POLARITY_DATA LR=3e-4 \
            short_train hicl_bicl runs/stage3 12000 --init-from "$STAGE2"
        ;;
    hover20-data)
        # 150 clips of 30 s, both voices, the higher fingers 20 mm over the string; 231 s on
        # one H200 (two solves of 80 and 70 clips).
        gpu_set "$HOVER20_DATA" 1.25 4 --hover-mm 20
        ;;
    stage4)
        # Stage 3's weights, AdamW at 3e-4 with 300 warmup steps on a 3400-step cosine to
        # 3e-5, on one H200 in the rest of the call that built the set (256 s, about 990
        # samples/s). It was the shipped model of commit a4a651e; its weights:
        #   mkdir -p runs/stage4/final && for f in config.json ema.safetensors; do
        #     git show a4a651e:elgar_phys/data/default_model/$f > runs/stage4/final/$f; done
        TRAIN_DATA=$HOVER20_DATA LR=3e-4 \
            short_train hicl_bicl runs/stage4 3400 --init-from "$STAGE3"
        ;;
    stage5-data)
        # 120 clips of 30 s, both voices, 20-mm hover; 196 s on one H200 (solves of 80 and
        # 40 clips).
        gpu_set "$STAGE5_DATA" 1 5
        ;;
    stage5)
        # Stage 4's weights, HICL weighted 8 rather than 1, AdamW at 3e-4 with 300 warmup
        # steps on a 3000-step cosine to 3e-5, on one H200 in the rest of the call that built
        # the set (about 160 s, 1500 samples/s). It was the shipped model of commit 6233868;
        # its weights:
        #   mkdir -p runs/stage5/final && for f in config.json ema.safetensors; do
        #     git show 6233868:elgar_phys/data/default_model/$f > runs/stage5/final/$f; done
        TRAIN_DATA=$STAGE5_DATA LR=3e-4 \
            short_train hicl_bicl runs/stage5 3000 --init-from "$STAGE4" --w-hand 8
        ;;
    stage6-data)
        # 120 clips of 30 s, both voices, 20-mm hover; 207 s on one H100 (solves of 80 and
        # 40 clips). Its manifest's sha256 begins 008f0759.
        gpu_set "$STAGE6_DATA" 1 8
        ;;
    stage6)
        # Stage 5's weights, HICL weighted 8 and BICL 2, AdamW at 3e-4 with 300 warmup steps
        # on a 7000-step cosine to 3e-5, on one H100 beside a BICL-4 twin (about 500 s,
        # 1220 samples/s each). It was the shipped model of commit aa74751; its weights:
        #   mkdir -p runs/stage6/final && for f in config.json ema.safetensors; do
        #     git show aa74751:elgar_phys/data/default_model/$f > runs/stage6/final/$f; done
        TRAIN_DATA=$STAGE6_DATA LR=3e-4 \
            short_train hicl_bicl runs/stage6 7000 --init-from "$STAGE5" --w-hand 8 --w-bow 2
        ;;
    stage7-data)
        # 240 clips of 30 s, both voices, 20-mm hover; 372 s on one H200 (three solves of 80
        # clips). Its manifest's sha256 begins a56723b5.
        gpu_set "$STAGE7_DATA" 2 10
        ;;
    shipped)
        # Stage 6's weights, HICL weighted 8 and BICL 2, AdamW at 3e-4 with 300 warmup steps
        # on a 12000-step cosine to 3e-5, alone on one H200 over two calls (7230 steps, then
        # the other 4770 resumed from the last checkpoint; about 14 steps/s, 900 samples/s).
        TRAIN_DATA=$STAGE7_DATA LR=3e-4 \
            short_train hicl_bicl runs/shipped 12000 --init-from "$STAGE6" --w-hand 8 --w-bow 2
        rm -rf elgar_phys/data/default_model
        "$BIN/elgar-phys" checkpoint export runs/shipped/checkpoints/step_0012000 \
            elgar_phys/data/default_model
        ;;
    mixed-data)
        # The variants need FluidSynth and the training fonts (render them where those are and
        # carry the folder); the set needs the GPU performer (180 clips, 380 s on one H100).
        "$BIN/python" experiments/render_voice_variants.py render --seed 13 --hours 1.5 \
            --out "$MIXED_VARIANTS" --jobs 2 --voices sf:timgm6mb sf:csound_gm sf:opl3
        gpu_set "$MIXED_DATA" 1.5 13
        "$BIN/python" experiments/render_voice_variants.py merge --data "$MIXED_DATA" \
            --variants "$MIXED_VARIANTS"
        ;;
    mixed)
        # Stage 7's weights (the package's model when these ran), AdamW at 3e-4 on a 3800-step cosine,
        # hand weight 8, bow weight 2, the three side by side on one H100 over three calls of
        # scripts/gpu/step.sh (ABL="hicl_bicl:8:2:plain:8 hicl_bicl:8:2:mix:8
        # hicl_bicl:8:2:mix"). "Mixed": each window's own voice twice beside its one
        # training-font variant, half of all windows augmented.
        AUG="--aug-timbre-dropout 0.3 --aug-gain-db 12 --aug-tilt-db 12 --aug-eq-db 6"
        AUG="$AUG --aug-noise-floor-prob 0.3 --aug-share 0.5"
        MIX="--voice-variants --own-voice-repeats 2 $AUG"
        INIT="--init-from $STAGE7 --w-hand 8 --w-bow 2"
        TRAIN_DATA=$MIXED_DATA LR=3e-4 short_train hicl_bicl runs/mixed_plain_p8 3800 \
            $INIT --w-penetration 8 &
        TRAIN_DATA=$MIXED_DATA LR=3e-4 short_train hicl_bicl runs/mixed_mix_p8 3800 \
            $INIT --w-penetration 8 $MIX &
        TRAIN_DATA=$MIXED_DATA LR=3e-4 short_train hicl_bicl runs/mixed_mix 3800 $INIT $MIX &
        wait
        rm -rf elgar_phys/data/default_model
        "$BIN/elgar-phys" checkpoint export runs/mixed_mix_p8/checkpoints/step_0003800 \
            elgar_phys/data/default_model
        ;;
    data)
        "$BIN/elgar-phys" synth --out "$DATA" --hours "$HOURS" --seed "$SEED" --device cuda \
            --jobs "$(( $(nproc) - 1 ))"
        ;;
    default)
        train default compact hicl_bicl
        ;;
    cpu-data)
        "$BIN/elgar-phys" synth --out "$CPU_DATA" --hours 0.1667 --seed 1 --jobs 2
        ;;
    cpu)
        # Where no GPU machine could be had: one thread, 3-4 s a step on a 2-core machine.
        # The shipped model: 1610 steps of an 1800-step schedule (that run was ended there by
        # SIGTERM), then resumed with the schedule stretched to 3400 steps (the learning rate
        # jumps to that schedule's value at step 1610, 2.9e-4) and run to its end.
        cpu_train() {
            OMP_NUM_THREADS=1 "$BIN/elgar-phys" train --data "$CPU_DATA" \
                --out runs/cpu --config compact256 --ablation hicl_bicl --batch-size 16 \
                --lr 5e-4 --warmup-steps 60 --ema-decay 0.995 --checkpoint-every 50 \
                --keep-checkpoints 2 --val-every 100000 --log-every 20 --num-workers 0 \
                --device cpu --seed 0 "$@" $LIMIT
        }
        cpu_train --steps 1800 --stop-at 1610
        cpu_train --steps 3400
        ;;
    export)
        # runs/$RUN/final is written when the run reaches its last step: EMA weights in
        # float16 plus config.json (stats, feature spec, data manifest hash).
        rm -rf elgar_phys/data/default_model
        cp -r "runs/${RUN:-default}/final" elgar_phys/data/default_model
        du -sh elgar_phys/data/default_model
        ;;
    paper)
        train paper paper hicl_bicl
        ;;
    ablations)
        for ablation in no_icl hicl; do
            train "paper_$ablation" paper "$ablation"
        done
        train paper paper hicl_bicl  # the full loss set is the paper run itself
        ;;
    *)
        awk 'NR > 3 && /^#$/ {exit} NR > 1' "$0"  # the list of targets above
        exit 2
        ;;
esac
