#include "training/cnn/npy_file.h"

#include <cstring>
#include <fstream>
#include <sstream>

#include "readers/file_util.h"

namespace mapserver::training {
namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicSize = 6;

size_t Product(const std::vector<size_t>& shape) {
  size_t n = 1;
  for (size_t d : shape) n *= d;
  return n;
}

std::string ShapeText(const std::vector<size_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    s += std::to_string(shape[i]);
    if (shape.size() == 1 || i + 1 < shape.size()) s += ",";
    if (i + 1 < shape.size()) s += " ";
  }
  return s + ")";
}

// Header padded with spaces so that the data starts at a multiple of 64 bytes (format 1.0).
std::string Header(const char* descr, const std::vector<size_t>& shape) {
  std::string dict = std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': " +
                     ShapeText(shape) + ", }";
  const size_t unpadded = kMagicSize + 2 + 2 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict += '\n';
  std::string out(kMagic, kMagicSize);
  out += '\x01';
  out += '\x00';
  const auto len = static_cast<uint16_t>(dict.size());
  out += static_cast<char>(len & 0xff);
  out += static_cast<char>(len >> 8);
  return out + dict;
}

Status WriteBytes(const std::string& path, const std::string& header, const void* data, size_t bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f) return InternalError("npy: cannot write " + path);
  f.write(header.data(), static_cast<std::streamsize>(header.size()));
  f.write(static_cast<const char*>(data), static_cast<std::streamsize>(bytes));
  if (!f) return InternalError("npy: write failed for " + path);
  return Status::Ok();
}

// The value text of `key` in the header dict, up to the next top-level comma or brace.
std::string DictValue(const std::string& dict, const std::string& key) {
  const size_t k = dict.find("'" + key + "'");
  if (k == std::string::npos) return {};
  size_t p = dict.find(':', k);
  if (p == std::string::npos) return {};
  ++p;
  while (p < dict.size() && dict[p] == ' ') ++p;
  if (p < dict.size() && dict[p] == '(') {
    const size_t e = dict.find(')', p);
    return e == std::string::npos ? std::string() : dict.substr(p, e - p + 1);
  }
  const size_t e = dict.find_first_of(",}", p);
  return e == std::string::npos ? std::string() : dict.substr(p, e - p);
}

StatusOr<std::vector<size_t>> ParseShape(const std::string& text, const std::string& path) {
  if (text.size() < 2 || text.front() != '(' || text.back() != ')') return DataLossError("npy: bad shape in " + path);
  std::vector<size_t> shape;
  std::stringstream ss(text.substr(1, text.size() - 2));
  std::string item;
  while (std::getline(ss, item, ',')) {
    const size_t b = item.find_first_not_of(' ');
    if (b == std::string::npos) continue;
    try {
      shape.push_back(static_cast<size_t>(std::stoull(item.substr(b))));
    } catch (...) {
      return DataLossError("npy: bad shape in " + path);
    }
  }
  return shape;
}

}  // namespace

Status WriteNpyFloat32(const std::string& path, std::span<const float> values, const std::vector<size_t>& shape) {
  if (Product(shape) != values.size()) return InvalidArgumentError("npy: shape does not match the value count for " + path);
  return WriteBytes(path, Header("<f4", shape), values.data(), values.size() * sizeof(float));
}

Status WriteNpyUint8(const std::string& path, std::span<const uint8_t> values, const std::vector<size_t>& shape) {
  if (Product(shape) != values.size()) return InvalidArgumentError("npy: shape does not match the value count for " + path);
  return WriteBytes(path, Header("|u1", shape), values.data(), values.size());
}

StatusOr<NpyFloat32> ReadNpyFloat32(const std::string& path) {
  auto read = readers::ReadFileToString(path);
  if (!read.ok()) return read.status();
  const std::string& bytes = *read;
  if (bytes.size() < 10 || bytes.compare(0, kMagicSize, kMagic, kMagicSize) != 0) return DataLossError("npy: not a .npy file: " + path);
  const int major = static_cast<unsigned char>(bytes[6]);
  size_t header_len = 0, offset = 0;
  if (major == 1) {
    header_len = static_cast<unsigned char>(bytes[8]) | (static_cast<size_t>(static_cast<unsigned char>(bytes[9])) << 8);
    offset = 10;
  } else if (major == 2 || major == 3) {
    if (bytes.size() < 12) return DataLossError("npy: truncated header in " + path);
    for (int i = 0; i < 4; ++i) header_len |= static_cast<size_t>(static_cast<unsigned char>(bytes[static_cast<size_t>(8 + i)])) << (8 * i);
    offset = 12;
  } else {
    return DataLossError("npy: unknown format version in " + path);
  }
  if (bytes.size() < offset + header_len) return DataLossError("npy: truncated header in " + path);
  const std::string dict = bytes.substr(offset, header_len);
  const std::string descr = DictValue(dict, "descr");
  if (DictValue(dict, "fortran_order") != "False") return InvalidArgumentError("npy: Fortran order not supported: " + path);
  auto shape = ParseShape(DictValue(dict, "shape"), path);
  if (!shape.ok()) return shape.status();
  NpyFloat32 out;
  out.shape = *shape;
  const size_t n = Product(out.shape);
  const size_t data_at = offset + header_len;
  if (descr == "'<f4'") {
    if (bytes.size() < data_at + n * sizeof(float)) return DataLossError("npy: truncated data in " + path);
    out.values.resize(n);
    std::memcpy(out.values.data(), bytes.data() + data_at, n * sizeof(float));
  } else if (descr == "'<f8'") {
    if (bytes.size() < data_at + n * sizeof(double)) return DataLossError("npy: truncated data in " + path);
    std::vector<double> d(n);
    std::memcpy(d.data(), bytes.data() + data_at, n * sizeof(double));
    out.values.assign(d.begin(), d.end());
  } else {
    return InvalidArgumentError("npy: expected dtype <f4 or <f8, got " + descr + " in " + path);
  }
  return out;
}

}  // namespace mapserver::training
