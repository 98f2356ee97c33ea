#!/usr/bin/env bash
# ROOT=<checkout> [OUT=/tmp/zlog] bash run.sh N: the spilled-pot episode 2N times, two at a time, under stress-ng,
# with zenoh's logs on in the router and the recorder (sitecustomize.py here): how the lost PlanMsg of issue 21
# was traced to shared memory (session10.txt). A lost run prints plans_in_log=1; then look for
# "Error receiving SHM buffer" in $OUT/r/<run>/L.services/recorder.log.
HERE="$(cd "$(dirname "$0")" && pwd)"
cd "${ROOT:?set ROOT to a checkout}"
run() {
  i=$1; d=${OUT:-/tmp/zlog}/r/$i; rm -rf $d; mkdir -p $d
  TAMP_ZLOG=1 PYTHONPATH="$HERE" RUST_LOG="warn,zenoh::net::routing::dispatcher::pubsub=trace,zenoh_transport=debug" timeout 600 .venv/bin/tamp up scenes/soup_demo1.json --speed 0 --log $d/L.mcap --listen tcp/127.0.0.1:$((7700+i)) --event step1+10:spill:pot > $d/out.txt 2>&1
  n=$(.venv/bin/python -c "
import sys; sys.path.insert(0,'.')
from services.recorder.logfile import read_messages
print(sum(1 for x in read_messages('$d/L.mcap') if x.topic=='tamp/plan'))")
  echo "run $i plans_in_log=$n router_log_lines=$(wc -l < $d/L.services/router.log)"
}
stress-ng --cpu 2 --timeout 1h --quiet & hog=$!
for i in $(seq 1 $1); do run $((2*i)) & p=$!; run $((2*i+1)); wait $p; done
kill $hog
