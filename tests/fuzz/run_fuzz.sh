#!/usr/bin/env bash
# Runs libFuzzer targets of the fuzz tree (build-fuzz, `cmake --preset fuzz && cmake --build
# --preset fuzz`) on seed corpora built from the real data, and reports per target the CPU
# time, the executions, the coverage and any finding. See docs/fuzzing.md.
#
#   tests/fuzz/run_fuzz.sh [--seconds N] [--jobs J] [--build-dir DIR] TARGET|all
#
# --seconds N  libFuzzer's -max_total_time per target (default 60)
# --jobs J     J fuzzing processes per target (-jobs=J -workers=J; default 1)
# TARGET       one of build-fuzz/fuzz_targets.txt, or `all` for each of them, one after another
#
# Per target, under the build tree: corpus/<target>/seeds (rebuilt from the real data when
# missing or older than the seed tool or this script), corpus/<target>/work (what the runs
# found, kept between runs), findings/<target>/ (crash-, leak-, timeout-, oom- inputs),
# logs/<target>/ (libFuzzer's output) and one line per run in fuzz_runs.tsv.
# The real data (MAPSERVER_DATA_DIR, default ../shared/data) is only read, never copied into
# the repository. Exit status: 0 when no target found anything, 1 when one did, 2 on misuse.
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
seconds=60
jobs=1
build="$repo/build-fuzz"
targets=()
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --build-dir) build=$(cd "$2" && pwd); shift 2 ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    -*) echo "run_fuzz: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done
data=${MAPSERVER_DATA_DIR:-"$repo/../shared/data"}
tool="$build/bin/fuzz_seed_tool"
if [ ${#targets[@]} -ne 1 ]; then echo "usage: run_fuzz.sh [--seconds N] [--jobs J] TARGET|all" >&2; exit 2; fi
if [ ! -f "$build/fuzz_targets.txt" ]; then
  echo "run_fuzz: no fuzz tree in $build (cmake --preset fuzz && cmake --build --preset fuzz)" >&2
  exit 2
fi
if [ ! -d "$data" ]; then echo "run_fuzz: no real data in $data (set MAPSERVER_DATA_DIR)" >&2; exit 2; fi
if [ "${targets[0]}" = all ]; then mapfile -t targets < "$build/fuzz_targets.txt"; fi

# --- Seeds, one function per target: seeds_<target> OUT_DIR. A selector byte in front of a file
# picks the parser or mode in targets that have several (see each *_fuzzer.cc).

# Copies `src` to `dst` with the byte `hex` (e.g. 03) in front.
with_selector() { { printf "\\x$1"; cat "$2"; } > "$3"; }

seeds_scan_frame_fuzzer() {
  for k in 64 512; do
    "$tool" frames "$1" "$k" "$data/kitti00-semantic-mini" "$data/gps/kitti_raw_oxts/2011_10_03_drive_0027_oxts"
  done
}
max_len_scan_frame_fuzzer=16384

seeds_pcd_fuzzer() {
  "$tool" pcd "$1" 200 "$data"/kitti-tracking-0000/pcd/00000000{54,99}.pcd.xz "$data"/kitti-tracking-0000/pcd/0000000153.pcd.xz
}
max_len_pcd_fuzzer=16384

seeds_ply_fuzzer() {
  "$tool" ply "$1" 200 "$data/kitti00-semantic-mini/velodyne/000000.bin" "$data/kitti-object-2frames/velodyne/000002.bin"
}
max_len_ply_fuzzer=16384

seeds_kitti_fuzzer() {
  local out=$1 tmp f i=0
  tmp=$(mktemp -d)
  # 0: the first 256 points of real scans
  for f in "$data/kitti00-semantic-mini/velodyne/000000.bin" "$data"/kitti-object-2frames/velodyne/*.bin; do
    head -c 4096 "$f" > "$tmp/bin"; with_selector 00 "$tmp/bin" "$out/velodyne-$((i++))"
  done
  # 1, 2: OXTS data lines (every 500th of the long drives, every 25th of the short ones) and
  # the first 20 lines of each timestamps.txt
  for d in "$data"/gps/kitti_raw_oxts/*_oxts "$data"/kitti-tracking-0000/oxts_* "$data"/squeezeseg-kitti-raw/oxts_*; do
    local step=25; [ "$(ls "$d/data" | wc -l)" -gt 1000 ] && step=500
    ls "$d/data" | awk -v s=$step 'NR % s == 1' | while read -r n; do
      with_selector 01 "$d/data/$n" "$out/oxts-$(basename "$d")-$n"
    done
    head -n 20 "$d/timestamps.txt" > "$tmp/ts"; with_selector 02 "$tmp/ts" "$out/timestamps-$(basename "$d")"
  done
  # 3, 4: object / tracking calibration and object labels, whole files
  for f in "$data"/kitti-object-2frames/calib/*.txt "$data"/kitti-tracking-0000/calib/*.txt; do
    with_selector 03 "$f" "$out/calib-$((i++))"
  done
  for f in "$data"/kitti-object-2frames/label_2/*.txt; do with_selector 04 "$f" "$out/objects-$((i++))"; done
  # 5: tracking labels, two 40-line pieces (frames 0-5 and the middle of the sequence)
  head -n 40 "$data/kitti-tracking-0000/label_02/0000.txt" > "$tmp/l0"; with_selector 05 "$tmp/l0" "$out/tracking-head"
  sed -n '1000,1039p' "$data/kitti-tracking-0000/label_02/0000.txt" > "$tmp/l1"; with_selector 05 "$tmp/l1" "$out/tracking-middle"
  # 6, 7: odometry poses and calib, whole files
  with_selector 06 "$data/kitti00-semantic-mini/poses.txt" "$out/odometry-poses"
  with_selector 07 "$data/kitti00-semantic-mini/calib.txt" "$out/odometry-calib"
  # 8: SemanticKITTI labels, the first and the last 256 of frame 0
  head -c 1024 "$data/kitti00-semantic-mini/labels/000000.label" > "$tmp/s0"; with_selector 08 "$tmp/s0" "$out/semantic-head"
  tail -c 1024 "$data/kitti00-semantic-mini/labels/000000.label" > "$tmp/s1"; with_selector 08 "$tmp/s1" "$out/semantic-tail"
  rm -rf "$tmp"
}
max_len_kitti_fuzzer=8192

seeds_osm_import_fuzzer() {
  local tmp f
  tmp=$(mktemp -d)
  "$tool" osm "$tmp" 8 49152 "$data/osm/OSM_2011_09_30_drive_0028_small.xml"
  "$tool" osm "$tmp" 24 49152 "$data/osm/monaco.osm.pbf"
  for f in "$tmp"/*.osm; do with_selector 00 "$f" "$1/$(basename "$f")"; done
  for f in "$tmp"/*.osm.pbf; do with_selector 01 "$f" "$1/$(basename "$f")"; done
  rm -rf "$tmp"
}
max_len_osm_import_fuzzer=49153

seeds_block_codec_fuzzer() {
  local tmp f
  tmp=$(mktemp -d)
  "$tool" blocks "$tmp" 16384 "$data/kitti00-semantic-mini"
  for f in "$tmp"/*.bin; do with_selector 01 "$f" "$1/$(basename "$f" .bin)"; done
  # The same few blocks as they are (checksum kept) and under the other configs.
  for f in $(ls "$tmp"/*.bin | head -n 4); do
    for s in 00 03 05 07; do with_selector "$s" "$f" "$1/$(basename "$f" .bin)-$s"; done
  done
  rm -rf "$tmp"
}
max_len_block_codec_fuzzer=16385

seeds_ros2_bag_fuzzer() {
  local out=$1 tmp c
  tmp=$(mktemp -d)
  # odd: MCAP files of the first 2 real tracking frames cut to 200 points, with /tf, fixes and
  # IMU orientations, chunks uncompressed, zstd and lz4 (client/kitti_to_rosbag.py)
  for c in none zstd lz4; do
    /usr/bin/python3 "$repo/client/kitti_to_rosbag.py" "$data/kitti-tracking-0000" "$tmp/mcap_$c" --count 2 \
      --max-points 200 --format ros2-mcap --compression "$c" >/dev/null
    with_selector 01 "$tmp/mcap_$c/mcap_${c}_0.mcap" "$out/mcap-$c"
  done
  # even: the CDR bytes of those clouds, from the same frames written as a sqlite3 bag
  /usr/bin/python3 "$repo/client/kitti_to_rosbag.py" "$data/kitti-tracking-0000" "$tmp/db" --count 2 \
    --max-points 200 --format ros2 >/dev/null
  /usr/bin/python3 - "$tmp/db/db_0.db3" "$out" <<'PY'
import sqlite3, sys
db = sqlite3.connect(sys.argv[1])
query = "SELECT m.id, m.data FROM messages m JOIN topics t ON t.id = m.topic_id WHERE t.type LIKE '%PointCloud2'"
for i, data in db.execute(query):
    with open("%s/cloud-%d" % (sys.argv[2], i), "wb") as f:
        f.write(b"\x00" + data)
PY
  rm -rf "$tmp"
}
max_len_ros2_bag_fuzzer=16384

seeds_config_fuzzer() {
  cp "$repo/deploy/mapserver.example.json" "$1/mapserver.example.json"
  # The JSON documents of the config tests (their raw string literals that hold an object).
  local i=0
  while IFS= read -r -d '' doc; do
    printf '%s' "$doc" > "$1/config_test-$((i++)).json"
  done < <(perl -0777 -ne 'while (/R"\((\s*(?:\/\/[^\n]*\n\s*)*\{.*?)\)"/sg) { print "$1\0" }' \
             "$repo/tests/integration/config_test.cc" "$repo/tests/integration/startup_test.cc")
}
max_len_config_fuzzer=8192

seeds_http_params_fuzzer() {
  # The request targets the HTTP tests send (each quoted "/api/v1/..." or "/healthz..." string).
  local i=0
  while IFS= read -r target; do
    printf '%s' "$target" > "$1/test-target-$((i++))"
  done < <(grep -ohE '"/(api/v1|healthz|readyz|metrics)[^" ]*"' "$repo"/tests/server/*.cc "$repo"/tests/integration/*.cc \
             | tr -d '"' | sort -u)
  # Boxes around poses of the real KITTI odometry sequence (every 500th; camera frame [m]).
  local poses
  for poses in "$data"/*/poses.txt; do
    [ -f "$poses" ] || continue
    awk -v n="$i" -v dir="$1" 'NR % 500 == 1 {
      x = $4; y = $8; z = $12;
      printf "/api/v1/maps/kitti00/region?box=%.2f,%.2f,%.2f,%.2f,%.2f,%.2f&lod=1&types=static,moving", \
        x - 20, y - 5, z - 20, x + 20, y + 5, z + 20 > (dir "/kitti-region-" n "-" NR)
      printf "/api/v1/maps/kitti00/costmap?box=%.2f,%.2f,%.2f,%.2f&z=-2,2&resolution=0.5", \
        x - 20, z - 20, x + 20, z + 20 > (dir "/kitti-costmap-" n "-" NR)
    }' "$poses"
    i=$((i + 1))
  done
}
max_len_http_params_fuzzer=4096

# --- Regression inputs: the findings of docs/fuzzing.md as minimal SYNTHETIC inputs (written
# here, not taken from the data), added to the seeds so that every run, the 30 s CI runs
# included, replays them under the sanitizers: regressions_<target> OUT_DIR, optional.

regressions_ply_fuzzer() {
  printf 'ply\nformat ascii 1.0\nelement vertex 040029299999\nelement other 1\nproperty float x\nend_header\n1\n' \
    > "$1/regression-element-without-properties"
  printf '%b' 'ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n' \
    'property list uchar int ids\nend_header\n1 2 3 1.1e114 7\n' > "$1/regression-list-count-1e114"
}

regressions_block_codec_fuzzer() {
  # Selector 1 (checksum fixed up), then block (0,0,0), version 1, last scan 1, cell 0 known and
  # rich: older part empty, totals {hits 0, misses -3.56262e24, static 0, length 1}, one window
  # entry (miss histogram) and its side {0 hits, 1 miss, 0, 1 m, scan 1}, 4 checksum bytes.
  perl -e 'print pack("C C l<3 Q< V Q<8 V C V d<5 f<4 V C f<5 f<4 V V",
      1, 1, 0, 0, 0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1,
      1, 0, 0, 0, 0, 0, 0, 0, -3.56262e24, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0, 1, 0, 1, 1, 0)' \
    > "$1/regression-negative-miss-total"
}

