#include "tests/testdata/testdata.h"

#include <stdlib.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <system_error>
#include <vector>

#include "readers/file_util.h"
#include "readers/xz.h"

#ifndef MAPSERVER_DEFAULT_DATA_DIR
#error "MAPSERVER_DEFAULT_DATA_DIR must be defined by the build"
#endif

namespace mapserver::testdata {

std::string DataDir() {
  const char* env = std::getenv("MAPSERVER_DATA_DIR");
  if (env != nullptr && env[0] != '\0') return env;
  return MAPSERVER_DEFAULT_DATA_DIR;
}

std::string DataPath(std::string_view relative) { return DataDir() + "/" + std::string(relative); }

TempDir::TempDir() {
  const char* tmp = std::getenv("TMPDIR");
  std::string base = (tmp != nullptr && tmp[0] != '\0') ? tmp : "/tmp";
  std::string pattern = base + "/mapserver_test_XXXXXX";
  std::vector<char> buffer(pattern.begin(), pattern.end());
  buffer.push_back('\0');
  if (mkdtemp(buffer.data()) != nullptr) {
    path_ = buffer.data();
  } else {
    // Last resort: a name under the current folder's temp path from the filesystem library.
    std::error_code ec;
    path_ = (std::filesystem::temp_directory_path(ec) / "mapserver_test_fallback").string();
    std::filesystem::create_directories(path_, ec);
  }
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

std::string TempDir::File(std::string_view name) const { return path_ + "/" + std::string(name); }

StatusOr<std::string> UnpackXzToDir(const std::string& src, const std::string& dir) {
  StatusOr<std::string> data = readers::ReadFileToString(src);
  if (!data.ok()) return data.status();
  StatusOr<std::string> raw = readers::DecompressXz(*data, src);
  if (!raw.ok()) return raw.status();
  std::string name = std::filesystem::path(src).filename().string();
  if (name.size() > 3 && name.ends_with(".xz")) name.resize(name.size() - 3);
  const std::string dst = dir + "/" + name;
  MAPSERVER_RETURN_IF_ERROR(readers::WriteStringToFile(dst, *raw));
  return dst;
}

Status WriteTruncatedCopy(const std::string& src, const std::string& dst, uint64_t bytes) {
  StatusOr<std::string> data = readers::ReadFileToString(src);
  if (!data.ok()) return data.status();
  if (bytes < data->size()) data->resize(static_cast<size_t>(bytes));
  return readers::WriteStringToFile(dst, *data);
}

StatusOr<std::string> ReadFile(const std::string& path) { return readers::ReadFileToString(path); }

Status WriteFile(const std::string& path, std::string_view content) {
  return readers::WriteStringToFile(path, content);
}

std::string RunShellCommand(const std::string& command, int* status) {
  std::string out;
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) {
    *status = -1;
    return out;
  }
  std::array<char, 4096> buffer{};
  size_t n;
  while ((n = fread(buffer.data(), 1, buffer.size(), pipe)) > 0) out.append(buffer.data(), n);
  *status = pclose(pipe);
  return out;
}

}  // namespace mapserver::testdata
