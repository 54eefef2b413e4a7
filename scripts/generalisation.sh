#!/usr/bin/env bash
# Judges the landmark thresholds on routes nobody tuned them on (docs/reproducing.md,
# "Routes nobody tuned the thresholds on"): the real KITTI 00 and 02 routes the configs were
# developed on, and generated routes, worlds and cameras they were not. For every route:
# one threshold at 0.05 (kitti_sim_one_threshold.pbtxt), the fixed two-threshold config
# (kitti_sim_two_threshold.pbtxt), the adaptive mode (kitti_sim_adaptive.pbtxt), each over
# five odometry seeds, and the (s_c, s_m) sweep over the same seeds with the adaptive mode's
# point marked. Writes ${RESULTS:-results/generalisation}/ and table.md there; about 3
# minutes a route on 2 cores, most of it the sweep (ROUTES="k00 g1" picks routes; SWEEP=0
# leaves the sweeps out: then about 15 seconds a route).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
data="${DATA:-$root/../shared/data}"
out="${RESULTS:-$root/results/generalisation}"
"$root/scripts/build.sh" --target ratslam-eval ratslam-sim >/dev/null
eval_="$root/build/eval/ratslam-eval"
sim="$root/build/sim/ratslam-sim"
config="$root/config"
mkdir -p "$out/frames"

seeds=1-5
noise=(--odometry groundtruth --rot-bias 0.002 --trans-sigma 0.2 --rot-sigma 0.01)
kitti00="kitti:$data/kitti_poses/00.txt"
kitti02="kitti:$data/kitti_poses/02.txt"

# name: what it is, then ratslam-sim's arguments.
declare -A what args
add() { local name=$1 text=$2; shift 2; what[$name]=$text; args[$name]="$*"; }
add k00 "KITTI 00 (development)" --route "$kitti00"
add k02 "KITTI 02 (development)" --route "$kitti02"
add k00w21 "KITTI 00, another town (world seed 21)" --route "$kitti00" --seed 21
add k02w22 "KITTI 02, another town (world seed 22)" --route "$kitti02" --seed 22
add k00s4 "KITTI 00, 4 facade styles (aliasing)" --route "$kitti00" --styles 4
add k00n8 "KITTI 00, pixel noise 8 grey levels" --route "$kitti00" --pixel-noise 8
add k00l "KITTI 00, lighting swinging +-30% over 5 min" --route "$kitti00" --lighting-change 0.3
add k00dark "KITTI 00, a darker camera (0.6 exposure)" --route "$kitti00" --lighting 0.6
add k02wide "KITTI 02, a 100 degree camera, world seed 31" --route "$kitti02" --fov 100 --seed 31
add k00first "KITTI 00, frames 0-1499 (no revisit)" --route "$kitti00" --count 1500
add g1 "grid 4x3 x 100 m, 4 km" --route grid --route-seed 1
add g2 "grid 3x3 x 120 m, 4.5 km, world 8" --route grid --route-seed 2 --blocks-x 3 --blocks-y 3 --block-size 120 --length 4500 --seed 8
add g3 "grid 5x4 x 80 m, 5 km, world 9" --route grid --route-seed 3 --blocks-x 5 --blocks-y 4 --block-size 80 --length 5000 --seed 9
add g4 "grid 2x2 x 150 m, 3.5 km at 6 m/s, world 10" --route grid --route-seed 4 --blocks-x 2 --blocks-y 2 --block-size 150 --length 3500 --speed 6 --seed 10
add g5 "grid 6x4 x 90 m, 5 km at 8 m/s, world 12" --route grid --route-seed 5 --blocks-x 6 --blocks-y 4 --block-size 90 --length 5000 --speed 8 --seed 12
add g6 "grid 3x2 x 130 m, 4 km, 8 facade styles, world 13" --route grid --route-seed 6 --blocks-x 3 --blocks-y 2 --block-size 130 --length 4000 --styles 8 --seed 13
add gnr "grid 8x8 x 100 m, 5 km, no revisit, world 11" --route grid --route-seed 5 --blocks-x 8 --blocks-y 8 --length 5000 --no-revisit --seed 11
# Held out: written down on 2026-12-23, after the routes above had been looked at and the rule
# was settled, and run only once to judge it (HELD_OUT=1 runs these alone).
add h1 "held out: grid 4x4 x 110 m, 4.5 km, world 41" --route grid --route-seed 11 --blocks-x 4 --blocks-y 4 --block-size 110 --length 4500 --seed 41
add h2 "held out: grid 3x5 x 90 m, 4 km at 7 m/s, world 42" --route grid --route-seed 12 --blocks-x 3 --blocks-y 5 --block-size 90 --length 4000 --speed 7 --seed 42
add h3 "held out: grid 4x3 x 100 m, 4 km, lane wander 2 m, world 43" --route grid --route-seed 13 --lane-wander 2 --seed 43
add h4 "held out: grid 4x3 x 100 m, 4 km, facades 4 m from the lane, world 44" --route grid --route-seed 14 --road-half-width 4 --seed 44
add h5 "held out: KITTI 00, camera 2.5 m high, world 45" --route "$kitti00" --camera-height 2.5 --seed 45
add h6 "held out: KITTI 02, a brighter camera (1.4 exposure), world 46" --route "$kitti02" --lighting 1.4 --seed 46
add h7 "held out: KITTI 00 at 5 Hz (every 2nd pose), world 47" --route "$kitti00" --step 2 --seed 47
add h8 "held out: grid 5x3 x 90 m, 4.5 km, 6 facade styles, pixel noise 5, world 48" --route grid --route-seed 15 --blocks-x 5 --blocks-y 3 --block-size 90 --length 4500 --styles 6 --pixel-noise 5 --seed 48
add h9 "held out: grid 3x3 x 110 m, 4 km, lighting swinging +-20%, world 49" --route grid --route-seed 16 --blocks-x 3 --blocks-y 3 --block-size 110 --length 4000 --lighting-change 0.2 --seed 49
add h10 "held out: grid 5x5 x 70 m, 4 km, a 90 degree camera, world 50" --route grid --route-seed 17 --blocks-x 5 --blocks-y 5 --block-size 70 --length 4000 --fov 90 --seed 50
add h11 "held out: KITTI 02, 4 facade styles, world 52" --route "$kitti02" --styles 4 --seed 52
add hnr "held out: grid 6x6 x 110 m, 4 km, no revisit, world 51" --route grid --route-seed 18 --blocks-x 6 --blocks-y 6 --block-size 110 --length 4000 --no-revisit --seed 51
held_out=(h1 h2 h3 h4 h5 h6 h7 h8 h9 h10 h11 hnr)
order=(k00 k02 k00w21 k02w22 k00s4 k00n8 k00l k00dark k02wide k00first g1 g2 g3 g4 g5 g6 gnr "${held_out[@]}")
[ "${HELD_OUT:-0}" = 1 ] && order=("${held_out[@]}")
read -r -a routes <<<"${ROUTES:-${order[*]}}"