regressions_osm_import_fuzzer() {
  # Selector 1 (.osm.pbf), a BlobHeader of 2 bytes {datasize = 5} without a type, 5 bytes.
  printf '\x01\x00\x00\x00\x02\x18\x05\x01\x02\x03\x04\x05' > "$1/regression-pbf-blob-header-without-type"
}

regressions_ros2_bag_fuzzer() {
  # Selector 0 (a CDR cloud): 4,000,000,000 rows, no columns, row_step 0, no data (it looped over
  # the rows in ScanFromCloud); and a FLOAT64 point beyond float range.
  /usr/bin/python3 - "$1" "$repo/client" <<'PY'
import sys
sys.path.insert(0, sys.argv[2])
from ros2bag_writer import serialize
from sensor_msgs.msg import PointCloud2, PointField
m = PointCloud2()
m.height, m.width, m.point_step, m.row_step, m.data = 4000000000, 0, 12, 0, b""
m.fields = [PointField(n, 4 * i, PointField.FLOAT32, 1) for i, n in enumerate("xyz")]
with open(sys.argv[1] + "/regression-rows-without-columns", "wb") as f:
    f.write(b"\x00" + serialize(m))
# Two FLOAT64 points, the first with x = 1e300: finite as a double, infinite as a float (it
# reached the Scan as an infinite point).
import struct
m.height, m.width, m.point_step, m.row_step = 1, 2, 24, 48
m.fields = [PointField(n, 8 * i, PointField.FLOAT64, 1) for i, n in enumerate("xyz")]
m.data = struct.pack("<6d", 1e300, 2.0, 3.0, 4.0, 5.0, 6.0)
with open(sys.argv[1] + "/regression-float64-beyond-float-range", "wb") as f:
    f.write(b"\x00" + serialize(m))
PY
}

