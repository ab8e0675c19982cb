#include "readers/file_util.h"

#include <charconv>
#include <filesystem>
#include <fstream>
#include <system_error>

namespace mapserver::readers {

StatusOr<std::string> ReadFileToString(const std::string& path) {
  std::error_code ec;
  const std::filesystem::file_status st = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(st)) {
    return NotFoundError(path + ": no such file (at byte offset 0)");
  }
  if (!std::filesystem::is_regular_file(st)) {
    return InvalidArgumentError(path + ": not a regular file (at byte offset 0)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(path + ": cannot open for reading (at byte offset 0)");
  const uintmax_t size = std::filesystem::file_size(path, ec);
  std::string data;
  if (!ec) data.reserve(static_cast<size_t>(size));
  char buffer[1 << 16];
  while (in) {
    in.read(buffer, sizeof(buffer));
    data.append(buffer, static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) {
    return DataLossError(path + ": read failed at byte offset " + std::to_string(data.size()));
  }
  return data;
}

Status WriteStringToFile(const std::string& path, std::string_view data) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return UnavailableError(path + ": cannot open for writing");
  out.write(data.data(), static_cast<std::streamsize>(data.size()));
  out.close();
  if (!out) return UnavailableError(path + ": write failed");
  return Status::Ok();
}

Status ErrorAtOffset(StatusCode code, const std::string& path, uint64_t offset,
                     const std::string& what) {
  return {code, path + ": " + what + " at byte offset " + std::to_string(offset)};
}

Status ErrorAtLine(StatusCode code, const std::string& path, size_t line, uint64_t offset,
                   const std::string& what) {
  return {code, path + ":" + std::to_string(line) + ": " + what + " (line " +
                    std::to_string(line) + ", byte offset " + std::to_string(offset) + ")"};
}

namespace {
bool IsBlankChar(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
}  // namespace

std::vector<TextToken> TextLine::Tokens() const {
  std::vector<TextToken> tokens;
  size_t i = 0;
  while (i < text.size()) {
    while (i < text.size() && IsBlankChar(text[i])) ++i;
    const size_t start = i;
    while (i < text.size() && !IsBlankChar(text[i])) ++i;
    if (i > start) tokens.push_back({text.substr(start, i - start), offset + start});
  }
  return tokens;
}

bool TextLine::IsBlank() const {
  for (char c : text) {
    if (!IsBlankChar(c)) return false;
  }
  return true;
}

std::optional<TextLine> NextHeaderLine(std::string_view data, size_t* pos, size_t* line_number) {
  const size_t end = data.find('\n', *pos);
  ++*line_number;
  if (end == std::string_view::npos) return std::nullopt;
  TextLine line;
  line.text = data.substr(*pos, end - *pos);
  if (!line.text.empty() && line.text.back() == '\r') line.text.remove_suffix(1);
  line.number = *line_number;
  line.offset = *pos;
  line.has_newline = true;
  *pos = end + 1;
  return line;
}

std::vector<TextLine> SplitLines(std::string_view content) {
  std::vector<TextLine> lines;
  size_t start = 0;
  size_t number = 1;
  while (start < content.size()) {
    const size_t end = content.find('\n', start);
    TextLine line;
    line.number = number++;
    line.offset = start;
    if (end == std::string_view::npos) {
      line.text = content.substr(start);
      line.has_newline = false;
      start = content.size();
    } else {
      line.text = content.substr(start, end - start);
      line.has_newline = true;
      start = end + 1;
    }
    if (!line.text.empty() && line.text.back() == '\r') line.text.remove_suffix(1);
    lines.push_back(line);
  }
  return lines;
}

std::optional<double> ParseDouble(std::string_view token) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  if (token.empty()) return std::nullopt;
  double value = 0.0;
  const auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || ptr != token.data() + token.size()) return std::nullopt;
  return value;
}

std::optional<int64_t> ParseInt64(std::string_view token) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  if (token.empty()) return std::nullopt;
  int64_t value = 0;
  const auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || ptr != token.data() + token.size()) return std::nullopt;
  return value;
}

std::optional<uint64_t> ParseUint64(std::string_view token) {
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  if (token.empty() || token.front() == '-') return std::nullopt;
  uint64_t value = 0;
  const auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (ec != std::errc() || ptr != token.data() + token.size()) return std::nullopt;
  return value;
}

Status ParseDoublesOfLine(const std::string& path, const TextLine& line,
                          const std::vector<TextToken>& tokens, size_t expected,
                          std::vector<double>* out) {
  out->clear();
  out->reserve(tokens.size());
  for (size_t i = 0; i < tokens.size(); ++i) {
    const TextToken& token = tokens[i];
    const std::optional<double> v = ParseDouble(token.text);
    if (!v) {
      // A broken last token of an unterminated last line is a number cut in half.
      const bool cut = i + 1 == tokens.size() && !line.has_newline;
      return ErrorAtLine(cut ? StatusCode::kDataLoss : StatusCode::kInvalidArgument, path,
                         line.number, token.offset,
                         (cut ? "file ends inside a number: '" : "not a number: '") +
                             std::string(token.text.substr(0, 40)) + "'");
    }
    out->push_back(*v);
  }
  if (expected != 0 && tokens.size() != expected) {
    const uint64_t where = tokens.size() < expected ? line.offset + line.text.size()
                                                    : tokens[expected].offset;
    // A short unterminated last line is what a cut-off file looks like.
    const StatusCode code = (tokens.size() < expected && !line.has_newline)
                                ? StatusCode::kDataLoss
                                : StatusCode::kInvalidArgument;
    return ErrorAtLine(code, path, line.number, where,
                       "expected " + std::to_string(expected) + " numbers, found " +
                           std::to_string(tokens.size()));
  }
  return Status::Ok();
}

}  // namespace mapserver::readers
