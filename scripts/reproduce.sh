#!/usr/bin/env bash
# Reproduces the paper's experiments on the data we have (docs/reproducing.md says what
# each produces and what we got). Results go to ${RESULTS:-results}/; about 10 minutes
# on 2 cores. Needs ../shared/data beside the checkout (or DATA=...).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
data="${DATA:-$root/../shared/data}"
out="${RESULTS:-$root/results}"
"$root/scripts/build.sh" --target ratslam-eval ratslam-sim >/dev/null
eval_="$root/build/eval/ratslam-eval"
sim="$root/build/eval/ratslam-sim"
config="$root/config"
mkdir -p "$out"
step() { echo; echo "== $*"; }

# The odometry the simulated KITTI routes are driven with: ground truth differenced, with a
# gyro bias of 0.002 rad/s and noise, the same seed every time.
noise=(--odometry groundtruth --rot-bias 0.002 --trans-sigma 0.2 --rot-sigma 0.01 --odometry-seed 1)

# Clusters of a dataset under three rules: one threshold at s_m (the landmark count the
# paper's Table 1 compares with), one threshold at s_c (its Table 2), and both thresholds.
clusters3() {  # name dataset_args... -- config s_m s_c
  local name=$1; shift
  local args=()
  while [ "$1" != "--" ]; do args+=("$1"); shift; done
  shift
  local cfg=$1 sm=$2 sc=$3
  for rule in "one_sm --s-th $sm" "one_sc --s-th $sc" "two --s-c $sc --s-m $sm"; do
    local label=${rule%% *} flags=${rule#* }
    mkdir -p "$out/${name}_$label"
    # shellcheck disable=SC2086
    "$eval_" clusters "${args[@]}" --config "$cfg" $flags --quiet --out "$out/${name}_$label" --json \
      > "$out/${name}_$label/clusters.json"
    echo "$name, $label ($flags): $(cat "$out/${name}_$label/clusters.json")"
  done
  "$eval_" plot clusters "$out/${name}_one_sc/clusters.csv" "$out/${name}_two/clusters.csv" \
    --labels "one threshold (s_c)" "two thresholds" --out "$out/${name}_clusters.png" || true
}

step "Nordland: landmarks and clusters, one threshold against two"
for season in summer winter; do
  clusters3 "nordland_$season" --dataset "$data/nordland/$season" -- "$config/nordland_two_threshold.pbtxt" 0.05 0.10
done
# Summer followed by winter: one folder of links, summer's frames first.
both="$out/nordland_summer_winter_frames"
rm -rf "$both" && mkdir -p "$both"
n=0
for season in summer winter; do
  for f in "$data/nordland/$season"/images-*.png; do
    ln -s "$f" "$both/$(printf '%06d' $n).png"; n=$((n + 1))
  done
done
clusters3 nordland_summer_winter --dataset "$both" --dataset-format folder -- \
  "$config/nordland_two_threshold.pbtxt" 0.05 0.10

for seq in 00 02; do
  step "KITTI $seq: simulated views along the real route"
  "$sim" --route "kitti:$data/kitti_poses/$seq.txt" --out "$out/kitti${seq}_frames" --quiet
  for cfg in kitti_one_threshold kitti_two_threshold kitti_sim_one_threshold kitti_sim_two_threshold; do
    "$eval_" run --dataset "$out/kitti${seq}_frames" --config "$config/$cfg.pbtxt" "${noise[@]}" --every 0 --quiet \
      --out "$out/kitti${seq}_$cfg" | grep -E "landmarks|map size|online|alone" | sed "s/^/$cfg: /"
  done
  step "KITTI $seq: clusters (Table 2)"
  clusters3 "kitti${seq}" --dataset "$out/kitti${seq}_frames" -- "$config/kitti_sim_two_threshold.pbtxt" 0.05 0.10
  step "KITTI $seq: the (s_c, s_m) sweep"
  "$eval_" sweep --dataset "$out/kitti${seq}_frames" --config "$config/kitti_two_threshold.pbtxt" "${noise[@]}" \
    --sc 0.03:0.12:0.01 --sm 0.03:0.12:0.01 --quiet --out "$out/kitti${seq}_sweep" | tail -1
done
echo
echo "results in $out"
