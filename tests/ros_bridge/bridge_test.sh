#!/bin/sh
# ratslam-ros-bridge with real ROS 1 tooling: Debian's roscore on a free port, a bag of a
# ratslam-sim route (recorded with write_bag.py under OpenRatSLAM's topic names) played
# with `rosbag play`, the bridge streaming it to a real ratslam-server, and `rosbag record`
# taking what the bridge publishes. Mid-bag the server is killed (SIGKILL) and started
# again on the same address and database: the bridge must reconnect and resume.
# Checks: poses, odometry, markers and landmark events come back on their topics; every
# landmark the bridge reported created is in the server's map (the one frame in flight
# at the kill may add one more); the bridge resumed its session.
# Usage: bridge_test.sh RATSLAM_ROS_BRIDGE RATSLAM_SERVER RATSLAM_CLIENT RATSLAM_SIM PYTHON SOURCE_DIR WORKDIR
set -eu
bridge=$1 server=$2 client=$3 sim=$4 python=$5 src=$6 dir=$7
rm -rf "$dir" && mkdir -p "$dir"
fail() {
  echo "FAILED: $*"
  for log in server.log server2.log bridge.log core.log; do
    [ -f "$dir/$log" ] && { echo "--- $log"; tail -n 40 "$dir/$log"; }
  done
  exit 1
}
pids="" core_pid=""
cleanup() {
  for p in $pids; do kill -9 "$p" 2> /dev/null || true; done
  # roscore ends the master and rosout it started on SIGINT; SIGKILL would leave them.
  if [ -n "$core_pid" ]; then
    kill -INT "$core_pid" 2> /dev/null || true
    for _ in $(seq 100); do kill -0 "$core_pid" 2> /dev/null || break; sleep 0.1; done
    kill -9 "$core_pid" 2> /dev/null || true
  fi
}
trap cleanup EXIT

# ROS's state in the test's folder; the master on a free port.
export ROS_HOME="$dir/ros" ROS_LOG_DIR="$dir/ros/log" ROS_IP=127.0.0.1
port=$("$python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export ROS_MASTER_URI="http://127.0.0.1:$port"
roscore -p "$port" > "$dir/core.log" 2>&1 &
core_pid=$!

# The route: 300 frames at 5 Hz (60 s of bag), odometry just before each image.
"$sim" --route loop --laps 2 --out "$dir/route" --count 300 --quiet > /dev/null || fail "ratslam-sim"
sh "$src/tests/eval/route_bag_spec.sh" "$dir/route" /robot 1000 > "$dir/spec" || fail "route_bag_spec.sh"
"$python" "$src/tests/eval/write_bag.py" "$dir/spec" "$dir/route.bag" lz4 || fail "write_bag.py"

# The server checkpoints agent states every 10 frames, so that a killed one has one to resume.
printf 'store { checkpoint_every_frames: 10 }\n' > "$dir/server.pbtxt"
"$server" --config "$dir/server.pbtxt" --listen 127.0.0.1:0 --db "$dir/maps.db" > "$dir/server.log" 2>&1 &
server_pid=$!
pids="$pids $server_pid"
addr=
for _ in $(seq 100); do
  addr=$(sed -n 's/^listening on //p' "$dir/server.log")
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "$addr" ] || fail "the server did not say where it listens"
"$client" --server "$addr" maps create fleet --config "$src/config/sim_loop.pbtxt" > /dev/null || fail "maps create"

for _ in $(seq 150); do rostopic list > /dev/null 2>&1 && break; sleep 0.2; done
rostopic list > /dev/null 2>&1 || fail "roscore did not start"
topics="/robot/ExperienceMap/RobotPose /robot/ExperienceMap/RobotOdom /robot/ExperienceMap/MapMarker /robot/LocalView/Landmark"
# shellcheck disable=SC2086 # one argument per topic
rosbag record -O "$dir/out.bag" $topics > "$dir/record.log" 2>&1 &
record_pid=$!
pids="$pids $record_pid"
"$bridge" _server:="$addr" _map:=fleet _topic_root:=robot _client_name:=robot1 _reconnect_seconds:=0.2 \
  _graph_seconds:=0.5 > "$dir/bridge.log" 2>&1 &
bridge_pid=$!
pids="$pids $bridge_pid"
# Both subscribed before the bag plays.
for _ in $(seq 150); do
  rostopic info /robot/odom 2> /dev/null | grep -q ratslam_ros_bridge &&
    rostopic info /robot/LocalView/Landmark 2> /dev/null | grep -q record && break
  sleep 0.2
done
rostopic info /robot/odom 2> /dev/null | grep -q ratslam_ros_bridge || fail "the bridge did not subscribe"

# Twice real time: 30 s. The server goes down after 8 s and is started again 1 s later.
rosbag play -q -r 2 "$dir/route.bag" > "$dir/play.log" 2>&1 &
play_pid=$!
pids="$pids $play_pid"
sleep 8
kill -9 "$server_pid"
wait "$server_pid" 2> /dev/null || true
sleep 1
"$server" --config "$dir/server.pbtxt" --listen "$addr" --db "$dir/maps.db" > "$dir/server2.log" 2>&1 &
server_pid=$!
pids="$pids $server_pid"
wait "$play_pid" || fail "rosbag play: $(cat "$dir/play.log")"
sleep 2  # the last frames' replies, and a last graph

kill -INT "$bridge_pid"
wait "$bridge_pid" || fail "the bridge did not exit cleanly"
kill -INT "$record_pid"
wait "$record_pid" 2> /dev/null || true

grep -q "session 1 on map 'fleet'" "$dir/bridge.log" || fail "no first session"
grep -q "resuming session" "$dir/bridge.log" || fail "the bridge did not resume after the restart"
# What came back on the topics, and what the server's map holds.
stats=$("$client" --server "$addr" stats fleet) || fail "stats"
landmarks=$(echo "$stats" | sed -n 's/^ *landmarks *\([0-9][0-9]*\).*/\1/p' | head -n 1)
[ -n "$landmarks" ] || fail "no landmark count in: $stats"
"$python" - "$dir/out.bag" "$landmarks" << 'EOF' || fail "what the bridge published"
import json, sys
import rosbag
bag = rosbag.Bag(sys.argv[1])
landmarks = int(sys.argv[2])
counts = {t: i.message_count for t, i in bag.get_type_and_topic_info().topics.items()}
print("published:", counts, "server landmarks:", landmarks)
# 300 frames; about 30 of them (the server's 1 s down and start, the bridge's reconnect
# at 10 frames/s) go while the server is away.
assert counts.get("/robot/ExperienceMap/RobotPose", 0) > 200, counts
assert counts.get("/robot/ExperienceMap/RobotOdom", 0) == counts["/robot/ExperienceMap/RobotPose"], counts
assert counts.get("/robot/ExperienceMap/MapMarker", 0) >= 2, counts
events = [json.loads(m.data) for _, m, _ in bag.read_messages(topics=["/robot/LocalView/Landmark"])]
assert len(events) == counts["/robot/ExperienceMap/RobotPose"], (len(events), counts)
created = {e["id"] for e in events if e["landmark"] == "created"}
assert created, "no landmark created"
# Every landmark reported created is committed; the frame in flight at the kill may be too.
assert len(created) <= landmarks <= len(created) + 1, (len(created), landmarks)
stamps = [e["stamp"] for e in events]
assert stamps == sorted(stamps), "poses out of order"
EOF
echo "ros bridge works"
