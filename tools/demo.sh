#!/usr/bin/env bash
# Sets everything up, then runs the main job: a short evolution that writes a strategy, its
# C header for the firmware and its fitness plot into runs/demo.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tools/setup.sh" demo
H="$ROOT/.venv/bin/harvester"
OUT="${1:-$ROOT/runs/demo}"
"$H" evolve --distribution powerlaw --robots 6 --error iant \
  --population 50 --generations 20 --evaluations 8 --seed 1 --out "$OUT" --force
"$H" plot "$OUT" -o "$OUT/fitness.png"
"$H" render "$OUT/strategy.json" --distribution powerlaw --seed 1 -o "$OUT/hour.png"
echo "demo: strategy, header and pictures are in $OUT (strategy.json, cpfa_params.h, fitness.png, hour.png)"
