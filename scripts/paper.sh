#!/usr/bin/env bash
# Reproduces the paper's Tables 3 and 5 and writes its figures (and workspace maps) into figures/.
source "$(dirname "$0")/env.sh"
for size in 250 100; do
  python -m prs3_ros.analysis table --mechanism pm1 --size-mm "$size" --step-deg 5
  echo
done
for size in 250 100; do
  python -m prs3_ros.analysis table --mechanism pm2 --size-mm "$size" --step-deg 5
  echo
done
python -m prs3_ros.analysis tcp --config config/pm1_xy.yaml
python -m prs3_ros.analysis plot --out-dir figures
for m in pm1 pm2; do
  python -m prs3_ros.analysis workspace --config "config/$m.yaml" --png "figures/workspace_$m.png"
done
