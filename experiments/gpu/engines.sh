#!/usr/bin/env bash
# The MJX engine's GPU rows for the Gymnasium v5 tasks (the CPU rows: experiments/bench/engines.py on
# the 2-core CPU, docs/benchmarks.md "Physics engines"). Run from the repository root on a machine
# with JAX + CUDA installed; every part appends its JSONL rows to $OUT as it goes.
#   1. raw      -- Walker2d-v5 raw stepping on MJX inside the compiled rollout (random actions, one
#                  jitted lax.scan), 64 / 1024 / 4096 envs: env steps/s, compile s
#   2. train    -- 2-option Walker2d-v5 training at paper settings (configs/walker2d.yaml, 8 envs,
#                  horizon 5000) on physics: mjx, 10 updates after compile, 1 seed and 16 vmapped seeds
#   3. fig1     -- one Figure 1 walker cell: 2 options x 16 vmapped seeds x 500k steps (the paper's
#                  budget) on Walker2d-v5 physics: mjx, through `oc-jax train`: compile s, train s,
#                  final return
#     bash experiments/gpu/engines.sh [PART] [OUT]     # PART: raw | train | fig1 | all (default)
#                                                      # OUT default $OUT/gpu_engines.jsonl or
#                                                      # experiments/results/engines/gpu_engines.jsonl
# Not measured yet (no GPU came): estimates from the brax-port GPU rows, raw + train a few minutes,
# fig1 a few minutes more.
set -euo pipefail
cd "$(dirname "$0")/../.."
PART=${1:-all}
DEST=${2:-${OUT:-experiments/results/engines}/gpu_engines.jsonl}
mkdir -p "$(dirname "$DEST")"
want() { [ "$PART" = all ] || [ "$PART" = "$1" ]; }
NOTE="$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1), $(nproc) CPU cores"
if want raw; then
  for n in 64 1024 4096; do
    python -m experiments.bench engines --parts raw --rows mjx --envs "$n" --mjx-steps 512 \
        --out "$DEST" --note "$NOTE"
  done
fi
if want train; then
  python -m experiments.bench engines --parts train --paths mjx --train-steps 50000 --out "$DEST" \
      --note "$NOTE, 1 seed"
  python -m experiments.bench engines --parts train --paths mjx --train-steps 50000 --train-seeds 16 \
      --out "$DEST" --note "$NOTE, 16 vmapped seeds"
fi
if want fig1; then
  RUN=$(mktemp -d)/walker_2opt_16seeds
  t0=$(date +%s)
  python -m oc_jax train --config walker2d --seeds 16 --set physics=mjx num_options=2 \
      checkpoint_every=0 --out "$RUN" --no-progress
  python - "$RUN/summary.json" "$DEST" "$NOTE" "$(( $(date +%s) - t0 ))" <<'PY'
import datetime, json, sys
s = json.load(open(sys.argv[1]))
row = {"part": "fig1_cell", "env": s["env"], "physics": "mjx", "num_options": 2, "seeds": 16,
       "env_steps_per_seed": s["env_steps_per_seed"], "compile_s": s["compile_seconds"],
       "train_s": s["train_seconds"], "env_steps_per_s": s["steps_per_second"],
       "final_return": s["final_return"], "wall_s": int(sys.argv[4]), "note": sys.argv[3],
       "cmd": "oc-jax train --config walker2d --seeds 16 --set physics=mjx num_options=2",
       "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")}
open(sys.argv[2], "a").write(json.dumps(row) + "\n")
print(json.dumps(row))
PY
fi
