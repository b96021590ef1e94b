#!/usr/bin/env bash
# The README's picture of a rollout in the Rerun viewer: mial records a two-episode reach
# rollout to an .rrd and Rerun's own native viewer, under a virtual X server, is photographed.
#   MIAL=… RERUN_PY=… docs/figures/rerun-screenshot.sh [OUT.png]
# MIAL: a mial built with `--features rerun`; RERUN_PY: a Python with rerun-sdk 0.26.2 (its
# `rerun` CLI sits beside it). Debian packages: xvfb, xdotool, imagemagick, mesa-vulkan-drivers
# (the viewer renders with Mesa's software Vulkan).
set -euo pipefail
cd "$(dirname "$0")/../.."
mial=${MIAL:?a mial built with --features rerun}
py=${RERUN_PY:?a python with rerun-sdk 0.26.2}
out=${1:-docs/figures/rerun-rollout.png}
tmp=$(mktemp -d)
viewer=; xvfb=
# The viewer goes first: an X server that vanishes under it makes it panic on the way out.
stop() {
  for pid in $viewer $xvfb; do kill "$pid" 2>/dev/null && wait "$pid" 2>/dev/null || true; done
  viewer=; xvfb=
}
trap 'stop; rm -rf "$tmp"' EXIT
"$mial" eval rollout --task reach --bundle models/il-reach-score --episodes 2 --seed 1000 --rerun "$tmp/rollout.rrd"
"$py" docs/figures/rerun_blueprint.py "$tmp/layout.rbl"
Xvfb :77 -screen 0 1600x1000x24 &
xvfb=$!
sleep 2
DISPLAY=:77 "$(dirname "$py")/rerun" "$tmp/rollout.rrd" "$tmp/layout.rbl" &
viewer=$!
sleep "${WAIT:-30}"
DISPLAY=:77 xdotool mousemove 1599 999
sleep 2
DISPLAY=:77 import -window root "$out"
stop
echo "wrote $out"
