// Where a trained model for a given sensor lies in a model folder (issue 19): models trained for
// a sensor of R beams are named `<stem>_<R>rows<ext>` beside the default `<stem><ext>`.
#pragma once

#include <filesystem>
#include <string>
#include <system_error>

namespace mapserver {

// `<dir>/<stem>_<rows>rows<ext>` where that file exists, else `<dir>/<stem><ext>`.
inline std::string PerSensorModelPath(const std::string& dir, const std::string& stem, const std::string& ext,
                                      int rows) {
  const std::string per_sensor = dir + "/" + stem + "_" + std::to_string(rows) + "rows" + ext;
  std::error_code ec;
  return std::filesystem::is_regular_file(per_sensor, ec) ? per_sensor : dir + "/" + stem + ext;
}

}  // namespace mapserver
