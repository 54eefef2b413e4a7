#!/bin/sh
# The write_bag.py spec of a ratslam-sim route folder under OpenRatSLAM's topic names: per
# frame, one nav_msgs/Odometry message 1 ms before its PNG image (so each message counts
# over the time since the one before, as OpenRatSLAM integrates it), stamps OFFSET seconds
# after the route's own.
# Usage: route_bag_spec.sh ROUTE_DIR TOPIC_ROOT OFFSET > SPEC
set -eu
route=$1 root=$2 offset=$3
awk -F, -v root="$root" -v dir="$route" -v offset="$offset" '
  function stamp(t) { s = int(t); return sprintf("%d:%09d", s, int((t - s) * 1e9 + 0.5)) }
  NR > 1 {
    t = $1 + offset
    printf "odom %s/odom %s %s %s %s\n", root, stamp(t - 0.001), stamp(t - 0.001), $2, $3
    printf "compressed %s/camera/image/compressed %s %s %s/%06d.png png\n", root, stamp(t), stamp(t), dir, NR - 2
  }' "$route/odometry.csv"
