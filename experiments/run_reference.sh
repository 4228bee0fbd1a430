#!/usr/bin/env bash
# A MuJoCo task in RLIF's reference protocol (study_protocols/ENV_rlif.toml; issues 22 and 27), one run at a time:
#
#   nohup bash experiments/run_reference.sh ENV STEPS SEED LEVEL "COND1 COND2 ..." OUTDIR > LOG 2>&1 &
#
# ENV is hopper, walker2d or halfcheetah. Each run is `main.py simulate` with the participant ENV-LEVEL-rlif, checkpointed
# every 5,000 env steps (at the next episode end), the learner alone evaluated as the reference does
# (deterministic, every 10,000 env steps, here on 10 test episodes) and at the end on 50. A finished run
# (metrics.json) is skipped; an interrupted one resumes from its checkpoint with the same command.
# SETS="learner.critic_precision=bfloat16 ..." passes each item as --set (it beats the condition's settings) and
# TAG=bf16 names such runs OUTDIR/ENV-ref-LEVEL-COND-TAG-sSEED, so they never resume or overwrite the plain ones.
# PARTICIPANT=hopper-medium replaces the reference participant ENV-LEVEL-rlif (issue 22's item-1 ablation: the
# paper text's judge); it too needs a TAG.
set -u
SETS=${SETS:-}
TAG=${TAG:-}
PARTICIPANT=${PARTICIPANT:-}
if { [ -n "$SETS" ] || [ -n "$PARTICIPANT" ]; } && [ -z "$TAG" ]; then
  echo "SETS and PARTICIPANT need a TAG (the runs' folder names)" >&2; exit 2
fi
ENV=${1:?hopper, walker2d or halfcheetah}
STEPS=${2:-100000}
SEED=${3:-0}
LEVEL=${4:-medium}
CONDS=${5:-"rlif agsa"}
OUTDIR=${6:-runs}
cd "$(dirname "$0")/.."
PROTOCOL=study_protocols/${ENV}_rlif.toml
[ -f "$PROTOCOL" ] || { echo "no protocol $PROTOCOL" >&2; exit 2; }
for COND in $CONDS; do
  OUT=$OUTDIR/$ENV-ref-$LEVEL-$COND${TAG:+-$TAG}-s$SEED
  if [ -f "$OUT/metrics.json" ]; then echo "done already: $OUT"; continue; fi
  RESUME=()
  if [ -f "$OUT/checkpoint.pt" ]; then RESUME=(--resume "$OUT/checkpoint.pt"); fi
  SET_ARGS=()
  for ITEM in $SETS; do SET_ARGS+=(--set "$ITEM"); done
  echo "$(date -u +%H:%M:%S) start $OUT at $(git rev-parse --short HEAD)"
  .venv/bin/python main.py simulate --protocol "$PROTOCOL" --condition "$COND" \
    --participant "${PARTICIPANT:-$ENV-$LEVEL-rlif}" --env-steps "$STEPS" --seed "$SEED" --out "$OUT" --db none --no-progress \
    --eval-every 10000 --eval-episodes 10 --test-episodes 50 --checkpoint-every 5000 "${SET_ARGS[@]}" "${RESUME[@]}"
  echo "$(date -u +%H:%M:%S) end $OUT (exit $?)"
done
