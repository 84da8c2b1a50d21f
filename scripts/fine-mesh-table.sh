#!/usr/bin/env bash
# The fine-mesh scaling table of docs/BENCH.md (issue 25): the reference wall case
# (E_G = 8, alpha = 0) and a near-wall tilted case (E_G = 1, alpha = 45), d0 = 1.5,
# phi = 90, to t = 300 with rosw at tol 1e-3 (sparse preconditioner, 2 threads), for each n:
# the direct far field with the default Krylov solver (the baseline), the patch far field
# at order 5 with it, and the patch far field with `run.krylov = "gcro"`; each run its own
# process under /usr/bin/time, so that the peak memory is that run's own. Runs at n <= 65
# are made three times (one after another, the configurations interleaved) and the median
# wall time is shown. Then the reference d(300) of the reference case: rosw with the direct
# far field at tol 1e-5 (gcro; it changes nothing but how each solve converges).
#
#   scripts/fine-mesh-table.sh [n ...]     # default: 25 33 49 65 97
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p sheet-core --example rosw_prof >&2
# a copy, so that a build during the table does not change the binary under it
bin=$(mktemp /tmp/rosw_prof.XXXXXX)
trap 'rm -f "$bin"' EXIT
cp target/release/examples/rosw_prof "$bin"
chmod +x "$bin"
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(25 33 49 65 97)

# one run: prints "wall evals its W/F rss d steps rejected failures"
one() {
  local out line
  out=$( { /usr/bin/time -f "TIME %e %M" "$bin" "$@"; } 2>&1 )
  line=$(grep "^run to" <<<"$out")
  local rss wall steps rej fail evals its wf d
  rss=$(grep "^TIME" <<<"$out" | awk '{printf "%.0f", $3 / 1024}')
  wall=$(sed -E 's/.* in ([0-9.]+) s,.*/\1/' <<<"$line")
  steps=$(sed -E 's/.* ([0-9]+) steps,.*/\1/' <<<"$line")
  rej=$(sed -E 's/.* ([0-9]+) rejected \(.*/\1/' <<<"$line")
  fail=$(sed -E 's/.*\(([0-9]+) by GMRES failures\).*/\1/' <<<"$line")
  evals=$(sed -E 's/.* ([0-9]+) evaluations.*/\1/' <<<"$line")
  its=$(sed -E 's/.* ([0-9]+) iterations\).*/\1/' <<<"$line")
  wf=$(sed -E 's/.* ([0-9]+) W, ([0-9]+) factorisations.*/\1 \/ \2/' <<<"$line")
  d=$(sed -E 's/.*d = ([0-9.]+).*/\1/' <<<"$line")
  echo "$wall|$evals|$its|$wf|$rss|$d|$steps|$rej|$fail"
}

median() { printf '%s\n' "$@" | sort -g | awk '{a[NR] = $1} END {print a[int((NR + 1) / 2)]}'; }

echo "| case | n | N | far field | Krylov | wall s | evaluations | steps (rejected: GMRES failures) | evaluations a step | GMRES iterations | iterations a stage solve | W / factorisations | peak RSS MB | d(300) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
configs=("0 gmres" "5 gmres" "5 gcro")
for c in "8 0" "1 45"; do
  set -- $c
  eg=$1 alpha=$2
  for n in "${sizes[@]}"; do
    reps=1
    [ "$n" -gt 65 ] || reps=3
    declare -A walls=() last=()
    for ((r = 0; r < reps; r++)); do
      for k in "${!configs[@]}"; do
        set -- ${configs[$k]}
        res=$(one "$n" 300 1e-3 rosw wall run "$1" "$eg" "$alpha" sparse "$2")
        walls[$k]="${walls[$k]:-} ${res%%|*}"
        last[$k]=$res
      done
    done
    for k in "${!configs[@]}"; do
      set -- ${configs[$k]}
      p=$1 krylov=$2
      IFS='|' read -r _ evals its wf rss d steps rej fail <<<"${last[$k]}"
      # shellcheck disable=SC2086
      wall=$(median ${walls[$k]})
      far=direct
      [ "$p" = 0 ] || far="patches p = $p"
      per_step=$(awk -v e="$evals" -v s="$steps" 'BEGIN {printf "%.1f", e / s}')
      per_solve=$(awk -v i="$its" -v s="$steps" -v r="$rej" 'BEGIN {printf "%.1f", i / (4 * (s + r))}')
      echo "| E_G = $eg, alpha = $alpha | $n | $((n * n)) | $far | $krylov | $wall | $evals | $steps ($rej: $fail) | $per_step | $its | $per_solve | $wf | $rss | $d |"
    done
    unset walls last
  done
done

echo
echo "Reference d(300) of the reference case (E_G = 8, alpha = 0): rosw, direct far field, tol 1e-5, gcro."
echo
echo "| n | wall s | evaluations | d(300) |"
echo "|---|---|---|---|"
for n in "${sizes[@]}"; do
  IFS='|' read -r wall evals _ _ _ d _ _ _ <<<"$(one "$n" 300 1e-5 rosw wall run 0 8 0 sparse gcro)"
  echo "| $n | $wall | $evals | $d |"
done