for name in "${routes[@]}"; do
  [ -n "${args[$name]+x}" ] || { echo "generalisation: no route named $name" >&2; exit 2; }
  frames="$out/frames/$name"
  # shellcheck disable=SC2086
  [ -f "$frames/groundtruth.txt" ] || "$sim" ${args[$name]} --out "$frames" --quiet
  echo "== $name: ${what[$name]}"
  for cfg in kitti_sim_one_threshold kitti_sim_two_threshold kitti_sim_adaptive; do
    "$eval_" run --dataset "$frames" --config "$config/$cfg.pbtxt" "${noise[@]}" --odometry-seeds "$seeds" --quiet \
      --out "$out/$name/$cfg" | grep -E "^ +all" | sed "s/^ */  $cfg: /"
  done
  [ "${SWEEP:-1}" = 1 ] || continue
  "$eval_" sweep --dataset "$frames" --config "$config/kitti_sim_two_threshold.pbtxt" "${noise[@]}" \
    --odometry-seeds "$seeds" --sc 0.02:0.12:0.01 --sm 0.02:0.12:0.01 --adaptive --quiet --out "$out/$name/sweep" |
    tail -2 | head -1 | sed "s/^/  sweep: /"
done
# Every route with results so far, in the order above.
for name in "${order[@]}"; do
  [ -d "$out/$name" ] && echo "$name|${what[$name]}"
done >"$out/routes.txt"
python3 "$root/eval/plots/generalisation_table.py" "$out" >"$out/table.md"
# Every route's Fig. 3 with the adaptive mode's point, side by side.
sweeps=() titles=()
while IFS='|' read -r name _; do
  [ -f "$out/$name/sweep/sweep_ate.png" ] && { sweeps+=("$out/$name/sweep/sweep_ate.png"); titles+=("$name"); }
done <"$out/routes.txt"
python3 "$root/eval/plots/ratslam_plots.py" mosaic "$out/sweeps.png" "${sweeps[@]}" --titles "${titles[@]}" \
  --columns 4 2>/dev/null || echo "generalisation: no sweeps.png (python3 with matplotlib is needed)" >&2
echo
echo "table in $out/table.md, the sweeps in $out/sweeps.png"
