// Helpers shared by all tests: where the real data lives, temporary folders, and file
// manipulation (unpacking .xz, truncated copies) for failure tests.
// Data is read in place from MAPSERVER_DATA_DIR; nothing is ever copied into the repository.
// Thread-safety: free functions; TempDir is owned by one test.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver::testdata {

// The shared data folder: env MAPSERVER_DATA_DIR when set and non-empty, else the CMake cache
// value compiled in.
std::string DataDir();

// DataDir() + "/" + relative, e.g. DataPath("kitti00-semantic-mini/velodyne/000000.bin").
std::string DataPath(std::string_view relative);

// A fresh, uniquely named folder under $TMPDIR (or /tmp), removed with its contents on
// destruction. Not copyable.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::string& path() const { return path_; }
  // path() + "/" + name.
  std::string File(std::string_view name) const;

 private:
  std::string path_;
};

// Decompresses the xz file `src` into `dir`, named as `src` without its ".xz" suffix.
// Returns the path written.
StatusOr<std::string> UnpackXzToDir(const std::string& src, const std::string& dir);

// Writes the first `bytes` bytes of `src` to `dst` (fewer when `src` is shorter).
Status WriteTruncatedCopy(const std::string& src, const std::string& dst, uint64_t bytes);

// Whole-file helpers for building fixtures.
StatusOr<std::string> ReadFile(const std::string& path);
Status WriteFile(const std::string& path, std::string_view content);

// Runs `command` through the shell and returns its stdout; *status is pclose's wait status
// (0 for a clean exit, -1 when the shell could not start). Append " 2>&1" to capture stderr.
std::string RunShellCommand(const std::string& command, int* status);

}  // namespace mapserver::testdata
