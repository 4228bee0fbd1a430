#!/usr/bin/env bash
# Hopper in RLIF's reference protocol: experiments/run_reference.sh with ENV = hopper (the runs of
# docs/results/hopper-rlif-ref/ were started with this name; the arguments are unchanged):
#
#   nohup bash experiments/run_hopper_reference.sh STEPS SEED LEVEL "COND1 COND2 ..." OUTDIR > LOG 2>&1 &
exec bash "$(dirname "$0")/run_reference.sh" hopper "$@"