# --- Running.

# Rebuilds the seeds of `target` when they are missing or older than the tool or this script.
build_seeds() {
  local target=$1 dir="$build/corpus/$1/seeds"
  if [ -f "$dir/.stamp" ] && [ "$dir/.stamp" -nt "$tool" ] && [ "$dir/.stamp" -nt "${BASH_SOURCE[0]}" ]; then return; fi
  rm -rf "$dir"; mkdir -p "$dir"
  "seeds_$target" "$dir"
  if declare -F "regressions_$target" >/dev/null; then "regressions_$target" "$dir"; fi
  touch "$dir/.stamp"
}

# Sum over the logs `$2...` of the last value of the final-stats counter `$1` in each (e.g.
# stat::number_of_executed_units; a crash after the final stats prints them a second time).
stat_sum() {
  local key=$1; shift
  awk -v k="$key:" 'FNR == 1 && NR > 1 { s += v; v = 0 } $1 == k { v = $2 } END { print s + v }' "$@" 2>/dev/null || echo 0
}

# The OSM and timestamp targets hand each input to the reader through a scratch file (see
# fuzz_check.h); memory-backed /dev/shm keeps that off the disk.
scratch_dir=${TMPDIR:-/tmp}
if [ -d /dev/shm ] && [ -w /dev/shm ]; then scratch_dir=/dev/shm; fi

