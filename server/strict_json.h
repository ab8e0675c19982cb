// JSON documents from outside (the config file, HTTP request bodies) parsed so that a key given
// twice in one object is an error: nlohmann::json keeps the last of duplicate keys silently, and
// a caller who wrote two values must not get one of them without a word.
#pragma once

#include <memory>
#include <set>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace mapserver {

// Parses `text` as one JSON document. Errors are INVALID_ARGUMENT: "invalid JSON: <what and where>"
// or "<path.of.key>: duplicate key" (the path of the first key given twice, objects' keys joined
// by '.'). With `ignore_comments`, /* */ and // comments are allowed.
inline StatusOr<nlohmann::json> ParseJsonRefusingDuplicateKeys(std::string_view text, bool ignore_comments) {
  using nlohmann::json;
  // The parser callback sees every key; one frame per open object or array.
  struct Frame {
    bool is_object;
    std::set<std::string> keys;
    std::string current_key;
  };
  struct Detector {
    std::vector<Frame> frames;
    std::string duplicate;
    std::string CurrentPath() const {
      std::string path;
      for (const Frame& frame : frames) {
        if (frame.is_object) path += (path.empty() ? "" : ".") + frame.current_key;
      }
      return path;
    }
  };
  // The callback is copied into the parser; its state is shared through a pointer.
  auto detector = std::make_shared<Detector>();
  auto callback = [detector](int /*depth*/, json::parse_event_t event, json& parsed) {
    std::vector<Frame>& frames = detector->frames;
    switch (event) {
      case json::parse_event_t::object_start:
        frames.push_back({true, {}, {}});
        break;
      case json::parse_event_t::array_start:
        frames.push_back({false, {}, {}});
        break;
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        if (!frames.empty()) frames.pop_back();
        break;
      case json::parse_event_t::key:
        if (frames.empty()) break;
        frames.back().current_key = parsed.get<std::string>();
        if (!frames.back().keys.insert(frames.back().current_key).second && detector->duplicate.empty()) {
          detector->duplicate = detector->CurrentPath();
        }
        break;
      case json::parse_event_t::value:
        break;
    }
    return true;
  };
  json document;
  try {
    document = json::parse(text, callback, /*allow_exceptions=*/true, ignore_comments);
  } catch (const json::exception& e) {
    // e.what() names the line and column of a syntax error.
    return InvalidArgumentError(std::string("invalid JSON: ") + e.what());
  }
  if (!detector->duplicate.empty()) return InvalidArgumentError(detector->duplicate + ": duplicate key");
  return document;
}

}  // namespace mapserver
