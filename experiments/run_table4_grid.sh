#!/usr/bin/env bash
# Table 4 on MetaDrive (issue 26 item 5), one grid per budget, each resumable (rerun the same command):
#
#   nohup bash experiments/run_table4_grid.sh OUTDIR [JOBS] > LOG 2>&1 &
#
# - the 20,000-step grid, 3 seeds, the danger-judging expert-medium participant, 20 held-out test maps:
#   agsa, agsa-selective, pvp (its authors' settings), rlif, failure-prediction, ensemble-dagger, bcva;
# - pvp and rlif again with the pvp-fakehuman participant (PVP's own simulated human, judgement pvp-reference);
# - the same in PVP's own environment (study_protocols/metadrive_pvp.toml: its termination rule, 1,500-step
#   episodes, test traffic 0.06), and AGSA there with PVP's simulated human (the peer's setup, where PVP learns);
# - bc on 30,000 participant-driven steps (the paper's human involvement for BC);
# - gail at 100,000 env steps, one seed (the paper ran 2M; 100K is what one core gives in about a session).
# JOBS cells at a time (default 1: one core; the other runs a long MuJoCo run). Tables: each OUTDIR/NAME/table.md,
# combined by experiments/combine_grids.py. Publish each finished cell's small files as it ends (a machine may not come
# back): experiments/publish_grid.py OUTDIR docs/results/table4-grid --except-in docs/results/table4-pvp-ref/cells.
set -u
OUT=${1:?output folder}
JOBS=${2:-1}
cd "$(dirname "$0")/.."
COMMON=(--protocol study_protocols/benchmark.toml --test-episodes 20 --eval-every 2500 --eval-episodes 5
        --checkpoint-every 2500 --jobs "$JOBS" --no-progress)
run() { echo "$(date -u +%H:%M:%S) grid $1 at $(git rev-parse --short HEAD)"; shift; .venv/bin/python main.py benchmark "$@"; }
run main "${COMMON[@]}" --conditions agsa,agsa-selective,pvp,rlif,failure-prediction,ensemble-dagger,bcva \
    --profiles expert-medium --seeds 0,1,2 --env-steps 20000 --out "$OUT/table4-20k"
run fakehuman "${COMMON[@]}" --conditions pvp,rlif --profiles pvp-fakehuman --seeds 0,1,2 --env-steps 20000 \
    --out "$OUT/table4-fakehuman"
run pvp-env "${COMMON[@]/benchmark.toml/metadrive_pvp.toml}" --conditions pvp,rlif --profiles pvp-fakehuman \
    --seeds 0,1,2 --env-steps 20000 --out "$OUT/pvp-env-fakehuman"
run agsa-pvp-env "${COMMON[@]/benchmark.toml/metadrive_pvp.toml}" --conditions agsa,agsa-selective \
    --profiles pvp-fakehuman --seeds 0,1,2 --env-steps 20000 --out "$OUT/agsa-pvp-env-fakehuman"
run bc "${COMMON[@]}" --conditions bc --profiles expert-medium --seeds 0,1,2 --env-steps 30000 --out "$OUT/table4-bc"
run gail "${COMMON[@]}" --conditions gail --profiles expert-medium --seeds 0 --env-steps 100000 --eval-every 10000 \
    --out "$OUT/table4-gail"
echo "$(date -u +%H:%M:%S) all grids done"
