#!/usr/bin/env bash
# The external worlds' benchmark, as committed under docs/results/<world>/:
#
#   bench/worlds.sh [RUNS] [OUT]        (default: 5 runs per method, results/benchmarks)
#
# e-MDB (combined, top-down, lifelong) against PPO, DQN and random policies in MiniGrid DoorKey-5x5
# and Unlock (30,000 environment steps each) and Taxi (60,000, and again 200,000), then the
# transfer: Unlock seen with DoorKey's objects, and DoorKey started from each of those
# memories (6,000 steps), set against the DoorKey runs from an empty memory. Every run is
# seeded; two workers. About 65 minutes on two cores (the 200,000-step Taxi is half of it).
# Copies the tables, curves and the goal trees of seed 0 into docs/results/<world>/, with
# bench/subgoal_report.py's account of the known sub-goals (subgoals.md); each folder's
# README.md is the analysis, written from these.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
out=${2:-results/benchmarks}
bin=${BIN:-.venv/bin}
bench() { "$bin/emdb-kg" benchmark --runs "$runs" --workers 2 "$@"; }
bench --world minigrid:MiniGrid-DoorKey-5x5-v0 --steps 30000 --out "$out/doorkey-5x5"
bench --world minigrid:MiniGrid-Unlock-v0 --steps 30000 --out "$out/unlock"
bench --world taxi --steps 60000 --out "$out/taxi"
bench --world taxi --steps 200000 --out "$out/taxi-200k"
bench --world minigrid:MiniGrid-Unlock-v0 --world-option objects=key,door,goal \
  --methods combined,top-down,lifelong --steps 30000 --out "$out/unlock-as-doorkey"
bench --world minigrid:MiniGrid-DoorKey-5x5-v0 --world-option objects=key,door,goal \
  --methods combined,top-down,lifelong --steps 6000 --from-memory "$out/unlock-as-doorkey" \
  --out "$out/transfer-doorkey"
for world in doorkey-5x5 unlock taxi taxi-200k unlock-as-doorkey transfer-doorkey; do
  dest=docs/results/$world
  [ "$world" = taxi-200k ] && dest=docs/results/taxi/budget-200k
  mkdir -p "$dest"
  cp "$out/$world/table.md" "$out/$world/table.json" "$out/$world/curves.png" "$dest/"
  "$bin/python" bench/subgoal_report.py "$out/$world" > "$dest/subgoals.md"
  for method in combined top-down lifelong; do
    cp "$out/$world/emdb/$method/seed-0/goal-tree.html" "$dest/goal-tree-$method.html"
  done
done
