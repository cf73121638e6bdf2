#!/usr/bin/env bash
# Runs every fuzz target (tests/fuzz/targets.cpp) for SECONDS each and prints,
# per target, the executions, the coverage and whether it crashed.
#   tools/fuzz.sh FUZZ_BUILD SECONDS [TARGET...]
# FUZZ_BUILD holds bin/trajrobust_fuzz and bin/trajrobust (make -f Makefile.ci
# fuzz builds both). Corpora grow in FUZZ_BUILD/fuzz/corpus/<target> (seeded
# once by tools/fuzz_seeds.py); a crash, leak, hang (over 1 s per input) or
# out-of-memory (2 GiB) leaves its input in FUZZ_BUILD/fuzz/artifacts/<target>:
# copy it to tests/fuzz/regressions/<target>/ with the fix. Targets run two at
# a time on two cores or more (FUZZ_JOBS sets it). FUZZ_RUNS=N stops a target
# after N executions (whichever of N and SECONDS comes first); FUZZ_MAX_LEN=B
# caps an input at B bytes (larger corpus inputs are read truncated). Exit status 1
# if any target failed.
set -euo pipefail
build=$(cd "$1" && pwd) seconds=$2
shift 2
here=$(cd "$(dirname "$0")" && pwd)
fuzz="$build/bin/trajrobust_fuzz"
work="$build/fuzz"
mkdir -p "$work/logs" "$work/artifacts"
if [ ! -d "$work/corpus" ]; then
  python3 "$here/fuzz_seeds.py" --cli "$build/bin/trajrobust" --out "$work/corpus.tmp"
  mv "$work/corpus.tmp" "$work/corpus"
  touch "$work/corpus/.seeded"
elif [ "$here/fuzz_seeds.py" -nt "$work/corpus/.seeded" ]; then
  # New seeds join a grown corpus; what the runs found stays.
  python3 "$here/fuzz_seeds.py" --cli "$build/bin/trajrobust" --out "$work/corpus"
  touch "$work/corpus/.seeded"
fi
declare -A dicts
while read -r name dict; do dicts[$name]=$dict; done < <("$fuzz" -list_targets=1)
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=("${!dicts[@]}")
IFS=$'\n' targets=($(sort <<<"${targets[*]}")); unset IFS

run_one() {
  local t=$1 dict=${dicts[$1]:-}
  [ -n "${dicts[$1]+x}" ] || { echo "fuzz.sh: no target '$t'" >&2; return 2; }
  mkdir -p "$work/corpus/$t" "$work/artifacts/$t"
  local args=(-max_total_time="$seconds" -timeout=1 -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1
              -artifact_prefix="$work/artifacts/$t/" -close_fd_mask=1)
  [ -z "${FUZZ_RUNS:-}" ] || args+=(-runs="$FUZZ_RUNS")
  [ -z "${FUZZ_MAX_LEN:-}" ] || args+=(-max_len="$FUZZ_MAX_LEN")
  [ -z "$dict" ] || args+=(-dict="$here/../tests/fuzz/dicts/$dict.dict")
  TRAJROBUST_FUZZ_TARGET=$t "$fuzz" "${args[@]}" "$work/corpus/$t" >"$work/logs/$t.log" 2>&1 && echo 0 >"$work/logs/$t.rc" ||
    echo $? >"$work/logs/$t.rc"
}
export -f run_one
jobs=${FUZZ_JOBS:-$(( $(nproc) >= 2 ? 2 : 1 ))}
running=0
for t in "${targets[@]}"; do
  run_one "$t" &
  running=$((running + 1))
  if [ $running -ge $jobs ]; then wait -n || true; running=$((running - 1)); fi
done
wait || true

status=0
printf '%-14s %14s %10s %8s %8s  %s\n' target executions exec/s cov ft result
for t in "${targets[@]}"; do
  log="$work/logs/$t.log" rc=$(cat "$work/logs/$t.rc" 2>/dev/null || echo 1)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  artifacts=$(find "$work/artifacts/$t" -type f | wc -l)
  result=ok
  if [ "$rc" != 0 ] || [ "$artifacts" -gt 0 ]; then
    result="FAILED (exit $rc, $artifacts inputs in $work/artifacts/$t; log $log)"
    status=1
  fi
  printf '%-14s %14s %10s %8s %8s  %s\n' "$t" "${execs:-?}" "${rate:-?}" "${cov:-?}" "${ft:-?}" "$result"
done
exit $status
