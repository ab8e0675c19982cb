// Assertions shared by the reader tests.
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "common/status.h"

namespace mapserver::readers {

// The status is an error of `code` whose message names `path` and `where` ("offset" / "line").
inline ::testing::AssertionResult IsErrorNaming(const Status& status, StatusCode code,
                                                const std::string& path,
                                                const std::string& where = "offset") {
  if (status.ok()) return ::testing::AssertionFailure() << "status is OK";
  if (status.code() != code) {
    return ::testing::AssertionFailure() << "code " << StatusCodeName(status.code()) << ", expected "
                                         << StatusCodeName(code) << ": " << status.message();
  }
  if (status.message().find(path) == std::string::npos) {
    return ::testing::AssertionFailure() << "message does not name " << path << ": " << status.message();
  }
  if (status.message().find(where) == std::string::npos) {
    return ::testing::AssertionFailure() << "message does not contain '" << where << "': " << status.message();
  }
  return ::testing::AssertionSuccess() << status.message();
}

}  // namespace mapserver::readers
