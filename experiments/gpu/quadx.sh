#!/usr/bin/env bash
# QuadX-Waypoints on the JAX twin, the full-size GPU rows (one script; every step writes its results
# as it goes, and rerunning the same command resumes: finished sweep cells are skipped).
#   1. Figure 1's QuadX panel: 1 and 2 options x 16 seeds x 1.5M steps (configs/sweeps/figure1_quadx_waypoints.yaml)
#   2. Figure 2's QuadX panel: our PPO x 16 seeds x 1.5M steps (configs/ppo_quadx_twin.yaml, one resumable
#      `oc-jax train` in OUT/figure2/quadx_waypoints_twin_ppo)
#      (figures.py draws both with the committed single-seed PyFlyt runs beside, labelled "(PyFlyt)")
#   3. transfer: one twin-trained PPO run and one 2-option run (plain `oc-jax train`, seed 0, 1.5M
#      steps: sweep cells keep no checkpoint) evaluated in PyFlyt and on the twin, 100 episodes each,
#      beside the committed PyFlyt-trained PPO agent (the host CPU steps PyFlyt)
#   4. speed: experiments/bench/quadx.py, twin rows only (--skip-host; the host row is a CPU row)
#     bash experiments/gpu/quadx.sh [PART] [OUT]   # PART: fig1 | fig2 | transfer | bench | all (default)
#                                                  # OUT default experiments/results/figures
# Each part resumes when rerun (sweep cells and `oc-jax train --resume`), so the parts fit separate
# commands of <= 10 min. Measured: fig1 79 s on an H200; fig2 21 min on the 2-core CPU (1 env per
# seed: bound by 1.5M sequential steps, ~42k steps/s on a GPU; a cut-off call resumes). Estimated
# from the pendulum/walker GPU timings, not measured: transfer ~15 min (rerun to resume the training
# runs; the PyFlyt episodes step on the host CPU), bench ~8 min.
set -euo pipefail
cd "$(dirname "$0")/../.."
PART=${1:-all}
OUT=${2:-experiments/results/figures}
RES=experiments/results
PYF="quadx_waypoints=$RES/quadx_waypoints_1opt quadx_waypoints=$RES/quadx_waypoints_2opt"
want() { [ "$PART" = all ] || [ "$PART" = "$1" ]; }
if want fig1; then
python -m experiments.paper.figures figure1 --tasks quadx_waypoints --out "$OUT" --runs $PYF
fi
if want fig2; then  # one resumable `oc-jax train` (16 vmapped seeds, a checkpoint per chunk), so a
  # cut-off call loses at most one chunk (1 env per seed: latency-bound; 2-core CPU 21 s compile + 1185 s)
RUN="$OUT/figure2/quadx_waypoints_twin_ppo"
if [ ! -f "$RUN/summary.json" ]; then
  if [ -f "$RUN/config.yaml" ]; then python -m oc_jax train --resume "$RUN" --no-progress
  else python -m oc_jax train --config configs/ppo_quadx_twin.yaml --out "$RUN" --no-progress; fi
fi
python -m experiments.paper.figures figure2 --draw-only --out "$OUT" \
    --runs "quadx_waypoints=$RUN" "quadx_waypoints=$RES/quadx_waypoints_ppo"
fi
if want transfer; then
for run in ppo oc2; do
  if [ ! -f "$RES/quadx_twin_$run/summary.json" ]; then
    if [ "$run" = ppo ]; then cfg="configs/ppo_quadx_twin.yaml"; set="num_seeds=1"
    else cfg="configs/quadx_twin.yaml"; set="num_seeds=1 num_envs=100"; fi
    if [ -f "$RES/quadx_twin_$run/config.yaml" ]; then python -m oc_jax train --resume "$RES/quadx_twin_$run"
    else python -m oc_jax train --config "$cfg" --set $set --out "$RES/quadx_twin_$run" --no-progress; fi
  fi
done
python -m experiments.validate.quadx_transfer --episodes 100 --out "$RES/quadx_transfer_gpu.json" \
    --runs "$RES/quadx_waypoints_ppo" "$RES/quadx_twin_ppo" "$RES/quadx_twin_oc2"
fi
if want bench; then
python -m experiments.bench quadx --skip-host --seeds 16 --num-envs 8 100 \
    --configs configs/quadx_twin.yaml configs/ppo_quadx_twin.yaml --paper \
    --out "$RES/gpu_bench_quadx_twin.json"
fi
