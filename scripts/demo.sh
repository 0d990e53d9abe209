#!/usr/bin/env bash
# The demo: what hpreach does today, on the embedded defaults, with real outputs only.
set -euo pipefail
bin="${1:?usage: demo.sh BIN_DIR}"

echo "== The arm model: a nominal UR3 with the default 84.8 mm needle"
"$bin/hpctl" kin fk -45 -135 -45 -90 90 135
echo
echo "== Minimum displacement (resolution x 166.7 mm lever)"
for r in 1 0.1 0.01; do "$bin/hpctl" kin min-displacement --resolution "$r"; done
echo
echo "== The paper's Table II, sampled"
"$bin/hpctl" kin table2 --samples 100000
