#!/usr/bin/env bash
# Time a revision against the working tree, side by side on this machine, in one invocation.
#
#   bench/compare.sh REV [TRIALS] [ROUNDS] [METHODS]
#
# Builds REV in a scratch git worktree, then runs the same whole runs of the e-MDB loop
# (bench/time_run.py: one method, one seed, TRIALS trials, one torch thread) alternately in
# REV and in the working tree, ROUNDS times, and prints each method's median ms per
# iteration in both, their ratio, and whether the two gave the same trial series.
# SEEDS="0 1 2" times several seeds per round and pools them (all their seconds over all
# their iterations): a change of float rounding changes a trajectory, and with it how
# much a single run trains per iteration, so one seed alone then measures the trajectory
# as much as the code. Defaults: TRIALS=750, ROUNDS=3, METHODS="combined top-down",
# SEEDS=0. WORK_CONFIG=FILE.toml gives
# the working tree's runs a config file of overrides (bench/earlier.toml: the mechanisms
# of 8e5ce05, to time a refactor alone on the same series).
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:?usage: bench/compare.sh REV [TRIALS] [ROUNDS] [METHODS]}
trials=${2:-750}
rounds=${3:-3}
methods=${4:-combined top-down}
seeds=${SEEDS:-0}
python=${PYTHON:-$(pwd)/.venv/bin/python}
scratch=$(mktemp -d)
trap 'git worktree remove --force "$scratch" >/dev/null 2>&1 || rm -rf "$scratch"' EXIT
git worktree add --detach --quiet "$scratch" "$rev"
here=$(pwd)
log=$(mktemp)
echo "cpu: $("$python" -c 'from emdb_kg.machine import cpu_name; print(cpu_name())')"
echo "comparing $rev ($(git rev-parse --short "$rev")) with the working tree; $trials trials, $rounds rounds, seeds $seeds"
for round in $(seq "$rounds"); do
  for method in $methods; do
    for seed in $seeds; do
      for tree in "$scratch" "$here"; do
        side=$([ "$tree" = "$here" ] && echo work || echo rev)
        extra=()
        if [ "$side" = work ] && [ -n "${WORK_CONFIG:-}" ]; then extra=(--config "$here/$WORK_CONFIG"); fi
        out=$(cd "$tree" && OMP_NUM_THREADS=1 PYTHONPATH="$tree" "$python" "$here/bench/time_run.py" \
              --method "$method" --trials "$trials" --seed "$seed" "${extra[@]}")
        echo "$round $side $out" >> "$log"
      done
    done
  done
done
"$python" - "$log" "$rev" <<'PY'
import json, statistics, sys
rows = {}  # method -> side -> round -> runs
for line in open(sys.argv[1]):
    round_, side, payload = line.split(" ", 2)
    r = json.loads(payload)
    rows.setdefault(r["method"], {}).setdefault(side, {}).setdefault(round_, []).append(r)

def pooled(rounds):
    """The median over rounds of a round's seconds over its iterations (all seeds)."""
    return statistics.median(
        1000 * sum(r["seconds"] for r in runs) / sum(r["iterations"] for r in runs)
        for runs in rounds.values()
    )

print(f"{'method':<10} {'rev ms/it':>10} {'work ms/it':>11} {'work/rev':>9} {'iterations':>13} {'same series':>12}")
for method, sides in rows.items():
    rev, work = pooled(sides["rev"]), pooled(sides["work"])
    first = {side: next(iter(rounds.values())) for side, rounds in sides.items()}
    same = [r["series"] for r in first["rev"]] == [r["series"] for r in first["work"]]
    its = f"{sum(r['iterations'] for r in first['rev'])}/{sum(r['iterations'] for r in first['work'])}"
    print(f"{method:<10} {rev:>10.3f} {work:>11.3f} {work / rev:>9.3f} {its:>13} {str(same):>12}")
PY
