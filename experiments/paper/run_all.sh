#!/bin/sh
# Runs the six experiments of the paper's Sec. VI and combines them into tables and figures.
#   experiments/paper/run_all.sh [COSIM]      (COSIM defaults to .venv/bin/cosim or cosim)
set -e
here=$(dirname "$0")
cosim=${1:-$( [ -x .venv/bin/cosim ] && echo .venv/bin/cosim || echo cosim )}
for f in "$here"/*.yaml; do
  name=$(basename "$f" .yaml)
  start=$(date +%s)
  "$cosim" run "$f" --out "runs/paper/$name" -q
  echo "$name: $(( $(date +%s) - start )) s wall"
done
"$cosim" report runs/paper/* --out runs/paper_report
