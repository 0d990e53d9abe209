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
echo "== Three reaches on the mock UR3 with the stereo camera closing the loop"
echo "   (1° joint resolution, calibration error and repeatability on). The camera is"
echo "   calibrated first on mock renders (hpreach-sim calib record-mock, then hpctl calib"
echo "   stereo, handeye, tip); mock-ur3, hp-learner serve and hpd start isolated; each target"
echo "   is placed through the mock's control port; the true final error is read back from the"
echo "   mock."
"$bin/hpreach-sim" bench reach --spawn --targets 3 --resolution 1 --seed 1 --model "$model"
echo
echo "== The same three targets blind: the model kinematics alone close the loop"
"$bin/hpreach-sim" bench reach --spawn --targets 3 --resolution 1 --seed 1 --blind --model "$model"
