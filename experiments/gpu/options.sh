#!/usr/bin/env bash
# Options against PPO at full size on one GPU (physics auto: MJX there; JAX + CUDA installed), from
# the repository root. Five tasks (walker2d, hopper, halfcheetah, ant, inverted_pendulum; the
# Gymnasium v5 models) x 16 seeds x 1M env steps per agent:
#   PPO            configs/ppo_<task>.yaml, 128 envs x 16 steps per update (horizon 2048)
#   paper OC 2     the paper's agent, configs/<task>.yaml, 2 options; it keeps its horizon T = 5000
#                  and minibatch 100, so it runs 125 envs x 40 steps (options_vs_ppo.paper_envs)
#   OC 2 + remedy  configs/oc_mujoco.yaml plus the remedy search's pick (REMEDY, read from the
#                  committed experiments/results/remedy_search/remedies.json), 2 options, 128 x 16
# with the collapse diagnostics (diag/*) on for the option agents. Each sweep writes its cells as
# they finish; each finished task writes $OUT/options_vs_ppo/<task>/result.json and redraws
# $OUT/options_vs_ppo/options_vs_ppo.{md,json,png}. Rerun the same command to resume (finished cells
# are skipped): one task per python call, so a cut-off loses at most the program in flight.
#   OUT=/path bash experiments/gpu/options.sh [compare|search|all|mjx]     # default: compare
# mjx: the CPU comparison's own sweeps (configs/sweeps/compare_{ppo,oc}_<task>.yaml: PPO and the
# option agent of configs/oc_mujoco.yaml, 16 seeds x 1M, 8 envs x 256 per seed) with physics=mjx,
# into $OUT/compare_mjx/<Task>/{ppo,oc} (`--resume` where a folder exists), then each task's table
# (experiments.studies.collapse_search compare) into $OUT/compare_mjx/report: the bonus MJX rows of
# docs/options.md's full-size comparison. Measured (docs/options.md, "Rows that wait for a GPU";
# experiments/results/compare_mjx/): at that layout compare_ppo_hopper ran at 2.8k env steps/s over
# its 16 seeds on one H200, about 1.6 GPU-hours per sweep; each call resumes from the checkpoints.
# search: the remedy search itself at full size (its rule as committed: Hopper-v5 and Walker2d-v5,
# 16 seeds x 1M, 128 envs per seed) into $OUT/remedy_search; `all` runs it first.
# compare and search: not run yet (no GPU came). Estimate from the earlier five-task comparison on
# one H100 (brax ports, 16 seeds x 1M, walker2d: PPO + three option sweeps in 549 s): ~5-10 min per
# task.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-experiments/results/options_gpu}
PART=${1:-compare}
mkdir -p "$OUT"
if [ "$PART" = search ] || [ "$PART" = all ]; then
  python -m experiments.studies.option_search run --search remedies --tasks Hopper-v5 Walker2d-v5 \
      --steps 1000000 --seeds 16 --set num_envs=128 --out "$OUT/remedy_search"
fi
if [ "$PART" = mjx ]; then
  for pair in hopper:Hopper-v5 walker2d:Walker2d-v5 halfcheetah:HalfCheetah-v5 ant:Ant-v5; do
    t=${pair%%:*}; T=${pair#*:}
    for a in ppo oc; do
      d="$OUT/compare_mjx/$T/$a"
      if [ -f "$d/sweep.yaml" ]; then python -m oc_jax sweep --resume "$d" --no-progress
      else python -m oc_jax sweep "compare_${a}_$t" --set physics=mjx --out "$d" --no-progress; fi
    done
    python -m experiments.studies.collapse_search compare --task "$t" --ppo "$OUT/compare_mjx/$T/ppo" \
        --agent "OC 2=$OUT/compare_mjx/$T/oc" --out "$OUT/compare_mjx/report"
  done
fi
if [ "$PART" = compare ] || [ "$PART" = all ]; then
  # "diversity_coef=0.0, option_ent_floor=0.4" -> diversity_coef=0.0 option_ent_floor=0.4
  REMEDY=$(python -c "import json; b = json.load(open('experiments/results/remedy_search/remedies.json'))['best']; \
print('interest=true' if b == 'interest' else ' '.join(x.strip() for x in b.split(',')))")
  echo "options.sh: remedy $REMEDY"
  for task in walker2d hopper halfcheetah ant inverted_pendulum; do
    python -m experiments.studies.options_vs_ppo run --tasks "$task" --agents ppo paper remedy \
        --remedy $REMEDY --diagnostics --no-progress --out "$OUT/options_vs_ppo"
  done
fi
