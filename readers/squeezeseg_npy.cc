#include "readers/squeezeseg_npy.h"

#include <cmath>
#include <optional>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

constexpr int64_t kMaxDimension = int64_t{1} << 20;

// A minimal reader of the header's Python dict literal: {'key': value, ...} where values are
// strings, True/False or tuples of integers.
class DictParser {
 public:
  DictParser(std::string_view text, uint64_t base_offset) : text_(text), base_(base_offset) {}

  uint64_t offset() const { return base_ + pos_; }
  void SkipBlanks() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\t' || text_[pos_] == '\n')) ++pos_;
  }
  bool Consume(char c) {
    SkipBlanks();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  bool Peek(char c) {
    SkipBlanks();
    return pos_ < text_.size() && text_[pos_] == c;
  }
  std::optional<std::string> String() {
    SkipBlanks();
    if (pos_ >= text_.size() || (text_[pos_] != '\'' && text_[pos_] != '"')) return std::nullopt;
    const char quote = text_[pos_++];
    const size_t start = pos_;
    while (pos_ < text_.size() && text_[pos_] != quote) ++pos_;
    if (pos_ >= text_.size()) return std::nullopt;
    return std::string(text_.substr(start, pos_++ - start));
  }
  std::optional<bool> Bool() {
    SkipBlanks();
    if (text_.substr(pos_, 4) == "True") {
      pos_ += 4;
      return true;
    }
    if (text_.substr(pos_, 5) == "False") {
      pos_ += 5;
      return false;
    }
    return std::nullopt;
  }
  std::optional<std::vector<int64_t>> IntTuple() {
    if (!Consume('(')) return std::nullopt;
    std::vector<int64_t> dims;
    while (!Consume(')')) {
      SkipBlanks();
      const size_t start = pos_;
      while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') ++pos_;
      const std::optional<int64_t> v = ParseInt64(text_.substr(start, pos_ - start));
      if (!v || *v > kMaxDimension) return std::nullopt;
      dims.push_back(*v);
      if (!Consume(',') && !Peek(')')) return std::nullopt;
    }
    return dims;
  }

 private:
  std::string_view text_;
  uint64_t base_;
  size_t pos_ = 0;
};

}  // namespace

int SqueezeSegImage::Label(int row, int col) const {
  return static_cast<int>(std::lround(At(row, col, SqueezeSegChannel::kLabel)));
}

StatusOr<SqueezeSegImage> ParseSqueezeSegNpy(std::string_view data, const std::string& name) {
  return GuardExceptions<StatusOr<SqueezeSegImage>>(name, [&]() -> StatusOr<SqueezeSegImage> {
    static constexpr char kMagic[] = "\x93NUMPY";
    constexpr size_t kMagicSize = sizeof(kMagic) - 1;
    if (data.size() < kMagicSize + 2) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(), "file ends inside the .npy magic");
    }
    if (data.substr(0, kMagicSize) != std::string_view(kMagic, kMagicSize)) {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, 0, "not a .npy file (bad magic)");
    }
    const int major = static_cast<unsigned char>(data[6]);
    size_t header_len = 0;
    size_t header_start = 0;
    if (major == 1) {
      if (data.size() < 10) return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(), "file ends inside the header length");
      header_len = LoadLittleEndian<uint16_t>(data.data() + 8);
      header_start = 10;
    } else if (major == 2 || major == 3) {
      if (data.size() < 12) return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(), "file ends inside the header length");
      header_len = LoadLittleEndian<uint32_t>(data.data() + 8);
      header_start = 12;
    } else {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, 6,
                           "unsupported .npy version " + std::to_string(major));
    }
    if (data.size() - header_start < header_len) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(),
                           "file ends inside the .npy header (declares " + std::to_string(header_len) +
                               " bytes from offset " + std::to_string(header_start) + ")");
    }
    DictParser p(data.substr(header_start, header_len), header_start);
    const auto bad = [&](const std::string& what) {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, p.offset(), ".npy header: " + what);
    };
    if (!p.Consume('{')) return bad("expected '{'");
    std::optional<std::string> descr;
    std::optional<bool> fortran_order;
    std::optional<std::vector<int64_t>> shape;
    while (!p.Consume('}')) {
      const std::optional<std::string> key = p.String();
      if (!key) return bad("expected a quoted key");
      if (!p.Consume(':')) return bad("expected ':' after '" + *key + "'");
      if (*key == "descr") {
        descr = p.String();
        if (!descr) return bad("descr must be a string");
      } else if (*key == "fortran_order") {
        fortran_order = p.Bool();
        if (!fortran_order) return bad("fortran_order must be True or False");
      } else if (*key == "shape") {
        shape = p.IntTuple();
        if (!shape) return bad("shape must be a tuple of integers");
      } else {
        return bad("unknown key '" + *key + "'");
      }
      if (!p.Consume(',') && !p.Peek('}')) return bad("expected ',' or '}'");
    }
    if (!descr || !fortran_order || !shape) return bad("descr, fortran_order and shape are required");
    if (*descr != "<f4") return bad("dtype must be '<f4' (little-endian float32), got '" + *descr + "'");
    if (*fortran_order) return bad("fortran_order must be False (C order)");
    if (shape->size() != 3 || (*shape)[2] != kSqueezeSegChannels || (*shape)[0] <= 0 || (*shape)[1] <= 0) {
      return bad("shape must be (H, W, 6)");
    }
    SqueezeSegImage image;
    image.height = static_cast<int>((*shape)[0]);
    image.width = static_cast<int>((*shape)[1]);
    const size_t values = static_cast<size_t>(image.height) * static_cast<size_t>(image.width) *
                          kSqueezeSegChannels;
    const size_t data_offset = header_start + header_len;
    const size_t available = data.size() - data_offset;
    if (available < values * 4) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, data_offset + available / 4 * 4,
                           "data ends after " + std::to_string(available / 4) + " of " +
                               std::to_string(values) + " float32 values");
    }
    image.data.resize(values);
    for (size_t i = 0; i < values; ++i) image.data[i] = LoadLittleEndian<float>(data.data() + data_offset + i * 4);
    return image;
  });
}

StatusOr<SqueezeSegImage> ReadSqueezeSegNpy(const std::string& path) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  return ParseSqueezeSegNpy(*data, path);
}

}  // namespace mapserver::readers
