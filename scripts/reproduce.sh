#!/usr/bin/env bash
# Reproduces the paper's experiments on the data we have (docs/reproducing.md says what
# each produces and what we got). Results go to ${RESULTS:-results}/; about 40 minutes on
# 2 cores. Needs ../shared/data beside the checkout (or DATA=...). The routes beyond KITTI
# 00 and 02 that judge the adaptive thresholds are scripts/generalisation.sh's.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
data="${DATA:-$root/../shared/data}"
out="${RESULTS:-$root/results}"
"$root/scripts/build.sh" --target ratslam-eval ratslam-sim >/dev/null
eval_="$root/build/eval/ratslam-eval"
config="$root/config"
mkdir -p "$out"
step() { echo; echo "== $*"; }

# Simulated KITTI 00 and 02 under one threshold at 0.05, the fixed two-threshold config and
# the adaptive mode, each over odometry seeds 1-5, and their (s_c, s_m) sweeps over the same
# seeds with the adaptive mode marked: the development routes of scripts/generalisation.sh.
step "KITTI 00 and 02: Table 1 and Figs. 3-4 (simulated views along the real routes)"
RESULTS="$out/generalisation" ROUTES="k00 k02" DATA="$data" "$root/scripts/generalisation.sh"

# The odometry the simulated KITTI routes are driven with: ground truth differenced, with a
# gyro bias of 0.002 rad/s and noise, over five seeds.
noise=(--odometry groundtruth --rot-bias 0.002 --trans-sigma 0.2 --rot-sigma 0.01 --odometry-seeds 1-5)
for seq in 00 02; do
  step "KITTI $seq: the paper's own thresholds on simulated views"
  for cfg in kitti_one_threshold kitti_two_threshold; do
    "$eval_" run --dataset "$out/generalisation/frames/k$seq" --config "$config/$cfg.pbtxt" "${noise[@]}" --quiet \
      --out "$out/kitti${seq}_$cfg" >"$out/kitti${seq}_$cfg.txt"
    grep -E "^ +all" "$out/kitti${seq}_$cfg.txt" | sed "s/^/$cfg: /"
  done
done

# Clusters of a dataset under four rules: one threshold at s_m (the landmark count the
# paper's Table 1 compares with), one threshold at s_c (its Table 2), both thresholds, and
# the adaptive mode.
clusters4() {  # name dataset_args... -- config s_m s_c
  local name=$1; shift
  local args=()
  while [ "$1" != "--" ]; do args+=("$1"); shift; done
  shift
  local cfg=$1 sm=$2 sc=$3
  for rule in "one_sm --s-th $sm" "one_sc --s-th $sc" "two --s-c $sc --s-m $sm" "adaptive"; do
    local label=${rule%% *} flags=""
    [ "$label" != "$rule" ] && flags=${rule#* }
    local file=$cfg
    [ "$label" = adaptive ] && file=${cfg/two_threshold/adaptive}
    mkdir -p "$out/${name}_$label"
    # shellcheck disable=SC2086
    "$eval_" clusters "${args[@]}" --config "$file" $flags --quiet --out "$out/${name}_$label" --json \
      > "$out/${name}_$label/clusters.json"
    echo "$name, $label ${flags:-($(basename "$file"))}: $(cat "$out/${name}_$label/clusters.json")"
  done
  "$eval_" plot clusters "$out/${name}_one_sc/clusters.csv" "$out/${name}_two/clusters.csv" \
    "$out/${name}_adaptive/clusters.csv" --labels "one threshold (s_c)" "two thresholds" "adaptive" \
    --out "$out/${name}_clusters.png" || true
}

step "Nordland: landmarks and clusters (Table 2), one threshold against two and adaptive"
for season in summer winter; do
  clusters4 "nordland_$season" --dataset "$data/nordland/$season" -- "$config/nordland_two_threshold.pbtxt" 0.05 0.10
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
clusters4 nordland_summer_winter --dataset "$both" --dataset-format folder -- \
  "$config/nordland_two_threshold.pbtxt" 0.05 0.10

step "Nordland: does the map tell where it is? Summer's own frames and winter's, one image at a time and as a stream"
for rule in "one threshold 0.05:nordland_two_threshold.pbtxt --s-th 0.05" \
            "two thresholds 0.10 / 0.05:nordland_two_threshold.pbtxt" \
            "two thresholds 0.15 / 0.08:nordland_two_threshold.pbtxt --s-c 0.15 --s-m 0.08" \
            "adaptive:nordland_adaptive.pbtxt"; do
  label=${rule%%:*} rest=${rule#*:}
  file=${rest%% *} flags=""
  [ "$file" != "$rest" ] && flags=${rest#* }
  echo "-- $label"
  # shellcheck disable=SC2086
  "$eval_" recognition --dataset "$data/nordland/summer" --revisit "$data/nordland/winter" --config "$config/$file" \
    $flags --odometry groundtruth --quiet | tail -n +2
done
echo
echo "results in $out"
