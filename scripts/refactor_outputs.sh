#!/usr/bin/env bash
# Writes every output a refactor must not change into DIR, so two trees can be compared byte for
# byte:  scripts/refactor_outputs.sh /tmp/before && (change code) &&
#        scripts/refactor_outputs.sh /tmp/after && diff -r /tmp/before /tmp/after
# Covers `stagedrone reproduce` (standard sections), `sweep` of every shipped config and of the
# starter config (one with a Monte Carlo), `rotor --json` and `fit-battery`.
set -euo pipefail
out=${1:?usage: refactor_outputs.sh DIR}
here="${HERE:-$(cd "$(dirname "$0")/.." && pwd)}"
rm -rf "$out"; mkdir -p "$out"
cd "$out"
stagedrone reproduce --out reproduce --no-progress > reproduce.log
for cfg in "$here"/stagedrone_jax/configs/*.toml; do
  name=$(basename "$cfg" .toml)
  stagedrone sweep "$cfg" --out "sweep_$name" > "sweep_$name.log"
done
stagedrone init starter.toml > /dev/null
stagedrone sweep starter.toml --out sweep_starter > sweep_starter.log
stagedrone sweep "$here/stagedrone_jax/configs/paper_7kg.toml" --out sweep_mc --samples 64 --seed 3 \
  > sweep_mc.log
stagedrone rotor "$here/stagedrone_jax/configs/paper_7kg.toml" --rpm 2000,3000,4000 \
  --json rotor.json > rotor.log
cp "$here/stagedrone_jax/data/batteries/lipo_packs_droneapp.csv" packs.csv  # a path both runs share
stagedrone fit-battery packs.csv --out fit > fit.log
# progress bars and timings are not results
find . -name '*.log' -exec sed -i -E '/[0-9.]+ ?s\b|it\/s|elapsed/d' {} +
echo "outputs in $out"
