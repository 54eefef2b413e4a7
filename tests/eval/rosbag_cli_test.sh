#!/bin/sh
# A ROS 1 bag through the programs, as a user runs one: ratslam-sim renders a route,
# write_bag.py records it under OpenRatSLAM's topic names (PNG images, odometry at the
# frame rate), then ratslam-eval runs the bag (topic root from --topic-root, and from
# an OpenRatSLAM INI), and ratslam-client streams it to a ratslam-server map.
# (156 rows: the iRat crop keeps 150.)
# Usage: rosbag_cli_test.sh RATSLAM_SIM RATSLAM_EVAL RATSLAM_SERVER RATSLAM_CLIENT PYTHON SOURCE_DIR WORKDIR
set -eu
sim=$1 eval=$2 server=$3 client=$4 python=$5 src=$6 dir=$7
rm -rf "$dir" && mkdir -p "$dir"
fail() { echo "FAILED: $*"; [ -f "$dir/server.log" ] && cat "$dir/server.log"; exit 1; }

"$sim" --route loop --out "$dir/route" --count 150 --width 208 --height 156 --quiet > /dev/null || fail "ratslam-sim"
sh "$src/tests/eval/route_bag_spec.sh" "$dir/route" /irat_red 100 > "$dir/spec" || fail "route_bag_spec.sh"
# Beside the route's groundtruth.txt (100 s later on the bag's clock: shift it too).
awk '/^#/ { print; next } { $1 = $1 + 100; print }' "$dir/route/groundtruth.txt" > "$dir/groundtruth.txt"
"$python" "$src/tests/eval/write_bag.py" "$dir/spec" "$dir/loop.bag" lz4 || fail "write_bag.py"

out=$("$eval" run --dataset "$dir/loop.bag" --topic-root irat_red --config "$src/config/sim_loop.pbtxt" --every 0 --quiet 2>&1) ||
  fail "ratslam-eval run: $out"
echo "$out" | grep -q "rosbag dataset $dir/loop.bag: 150 frames, images from /irat_red/camera/image/compressed, its own odometry from /irat_red/odom, with ground truth" ||
  fail "the bag was not read as recorded: $out"
echo "$out" | grep -Eq "landmarks +[1-9][0-9]* \(frames" || fail "no landmarks: $out"
echo "$out" | grep -q "poses as reported online" || fail "no error against the ground truth beside the bag: $out"

# OpenRatSLAM's iRat INI names the topic root itself ([general] topic_root=irat_red).
out=$("$eval" run --dataset "$dir/loop.bag" --config "$src/config/openratslam/irat.ini" --count 20 --every 0 --quiet 2>&1) ||
  fail "ratslam-eval run with the INI: $out"
echo "$out" | grep -q "20 frames, images from /irat_red/camera/image/compressed" || fail "the INI's topic root: $out"
# A topic that is not there is named, with what the bag has.
out=$("$eval" run --dataset "$dir/loop.bag" --topic-root irat_red --odom-topic /wheels --every 0 --quiet 2>&1) &&
  fail "a missing topic was accepted: $out"
echo "$out" | grep -q "loop.bag has no odometry topic /wheels; it has /irat_red/odom (nav_msgs/Odometry)" ||
  fail "the missing topic is not named: $out"

"$server" --listen 127.0.0.1:0 --db "$dir/maps.db" > "$dir/server.log" 2>&1 &
pid=$!
trap 'kill "$pid" 2> /dev/null || true' EXIT
addr=
for _ in $(seq 100); do
  addr=$(sed -n 's/^listening on //p' "$dir/server.log")
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "$addr" ] || fail "the server did not say where it listens"
"$client" --server "$addr" maps create bag --config "$src/config/sim_loop.pbtxt" > /dev/null || fail "create"
out=$("$client" --server "$addr" stream --map bag --dataset "$dir/loop.bag" --topic-root irat_red --quiet 2>&1) ||
  fail "ratslam-client stream: $out"
echo "$out" | grep -q "150 of 150 answered" || fail "not every frame of the bag was answered: $out"
echo "rosbag programs work"
