#!/usr/bin/env bash
# Wall time of `avalanche melt --seeds 3` with this checkout against the single-seed `avalanche melt`
# of another checkout (DIR, for instance a `git worktree` of the commit before the error-controlled
# step strain), one after the other on an otherwise idle machine, each after a one-run warm-up that
# fills its numba cache.  Both use their defaults (N = 20, 2 widths x 15 phi, t_end = 1e4, a
# LocalCluster of one worker per core, figures on).
#
#   bash benchmarks/bench_melt.sh DIR [OUT [MELT OPTIONS...]]   # OUT: benchmarks/results/melt_wall.txt
#
# MELT OPTIONS go to both timed commands (a smoke run: `--phi 0.9 --widths 0.75 --t-end 100`).
set -euo pipefail
base=$(cd "$1" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
out=${2:-$here/benchmarks/results/melt_wall.txt}
out=$(cd "$(dirname "$out")" && pwd)/$(basename "$out")
extra=("${@:3}")
work=$(mktemp -d)
cd "$work"
warm=(melt --phi 0.9 --widths 0.75 --t-end 10 --no-figures --bootstrap 10)
PYTHONPATH=$base python -m avalanche.cli "${warm[@]}" --runs-dir w0 --out-dir w0 >/dev/null 2>&1
PYTHONPATH=$here python -m avalanche.cli "${warm[@]}" --runs-dir w1 --out-dir w1 >/dev/null 2>&1
{
  echo "# cpu: $(lscpu | sed -n 's/^Model name: *//p')"
  echo "# bash benchmarks/bench_melt.sh DIR ${extra[*]}"
  echo "# other checkout: $(git -C "$base" rev-parse --short HEAD); this: $(git -C "$here" rev-parse --short HEAD)"
  /usr/bin/time -f "other checkout, avalanche melt: %e s wall" \
    env PYTHONPATH="$base" python -m avalanche.cli melt "${extra[@]}" --runs-dir b/runs --out-dir b 2>&1 >b.log | tail -1
  grep -h "tasks:" b.log | sed 's/^/  runs: /'
  /usr/bin/time -f "this checkout, avalanche melt --seeds 3: %e s wall" \
    env PYTHONPATH="$here" python -m avalanche.cli melt "${extra[@]}" --seeds 3 --runs-dir n/runs --out-dir n 2>&1 >n.log | tail -1
  grep -h "tasks:" n.log | sed 's/^/  runs: /'
} | tee "$out"
rm -rf "$work"
