#!/usr/bin/env bash
# Calibration on the bundled photos: an actuator of effective E = 0.8 MPa whose plan guesses the paper's
# 1.2 MPa. msc calibrate fits E to photos at known pressures; msc control with the calibrated plan then
# reads the photographed pressures back, compared with the known ones.
#   bash examples/calibrate.sh [RUN_DIR]      (default RUN_DIR: runs/calibrate)
# Exit codes are those of the msc commands: 0 ok, 1 bad input, 2 usage, 3 numerical failure.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
run="${1:-runs/calibrate}"
if [ -n "${MSC:-}" ]; then msc="$MSC"
elif [ -x "$here/.venv/bin/msc" ]; then msc="$here/.venv/bin/msc"
else msc="$(command -v msc)" || { echo "calibrate.sh: no msc command found; install msc (see README) or set MSC" >&2; exit 1; }; fi
photos="$here/sample_images/pneunet_calibration"   # rendered at known pressures from E = 0.8 MPa (pressure_truth.json)

mkdir -p "$run"
cp "$photos/plan.yaml" "$run/plan.yaml"                              # youngs_modulus_pa: 1.2e6, a guess
"$msc" calibrate "$photos" --plan "$run/plan.yaml" --out "$run/calib"  # -> calib/plan.yaml with the fitted E
cp "$run/calib/shapes.json" "$run/shapes.json"       # the plan's reference photo and keyframes: the same photos
# the same from a protractor table of the bend at each pressure (the body: the plan's, from its rest photo)
"$msc" calibrate --table "$photos/bending.csv" --plan "$run/plan.yaml" --out "$run/calib_table" --no-log -q
"$msc" control "$run/calib/plan.yaml" --out "$run/control" --no-log
python="$(dirname "$msc")/python"; [ -x "$python" ] || python=python3
"$python" "$here/examples/check_truth.py" "$run/control" "$photos/pressure_truth.json"
echo "calibrated plan: $run/calib/plan.yaml; report: $run/calib/calibration.json, $run/calib/calibration.png"
echo "from the table: $run/calib_table/plan.yaml ($run/calib_table/calibration.json)"
