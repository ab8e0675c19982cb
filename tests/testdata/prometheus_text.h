// The samples of a Prometheus text exposition (as /metrics writes it): "name{labels}" -> value.
// Comment lines (# HELP, # TYPE) and blank lines are skipped. For tests and benchmarks.
#pragma once

#include <map>
#include <sstream>
#include <string>

namespace mapserver::testdata {

inline std::map<std::string, double> PrometheusSamples(const std::string& text) {
  std::map<std::string, double> values;
  std::istringstream lines(text);
  for (std::string line; std::getline(lines, line);) {
    if (line.empty() || line[0] == '#') continue;
    const size_t space = line.rfind(' ');
    if (space == std::string::npos) continue;
    values[line.substr(0, space)] = std::stod(line.substr(space + 1));
  }
  return values;
}

}  // namespace mapserver::testdata
