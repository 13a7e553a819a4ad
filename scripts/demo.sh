#!/usr/bin/env bash
# Set up everything, then animate a bundled example drawing and print where the results are.
# Usage: bash scripts/demo.sh [DRAWING] [PROMPT]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
drawing=${1:-examples/drawings/dog.png}
prompt=${2:-a dog running happily}
out=out/demo
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 OMP_WAIT_POLICY=PASSIVE
.venv/bin/sketch2motion animate "$drawing" --prompt "$prompt" --out "$out"
echo
echo "Results are in $(pwd)/$out — open $(pwd)/$out/report.html in a browser."
