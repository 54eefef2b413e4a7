#!/bin/sh
# ratslam-eval run --db and ratslam-map end to end on a real database file.
# Usage: ratslam_map_cli_test.sh RATSLAM_EVAL RATSLAM_MAP CONFIG WORKDIR
set -eu
eval_tool=$1 map_tool=$2 config=$3 dir=$4
rm -rf "$dir" && mkdir -p "$dir"
db=$dir/maps.db
fail() { echo "FAILED: $*"; exit 1; }
expect() {  # expect STATUS PATTERN COMMAND...: the exit status and a line of the output
  want=$1 pattern=$2; shift 2
  set +e; out=$("$@" 2>&1); got=$?; set -e
  [ "$got" = "$want" ] || fail "exit $got (not $want) from: $* -> $out"
  echo "$out" | grep -q -- "$pattern" || fail "no '$pattern' from: $* -> $out"
}

expect 0 "new map 'loop'" "$eval_tool" run --config "$config" --db "$db" --map loop --every 0 --quiet
expect 0 "stored *map 'loop'" "$eval_tool" run --config "$config" --db "$db" --map loop --every 0 --quiet
expect 0 "continuing map 'loop' of $db: 42 landmarks" "$eval_tool" run --db "$db" --map loop --every 0 --quiet
expect 0 "^loop  *4[2-9] " "$map_tool" --db "$db" list
expect 0 "sessions      3, 0 open" "$map_tool" --db "$db" info loop
expect 0 "places        [0-9][0-9]* (" "$map_tool" --db "$db" info loop
expect 0 "vt_create_threshold: 0.06" "$map_tool" --db "$db" info loop --options
expect 0 ": ok (1 maps" "$map_tool" --db "$db" check
expect 0 "exported map 'loop'" "$map_tool" --db "$db" export loop "$dir/loop.db"
expect 2 "already exists; export never overwrites" "$map_tool" --db "$db" export loop "$dir/loop.db"
expect 2 "already exists here" "$map_tool" --db "$db" import "$dir/loop.db"
expect 0 "imported map 'copy'" "$map_tool" --db "$db" import "$dir/loop.db" --as copy
expect 0 "imported map 'loop'" "$map_tool" --db "$dir/fresh.db" import "$dir/loop.db"
expect 0 ": ok (1 maps" "$map_tool" --db "$dir/fresh.db" check
expect 0 "deleted map 'copy'" "$map_tool" --db "$db" delete copy
expect 2 "no map named 'copy'" "$map_tool" --db "$db" info copy
expect 0 "vacuumed" "$map_tool" --db "$db" vacuum
expect 2 "no map database at" "$map_tool" --db "$dir/missing.db" list
[ ! -e "$dir/missing.db" ] || fail "a read created $dir/missing.db"
echo "not a database" > "$dir/notes.txt"
expect 2 "not a database" "$map_tool" --db "$dir/notes.txt" list
expect 2 "not a RatSLAM map database\|not a database" "$eval_tool" run --db "$dir/notes.txt" --every 0 --quiet
grep -q "not a database" "$dir/notes.txt" || fail "notes.txt was changed"
# A session resumed from another: info counts the frames it added, not the agent's total.
halves=$dir/halves.db
expect 0 "new map 'halves'" "$eval_tool" run --config "$config" --db "$halves" --map halves --count 300 --every 0 --quiet
expect 0 "resuming session 1 (after 300 frames)" \
  "$eval_tool" run --config "$config" --db "$halves" --map halves --first 300 --resume --every 0 --quiet
expect 0 " 449  saved, resumed 1" "$map_tool" --db "$halves" info halves
# A map mapped before places existed (its places deleted here): rebuild-places gives a
# one-threshold map places from its experiences, and refuses a two-threshold one.
sed -e '/vt_create_threshold/d' -e 's/vt_recognize_threshold:/vt_match_threshold:/' "$config" > "$dir/one.pbtxt"
old=$dir/old.db
expect 0 "new map 'one'" "$eval_tool" run --config "$dir/one.pbtxt" --db "$old" --map one --every 0 --quiet
expect 0 "new map 'two'" "$eval_tool" run --config "$config" --db "$old" --map two --every 0 --quiet
sqlite3 "$old" "DELETE FROM places;"
expect 0 "places        none: mapped before there were places (ratslam-map rebuild-places" "$map_tool" --db "$old" info one
expect 0 "rebuilt [1-9][0-9]* places for map 'one'" "$map_tool" --db "$old" rebuild-places one
expect 0 "places        [1-9][0-9]* (" "$map_tool" --db "$old" info one
expect 2 "has a place index already" "$map_tool" --db "$old" rebuild-places one
expect 0 "localised by its landmarks until mapped again" "$map_tool" --db "$old" info two
expect 2 "thresholds leave a gap" "$map_tool" --db "$old" rebuild-places two
expect 0 ": ok (2 maps" "$map_tool" --db "$old" check
# Damage found by check: exit status 1 and the problem named.
sqlite3 "$db" "PRAGMA foreign_keys = OFF; DELETE FROM templates WHERE id = 3;"
expect 1 "templates ids are not dense" "$map_tool" --db "$db" check
echo "ratslam-map works"