found_any=0
for target in "${targets[@]}"; do
  bin="$build/bin/$target"
  if [ ! -x "$bin" ] || ! declare -F "seeds_$target" >/dev/null; then
    echo "run_fuzz: unknown target $target (have: $(tr '\n' ' ' < "$build/fuzz_targets.txt"))" >&2
    exit 2
  fi
  build_seeds "$target"
  seeds="$build/corpus/$target/seeds"
  work="$build/corpus/$target/work"
  findings="$build/findings/$target"
  logs="$build/logs/$target"
  mkdir -p "$work" "$findings"
  rm -rf "$logs"; mkdir -p "$logs"
  max_len_var="max_len_$target"
  max_len=${!max_len_var:-16384}
  flags=(-max_total_time="$seconds" -max_len="$max_len" -timeout=10 -rss_limit_mb=2048
         -print_final_stats=1 -artifact_prefix="$findings/")
  if [ "$jobs" -gt 1 ]; then flags+=(-jobs="$jobs" -workers="$jobs"); fi
  marker="$logs/.start"; touch "$marker"
  echo "== $target: $seconds s, $jobs job(s), seeds $(ls "$seeds" | wc -l), corpus $(ls "$work" | wc -l)"
  TIMEFORMAT='%3U %3S'
  rc=0
  { time (cd "$logs" && TMPDIR="$scratch_dir" UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 "$bin" "${flags[@]}" "$work" "$seeds" \
          > "$logs/fuzz.log" 2>&1); } 2> "$logs/time" || rc=$?
  read -r user_s sys_s < "$logs/time"
  cpu_s=$(awk -v u="$user_s" -v s="$sys_s" 'BEGIN { printf "%.1f", u + s }')
  execs=$(stat_sum stat::number_of_executed_units "$logs"/*.log)
  rss=$(stat_sum stat::peak_rss_mb "$logs"/*.log)
  last=$(grep -h -E '(DONE|pulse|NEW|REDUCE|INITED) +cov:' "$logs"/*.log | tail -n 1 || true)
  # Coverage of the whole corpus after the run: one pass over it, no mutation.
  (cd "$logs" && TMPDIR="$scratch_dir" "$bin" -runs=0 -max_len="$max_len" "$work" "$seeds" > "$logs/corpus.log" 2>&1) || true
  corpus_cov=$(grep -E 'INITED +cov:' "$logs/corpus.log" | tail -n 1 | sed -E 's/.*(cov: [0-9]+ ft: [0-9]+).*/\1/')
  new_findings=$(find "$findings" -type f -newer "$marker" | sort)
  echo "   cpu_s=$cpu_s execs=$execs exit=$rc peak_rss_mb=$rss"
  echo "   last status: ${last:-none}"
  echo "   corpus after the run: ${corpus_cov:-?} ($(ls "$work" | wc -l) inputs in $work)"
  if [ -n "$new_findings" ] || [ "$rc" -ne 0 ]; then
    found_any=1
    echo "   FINDING (exit $rc): ${new_findings:-no artifact written}"
    grep -h -E -m 3 'ERROR: |runtime error|fuzz property violated|undocumented error' "$logs"/*.log | sed 's/^/     /' || true
    echo "   log: $logs/fuzz.log"
  else
    echo "   findings: none"
  fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$(date -u +%FT%TZ)" "$target" "$seconds" "$jobs" "$cpu_s" "$execs" \
    "${corpus_cov:-?}" "$rc" "$(echo "$new_findings" | xargs -r -n1 basename | tr '\n' ' ')" >> "$build/fuzz_runs.tsv"
done
exit "$found_any"
