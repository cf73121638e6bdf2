#!/usr/bin/env bash
# Builds the installed libtbb12's own Debian source with ThreadSanitizer, for
# `make -f Makefile.ci test-tsan` (docs/reliability.md, "Sanitizers").
#
# TSan sees a happens-before edge only where both sides are instrumented. TBB's
# task scheduler hands work between threads inside libtbb.so, which Debian
# builds without TSan, so against Debian's library every result a worker writes
# and the spawning thread later reads looks like a race. Built from the same
# source package at the same version, with -fsanitize=thread, the scheduler's
# synchronisation is visible and a report is a real race.
#
# Usage: tools/build_tsan_tbb.sh DIR JOBS
#   DIR/install   the library and its CMake package (TBB_DIR=DIR/install/lib/cmake/TBB)
#   DIR/.stamp    the version built; a rerun with the same version does nothing
set -euo pipefail
dir=$1
jobs=${2:-$(nproc)}
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)

pkg=$(dpkg-query -W -f='${source:Package}' libtbb12 2>/dev/null || true)
ver=$(dpkg-query -W -f='${source:Version}' libtbb12 2>/dev/null || true)
if [ -z "$pkg" ] || [ -z "$ver" ]; then
  echo "build_tsan_tbb: libtbb12 is not installed (make -f Makefile.ci deps installs it)" >&2
  exit 1
fi
if [ -f "$dir/.stamp" ] && [ "$(cat "$dir/.stamp")" = "$pkg $ver" ] && [ -f "$dir/install/lib/cmake/TBB/TBBConfig.cmake" ]; then
  echo "build_tsan_tbb: $pkg $ver with TSan already built in $dir/install"
  exit 0
fi
rm -rf "$dir/apt" "$dir/src" "$dir/build" "$dir/install" "$dir/.stamp"

# The source package, through apt with a private source list and state (the
# machine's own apt configuration is left as it is): the same Debian archive
# the binary packages come from, its index signed by Debian's archive key.
mkdir -p "$dir/apt/sources" "$dir/apt/lists/partial" "$dir/apt/cache/archives/partial" "$dir/src"
uris=$(sed -n 's/^URIs:[[:space:]]*//p' /etc/apt/sources.list.d/debian.sources 2>/dev/null | grep -v security | head -n1 || true)
uris=${uris:-http://deb.debian.org/debian}
suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
cat > "$dir/apt/sources/debian-src.sources" <<EOF
Types: deb-src
URIs: $uris
Suites: $suite $suite-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
apt_opts=(-o "Dir::Etc::SourceList=/dev/null" -o "Dir::Etc::SourceParts=$dir/apt/sources"
          -o "Dir::State::Lists=$dir/apt/lists" -o "Dir::Cache=$dir/apt/cache" -o "APT::Sandbox::User=$(id -un)" -qq)
echo "build_tsan_tbb: fetching Debian's source of $pkg $ver"
apt-get "${apt_opts[@]}" update
(cd "$dir/src" && apt-get "${apt_opts[@]}" source --download-only "$pkg=$ver")
dsc=$(ls "$dir/src"/*.dsc)
# The archive index checked the files' hashes; dpkg-source applies Debian's patches.
dpkg-source --no-check -x "$dsc" "$dir/src/tree" > /dev/null

echo "build_tsan_tbb: building libtbb with -fsanitize=thread"
cmake -S "$dir/src/tree" -B "$dir/build" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTBB_SANITIZE=thread \
  -DTBB_TEST=OFF -DTBB_EXAMPLES=OFF -DTBB_STRICT=OFF -DTBBMALLOC_BUILD=OFF -DTBB_ENABLE_IPO=OFF \
  -DCMAKE_INSTALL_PREFIX="$dir/install" -DCMAKE_INSTALL_LIBDIR=lib > "$dir/build.log" 2>&1 \
  || { tail -20 "$dir/build.log" >&2; echo "build_tsan_tbb: configuring $pkg failed (log: $dir/build.log)" >&2; exit 1; }
cmake --build "$dir/build" -j "$jobs" >> "$dir/build.log" 2>&1 \
  || { tail -20 "$dir/build.log" >&2; echo "build_tsan_tbb: building $pkg failed (log: $dir/build.log)" >&2; exit 1; }
cmake --install "$dir/build" >> "$dir/build.log" 2>&1
echo "$pkg $ver" > "$dir/.stamp"
echo "build_tsan_tbb: $pkg $ver with TSan in $dir/install"
