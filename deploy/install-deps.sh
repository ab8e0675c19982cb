#!/usr/bin/env bash
# Installs the Debian 12 packages that the build, the tests and the tools need.
# Idempotent: packages already present are left as they are. Needs root (or sudo).
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake ninja-build pkg-config git
  # RPC and serialization
  libgrpc++-dev libgrpc-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  # core math and maps
  libeigen3-dev liboctomap-dev
  # logging, CLI, JSON
  libspdlog-dev libfmt-dev libcli11-dev nlohmann-json3-dev libcpp-httplib-dev
  # the HTTP front (Boost.Beast / Asio, event-driven) and OpenSSL (TLS, salted token hashes)
  libboost-dev libssl-dev
  # compressed data sets (.pcd.xz), decompressed in process
  liblzma-dev
  libzstd-dev  # ScanFrame.points compressed with zstd (common/point_codec.cc)
  librocksdb-dev  # storage: the embedded map store and scan log
  # cluster mode: NATS JetStream (the server for tests and deploy/, the C client for storage/);
  # systemd-analyze checks deploy/cluster's units, curl is deploy/cluster/run-local.sh's probe
  nats-server libnats-dev systemd curl
  # dynamics estimators: OpenCV ml (forest, boosting, SVM), dnn (CNN inference), imgcodecs (plots)
  libopencv-dev
  # CNN training (PyTorch CPU, exported to ONNX; never needed at run time)
  python3-torch python3-numpy
  # OSM localization and routing: libosmium (header-only; XML via expat, PBF via protozero/zlib),
  # GeographicLib (LocalCartesian projection)
  libosmium2-dev libprotozero-dev libexpat1-dev zlib1g-dev libbz2-dev libgeographiclib-dev
  # ROS 1 bags: `mapctl replay FILE.bag` reads them with rosbag_storage (its bag.h needs
  # pluginlib's headers) and the generated message headers; the tests write bags with python3-rosbag
  librosbag-storage-dev pluginlib-dev libsensor-msgs-dev libnav-msgs-dev libtf2-msgs-dev
  python3-rosbag python3-sensor-msgs python3-nav-msgs python3-tf2-msgs
  # ROS 2 bags (rosbag2): sqlite3 storage read with libsqlite3, MCAP with liblz4 / libzstd (and
  # zlib's CRC32), messages with the project's CDR reader; the tests write them with Python's
  # sqlite3 module and compress MCAP chunks with the zstd and lz4 tools
  libsqlite3-dev liblz4-dev zstd lz4
  # tests (GoogleTest; GTest's CMake config also expects GoogleMock)
  libgtest-dev libgmock-dev
  # fuzzing: clang's libFuzzer and sanitizer runtimes (tests/fuzz, built in a second tree)
  clang libclang-rt-14-dev
  # web viewer: build (node, npm from the registry mirror) and browser tests (headless chromium)
  nodejs chromium  # nodejs (NodeSource 20 on this image) ships npm; Debian's npm package conflicts with it
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

install_web_deps() {
  # The web viewer's npm packages, locked by web/package-lock.json.
  if [ -f "$(dirname "$0")/install-web-deps.sh" ]; then bash "$(dirname "$0")/install-web-deps.sh"; fi
}

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  install_web_deps
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
install_web_deps
