#!/usr/bin/env bash
# The demo: what hpreach does, on the embedded defaults, with real outputs only.
set -euo pipefail
bin="${1:?usage: demo.sh BIN_DIR}"
root="$(cd "$(dirname "$0")/.." && pwd)"
model="$root/learn/models/ur3_needle.safetensors"

echo "== The arm model: a nominal UR3 with the default 84.8 mm needle"
"$bin/hpctl" kin fk -45 -135 -45 -90 90 135
for r in 1 0.1 0.01; do "$bin/hpctl" kin min-displacement --resolution "$r"; done
echo
echo "== One reach on the mock UR3 (1° joint resolution, calibration error and repeatability on)"
echo "   mock-ur3, hp-learner serve and hpd start isolated; the target is placed through the"
echo "   mock's control port; the true final error is read back from the mock."
"$bin/hpctl" bench reach --spawn --targets 1 --resolution 1 --seed 1 --blind --model "$model"
