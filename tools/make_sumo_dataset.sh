#!/usr/bin/env bash
# Builds a SUMO-made dataset: a few network types from netgenerate, cars,
# bicycles and pedestrians from randomTrips.py, sumo's floating-car data at a
# 0.1 s step, imported with `trajrobust import-sumo`. Deterministic (fixed seeds).
# Usage: tools/make_sumo_dataset.sh BIN OUT_DIR [SECONDS]
set -euo pipefail
BIN=$1
OUT=$2
END=${3:-600}
export SUMO_HOME=${SUMO_HOME:-/usr/share/sumo}
TRIPS="$SUMO_HOME/tools/randomTrips.py"
[ -f "$TRIPS" ] || { echo "make_sumo_dataset: $TRIPS not found (install sumo-tools)" >&2; exit 1; }
WORK="$OUT/work"
mkdir -p "$WORK"

make_net() {  # name, netgenerate arguments...
  local name=$1; shift
  netgenerate "$@" --default.lanenumber 2 --tls.guess true --sidewalks.guess true --crossings.guess true \
    --seed 1 -o "$WORK/$name.net.xml" >/dev/null
}
make_net grid --grid --grid.number 4 --grid.length 120
make_net spider --spider --spider.arm-number 5 --spider.circle-number 3 --spider.space-radius 80
make_net rand --rand --rand.iterations 60 --rand.min-distance 60

for name in grid spider rand; do
  net="$WORK/$name.net.xml"
  # --validate routes the trips with duarouter; -r keeps its route file in WORK, not the current folder.
  /usr/bin/python3 "$TRIPS" -n "$net" -o "$WORK/$name.cars.xml" -r "$WORK/$name.cars.rou.xml" --period 1.2 -e "$END" --seed 11 --validate >/dev/null
  /usr/bin/python3 "$TRIPS" -n "$net" -o "$WORK/$name.bikes.xml" -r "$WORK/$name.bikes.rou.xml" --period 8 -e "$END" --seed 12 --vehicle-class bicycle \
    --prefix bike --validate >/dev/null
  /usr/bin/python3 "$TRIPS" -n "$net" -o "$WORK/$name.peds.xml" --period 4 -e "$END" --seed 13 --pedestrians --prefix ped >/dev/null
  sumo -n "$net" -r "$WORK/$name.cars.xml,$WORK/$name.bikes.xml,$WORK/$name.peds.xml" --step-length 0.1 --begin 0 \
    --end "$END" --seed 1 --fcd-output "$WORK/$name.fcd.xml" --no-step-log true --no-warnings true --duration-log.disable true
  "$BIN" import-sumo --net "$net" --fcd "$WORK/$name.fcd.xml" --types "$WORK/$name.cars.xml,$WORK/$name.bikes.xml" \
    --out "$OUT/$name" --seed 1
done
rm -f "$WORK"/*.fcd.xml  # large; the shards hold what the sweep needs
"$BIN" validate --quiet "$OUT/grid" "$OUT/spider" "$OUT/rand"
