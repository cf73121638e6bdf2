#!/usr/bin/env bash
# The installed program is not tied to its source tree (make -f Makefile.ci test-install):
# builds trajrobust without libtorch and without MPI from a copy of the sources, installs it into a
# temporary prefix and packs a .deb, moves the copy's source and build folders out
# of reach, then runs the installed program (tools/check_notorch.sh, a sweep of the
# learned models with its figures) and the packaged one.
#   tools/check_install.sh [JOBS]
set -euo pipefail
jobs=${1:-2}
here=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "install: copying the sources to $work/src"
mkdir -p "$work/src"
if git -C "$here" rev-parse --git-dir >/dev/null 2>&1; then
  git -C "$here" ls-files -z | (cd "$here" && xargs -0 cp --parents -t "$work/src")
else
  (cd "$here" && tar --exclude=./build --exclude='./build-*' --exclude=./data --exclude=./runs -cf - .) | tar -xf - -C "$work/src"
fi
log="$work/build.log"
echo "install: building without libtorch, installing, packing (log: $log while it runs)"
if ! { cmake -S "$work/src" -B "$work/build" -DCMAKE_BUILD_TYPE=Release -DTRAJROBUST_WITH_TORCH=OFF -DTRAJROBUST_WITH_MPI=OFF &&
       cmake --build "$work/build" -j "$jobs" &&
       cmake --install "$work/build" --prefix "$work/prefix" &&
       (cd "$work/build" && cpack -G DEB); } >"$log" 2>&1; then
  tail -30 "$log"
  echo "install: the build, install or package failed"
  exit 1
fi
mv "$work"/build/trajrobust_*.deb "$work/"
deb=$(ls "$work"/trajrobust_*.deb)
mv "$work/src" "$work/src.away"
mv "$work/build" "$work/build.away"

bin="$work/prefix/bin/trajrobust"
passed=0 failed=0
check() {  # NAME COMMAND...
  local name=$1
  shift
  if "$@" >/dev/null; then passed=$((passed + 1)); else echo "FAILED: $name"; failed=$((failed + 1)); fi
}
check "the installed program's checks" "$here/tools/check_notorch.sh" "$bin"
"$bin" generate --quiet --out "$work/d" --scenes 4 --seed 1 >/dev/null
sweep_with_figures() {  # BIN OUT
  "$1" sweep --quiet --data "$work/d" --models cv,lstm,motioncnn,multipath \
    --perturbations original,missing_road,late_detection,noisy_heading --out "$2" && [ -s "$2/density_delta.png" ]
}
if /usr/bin/python3 -c 'import matplotlib' 2>/dev/null; then
  check "the installed program sweeps the learned models and draws the figure" sweep_with_figures "$bin" "$work/run"
else
  echo "install: python3-matplotlib missing, the figure is not checked"
fi
check "the package declares its Debian dependencies" bash -c "dpkg-deb -f '$deb' Depends | grep -q libembree"
dpkg-deb -x "$deb" "$work/deb"
check "the packaged program runs from where it is unpacked" "$work/deb/usr/bin/trajrobust" sweep --quiet --no-plots \
  --data "$work/d" --models multipath --perturbations original,late_detection --out "$work/run_deb"
check "TRAJROBUST_DATA_DIR overrides where the program looks" bash -c \
  "TRAJROBUST_DATA_DIR='$work/nowhere' '$bin' sweep --data '$work/d' --models cv --out '$work/x' 2>&1 | grep -q TRAJROBUST_DATA_DIR"
echo "install: $passed passed, $failed failed"
[ "$failed" = 0 ]
