#include "readers/ply.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <type_traits>
#include <variant>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::optional<PlyType> ParsePlyType(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::kInt8;
  if (s == "uchar" || s == "uint8") return PlyType::kUint8;
  if (s == "short" || s == "int16") return PlyType::kInt16;
  if (s == "ushort" || s == "uint16") return PlyType::kUint16;
  if (s == "int" || s == "int32") return PlyType::kInt32;
  if (s == "uint" || s == "uint32") return PlyType::kUint32;
  if (s == "float" || s == "float32") return PlyType::kFloat32;
  if (s == "double" || s == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

size_t SizeOf(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 1;
}

bool IsIntegerType(PlyType t) { return t != PlyType::kFloat32 && t != PlyType::kFloat64; }

template <bool kBigEndian>
double LoadPly(const char* p, PlyType t) {
  const auto load = [p](auto tag) {
    using T = decltype(tag);
    return kBigEndian ? LoadBigEndian<T>(p) : LoadLittleEndian<T>(p);
  };
  switch (t) {
    case PlyType::kInt8: return load(int8_t{});
    case PlyType::kUint8: return load(uint8_t{});
    case PlyType::kInt16: return load(int16_t{});
    case PlyType::kUint16: return load(uint16_t{});
    case PlyType::kInt32: return load(int32_t{});
    case PlyType::kUint32: return load(uint32_t{});
    case PlyType::kFloat32: return static_cast<double>(load(float{}));
    case PlyType::kFloat64: return load(double{});
  }
  return 0.0;
}

struct PlyProperty {
  std::string name;
  bool is_list = false;
  PlyType type = PlyType::kFloat32;        // scalar type, or list item type
  PlyType count_type = PlyType::kUint8;    // list count type
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
  size_t line = 0;      // of the `element` line
  uint64_t offset = 0;  // of its keyword
};

struct PlyHeader {
  PlyFormat format = PlyFormat::kAscii;
  std::vector<PlyElement> elements;
  uint64_t body_offset = 0;
  size_t body_line = 0;  // number of the last header line
};

constexpr uint64_t kMaxElementCount = uint64_t{1} << 36;

StatusOr<PlyHeader> ParseHeader(std::string_view data, const std::string& name) {
  PlyHeader h;
  size_t pos = 0;
  size_t line_number = 0;
  bool have_format = false;
  const auto bad = [&](size_t line, uint64_t offset, const std::string& what) {
    return ErrorAtLine(StatusCode::kInvalidArgument, name, line, offset, "PLY header: " + what);
  };
  while (true) {
    const std::optional<TextLine> next = NextHeaderLine(data, &pos, &line_number);
    if (!next) {
      return ErrorAtLine(StatusCode::kDataLoss, name, line_number, pos,
                         "file ends inside the PLY header (no end_header line)");
    }
    const TextLine& line = *next;
    const std::vector<TextToken> t = line.Tokens();
    if (line_number == 1) {
      if (t.size() != 1 || t[0].text != "ply") return bad(1, 0, "file does not start with 'ply'");
      continue;
    }
    if (t.empty()) continue;
    const std::string_view key = t[0].text;
    if (key == "comment" || key == "obj_info") continue;
    if (key == "format") {
      if (t.size() != 3) return bad(line.number, t[0].offset, "format needs a type and a version");
      if (t[1].text == "ascii") {
        h.format = PlyFormat::kAscii;
      } else if (t[1].text == "binary_little_endian") {
        h.format = PlyFormat::kBinaryLittleEndian;
      } else if (t[1].text == "binary_big_endian") {
        h.format = PlyFormat::kBinaryBigEndian;
      } else {
        return bad(line.number, t[1].offset, "unknown format '" + std::string(t[1].text.substr(0, 40)) + "'");
      }
      if (t[2].text != "1.0") return bad(line.number, t[2].offset, "unsupported version");
      have_format = true;
    } else if (key == "element") {
      if (t.size() != 3) return bad(line.number, t[0].offset, "element needs a name and a count");
      const std::optional<uint64_t> count = ParseUint64(t[2].text);
      if (!count || *count > kMaxElementCount) return bad(line.number, t[2].offset, "bad element count");
      h.elements.push_back({std::string(t[1].text), *count, {}, line.number, t[0].offset});
    } else if (key == "property") {
      if (h.elements.empty()) return bad(line.number, t[0].offset, "property before any element");
      PlyProperty prop;
      if (t.size() == 5 && t[1].text == "list") {
        const std::optional<PlyType> ct = ParsePlyType(t[2].text);
        const std::optional<PlyType> it = ParsePlyType(t[3].text);
        if (!ct || !IsIntegerType(*ct)) return bad(line.number, t[2].offset, "bad list count type");
        if (!it) return bad(line.number, t[3].offset, "bad list item type");
        prop.is_list = true;
        prop.count_type = *ct;
        prop.type = *it;
        prop.name = std::string(t[4].text);
      } else if (t.size() == 3) {
        const std::optional<PlyType> type = ParsePlyType(t[1].text);
        if (!type) return bad(line.number, t[1].offset, "unknown property type '" + std::string(t[1].text.substr(0, 40)) + "'");
        prop.type = *type;
        prop.name = std::string(t[2].text);
      } else {
        return bad(line.number, t[0].offset, "malformed property line");
      }
      h.elements.back().properties.push_back(prop);
    } else if (key == "end_header") {
      if (!have_format) return bad(line.number, t[0].offset, "no format line");
      // Elements without properties take no bytes, so no file length bounds their count; the
      // body parsers would spin through up to 2^36 of them (found by tests/fuzz/ply_fuzzer).
      for (const PlyElement& e : h.elements) {
        if (e.count > 0 && e.properties.empty()) {
          return bad(e.line, e.offset, "element '" + e.name.substr(0, 40) + "' declares " +
                                           std::to_string(e.count) + " elements but no properties");
        }
      }
      h.body_offset = pos;
      h.body_line = line.number;
      return h;
    } else {
      return bad(line.number, t[0].offset, "unknown keyword '" + std::string(key.substr(0, 40)) + "'");
    }
  }
}

// Columns for the scalar properties of `element` when it is the vertex element.
void PrepareVertexColumns(const PlyElement& element, PlyVertexData* out) {
  out->count = static_cast<size_t>(element.count);
  for (const PlyProperty& p : element.properties) {
    if (p.is_list) continue;
    out->names.push_back(p.name);
    out->columns.emplace_back();
  }
}

template <bool kBigEndian>
Status ParseBinaryBody(std::string_view data, const PlyHeader& h, const std::string& name,
                       PlyVertexData* out) {
  uint64_t pos = h.body_offset;
  const auto cut = [&](uint64_t at, const std::string& what) {
    return ErrorAtOffset(StatusCode::kDataLoss, name, at, "file ends inside " + what);
  };
  for (const PlyElement& element : h.elements) {
    const bool is_vertex = element.name == "vertex" && out->columns.empty() && out->count == 0;
    size_t min_row = 0;
    for (const PlyProperty& p : element.properties) min_row += p.is_list ? SizeOf(p.count_type) : SizeOf(p.type);
    if (min_row > 0 && element.count > (data.size() - pos) / min_row) {
      const uint64_t complete = (data.size() - pos) / min_row;
      return cut(pos + complete * min_row,
                 "element '" + element.name + "' (" + std::to_string(element.count) +
                     " declared, room for at most " + std::to_string(complete) + ")");
    }
    if (is_vertex) {
      PrepareVertexColumns(element, out);
      for (auto& c : out->columns) c.reserve(static_cast<size_t>(element.count));
    }
    for (uint64_t i = 0; i < element.count; ++i) {
      size_t column = 0;
      for (const PlyProperty& p : element.properties) {
        if (!p.is_list) {
          const size_t size = SizeOf(p.type);
          if (data.size() - pos < size) {
            return cut(pos, "property '" + p.name + "' of " + element.name + " " + std::to_string(i));
          }
          if (is_vertex) out->columns[column++].push_back(LoadPly<kBigEndian>(data.data() + pos, p.type));
          pos += size;
          continue;
        }
        const size_t count_size = SizeOf(p.count_type);
        if (data.size() - pos < count_size) {
          return cut(pos, "the count of list '" + p.name + "' of " + element.name + " " + std::to_string(i));
        }
        const double n = LoadPly<kBigEndian>(data.data() + pos, p.count_type);
        if (n < 0) {
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, pos,
                               "negative count of list '" + p.name + "'");
        }
        pos += count_size;
        const uint64_t bytes = static_cast<uint64_t>(n) * SizeOf(p.type);
        if (data.size() - pos < bytes) {
          return cut(pos, "list '" + p.name + "' of " + element.name + " " + std::to_string(i));
        }
        pos += bytes;
      }
    }
  }
  return Status::Ok();
}

// Tokens of the ascii body across line breaks.
class AsciiCursor {
 public:
  AsciiCursor(std::string_view data, const PlyHeader& h, const std::string& name)
      : name_(name), lines_(SplitLines(data.substr(h.body_offset))), end_offset_(data.size()),
        base_offset_(h.body_offset), base_line_(h.body_line) {}

  // The next token as a number, or DATA_LOSS at the end of the file.
  StatusOr<double> Next(const std::string& what) {
    while (token_ >= tokens_.size()) {
      if (line_ >= lines_.size()) {
        return ErrorAtLine(StatusCode::kDataLoss, name_, base_line_ + lines_.size() + 1, end_offset_,
                           "file ends before " + what);
      }
      current_ = lines_[line_++];
      tokens_ = current_.Tokens();
      token_ = 0;
    }
    const TextToken& t = tokens_[token_++];
    const std::optional<double> v = ParseDouble(t.text);
    if (!v) {
      return ErrorAtLine(StatusCode::kInvalidArgument, name_, base_line_ + current_.number,
                         base_offset_ + t.offset,
                         "not a number for " + what + ": '" + std::string(t.text.substr(0, 40)) + "'");
    }
    last_line_ = base_line_ + current_.number;
    last_offset_ = base_offset_ + t.offset;
    return *v;
  }
  size_t last_line() const { return last_line_; }
  uint64_t last_offset() const { return last_offset_; }

 private:
  const std::string& name_;
  std::vector<TextLine> lines_;
  uint64_t end_offset_;
  uint64_t base_offset_;
  size_t base_line_;
  size_t line_ = 0;
  TextLine current_;
  std::vector<TextToken> tokens_;
  size_t token_ = 0;
  size_t last_line_ = 0;
  uint64_t last_offset_ = 0;
};

Status ParseAsciiBody(std::string_view data, const PlyHeader& h, const std::string& name,
                      PlyVertexData* out) {
  AsciiCursor cursor(data, h, name);
  const uint64_t body_bytes = data.size() - h.body_offset;
  for (const PlyElement& element : h.elements) {
    const bool is_vertex = element.name == "vertex" && out->columns.empty() && out->count == 0;
    if (!element.properties.empty() && element.count > body_bytes) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(),
                           "file too short for " + std::to_string(element.count) + " " +
                               element.name + " elements");
    }
    if (is_vertex) {
      PrepareVertexColumns(element, out);
      for (auto& c : out->columns) c.reserve(static_cast<size_t>(element.count));
    }
    for (uint64_t i = 0; i < element.count; ++i) {
      size_t column = 0;
      for (const PlyProperty& p : element.properties) {
        const std::string what = "property '" + p.name + "' of " + element.name + " " + std::to_string(i);
        StatusOr<double> v = cursor.Next(what);
        if (!v.ok()) return v.status();
        if (!p.is_list) {
          if (is_vertex) out->columns[column++].push_back(*v);
          continue;
        }
        // Range first: casting a count beyond int64_t (1.1e114 in the input tests/fuzz/ply_fuzzer
        // found) or NaN is undefined; within [0, body_bytes] the cast is exact.
        if (!(*v >= 0.0 && *v <= static_cast<double>(body_bytes)) || *v != std::floor(*v)) {
          return ErrorAtLine(StatusCode::kInvalidArgument, name, cursor.last_line(), cursor.last_offset(),
                             "bad count of list '" + p.name + "'");
        }
        const int64_t n = static_cast<int64_t>(*v);
        for (int64_t k = 0; k < n; ++k) {
          StatusOr<double> item = cursor.Next("item " + std::to_string(k) + " of " + what);
          if (!item.ok()) return item.status();
        }
      }
    }
  }
  return Status::Ok();
}

}  // namespace

const std::vector<double>* PlyVertexData::Column(std::string_view name) const {
  for (size_t k = 0; k < names.size(); ++k) {
    if (names[k] == name) return &columns[k];
  }
  return nullptr;
}

StatusOr<PlyVertexData> ParsePlyVertices(std::string_view data, const std::string& name) {
  return GuardExceptions<StatusOr<PlyVertexData>>(name, [&]() -> StatusOr<PlyVertexData> {
    StatusOr<PlyHeader> h = ParseHeader(data, name);
    if (!h.ok()) return h.status();
    const bool has_vertex = std::any_of(h->elements.begin(), h->elements.end(),
                                        [](const PlyElement& e) { return e.name == "vertex"; });
    if (!has_vertex) {
      return ErrorAtLine(StatusCode::kInvalidArgument, name, h->body_line, h->body_offset,
                         "PLY header: no 'vertex' element");
    }
    PlyVertexData out;
    out.format = h->format;
    switch (h->format) {
      case PlyFormat::kAscii:
        MAPSERVER_RETURN_IF_ERROR(ParseAsciiBody(data, *h, name, &out));
        break;
      case PlyFormat::kBinaryLittleEndian:
        MAPSERVER_RETURN_IF_ERROR(ParseBinaryBody<false>(data, *h, name, &out));
        break;
      case PlyFormat::kBinaryBigEndian:
        MAPSERVER_RETURN_IF_ERROR(ParseBinaryBody<true>(data, *h, name, &out));
        break;
    }
    return out;
  });
}

StatusOr<PlyVertexData> ReadPlyVertices(const std::string& path) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  return ParsePlyVertices(*data, path);
}

StatusOr<Scan> ParsePly(std::string_view data, const std::string& name) {
  StatusOr<PlyVertexData> v = ParsePlyVertices(data, name);
  if (!v.ok()) return v.status();
  return GuardExceptions<StatusOr<Scan>>(name, [&]() -> StatusOr<Scan> {
    const std::vector<double>* x = v->Column("x");
    const std::vector<double>* y = v->Column("y");
    const std::vector<double>* z = v->Column("z");
    if (x == nullptr || y == nullptr || z == nullptr) {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, 0,
                           "PLY vertex element lacks x, y or z (header)");
    }
    const std::vector<double>* intensity = v->Column("intensity");
    if (intensity == nullptr) intensity = v->Column("i");
    if (intensity == nullptr) intensity = v->Column("reflectance");
    if (intensity == nullptr) intensity = v->Column("scalar_intensity");
    const std::vector<double>* ring = v->Column("ring");
    Scan scan;
    scan.points_sensor.resize(v->count);
    for (size_t i = 0; i < v->count; ++i) {
      PointXYZI& p = scan.points_sensor[i];
      p.x = static_cast<float>((*x)[i]);
      p.y = static_cast<float>((*y)[i]);
      p.z = static_cast<float>((*z)[i]);
      if (intensity != nullptr) p.intensity = static_cast<float>((*intensity)[i]);
    }
    if (ring != nullptr) {
      scan.ring.resize(v->count);
      for (size_t i = 0; i < v->count; ++i) {
        const double r = (*ring)[i];
        if (!(r >= 0.0 && r <= 65535.0)) {
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, 0,
                               "ring of vertex " + std::to_string(i) + " out of range 0..65535 (body)");
        }
        scan.ring[i] = static_cast<uint16_t>(r);
      }
    }
    return scan;
  });
}

StatusOr<Scan> ReadPly(const std::string& path) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  return ParsePly(*data, path);
}

size_t PlyColumn::size() const {
  return std::visit([](const auto& v) { return v.size(); }, values);
}

namespace {

template <typename T>
const char* PlyTypeName() {
  if constexpr (std::is_same_v<T, float>) return "float";
  if constexpr (std::is_same_v<T, double>) return "double";
  if constexpr (std::is_same_v<T, uint8_t>) return "uchar";
  if constexpr (std::is_same_v<T, uint16_t>) return "ushort";
  if constexpr (std::is_same_v<T, uint32_t>) return "uint";
  if constexpr (std::is_same_v<T, int32_t>) return "int";
  return "?";
}

}  // namespace

StatusOr<std::string> EncodePlyBinary(const std::vector<PlyColumn>& columns,
                                      const std::string& element_name) {
  return GuardExceptions<StatusOr<std::string>>("PLY export", [&]() -> StatusOr<std::string> {
    const auto bad_name = [](const std::string& s) {
      return s.empty() || std::any_of(s.begin(), s.end(), [](char c) {
               return c == ' ' || c == '\t' || c == '\n' || c == '\r';
             });
    };
    if (bad_name(element_name)) return InvalidArgumentError("PLY export: bad element name '" + element_name + "'");
    const size_t n = columns.empty() ? 0 : columns.front().size();
    for (const PlyColumn& c : columns) {
      if (bad_name(c.name)) return InvalidArgumentError("PLY export: bad column name '" + c.name + "'");
      if (c.size() != n) {
        return InvalidArgumentError("PLY export: column '" + c.name + "' has " + std::to_string(c.size()) +
                                    " values, the first column " + std::to_string(n));
      }
    }
    std::string out = "ply\nformat binary_little_endian 1.0\ncomment written by mapserver\n";
    out += "element " + element_name + " " + std::to_string(n) + "\n";
    for (const PlyColumn& c : columns) {
      const char* type = std::visit(
          [](const auto& v) { return PlyTypeName<typename std::decay_t<decltype(v)>::value_type>(); },
          c.values);
      out += std::string("property ") + type + " " + c.name + "\n";
    }
    out += "end_header\n";
    for (size_t i = 0; i < n; ++i) {
      for (const PlyColumn& c : columns) {
        std::visit([&](const auto& v) { AppendLittleEndian(v[i], &out); }, c.values);
      }
    }
    return out;
  });
}

Status WritePlyBinary(const std::string& path, const std::vector<PlyColumn>& columns,
                      const std::string& element_name) {
  StatusOr<std::string> bytes = EncodePlyBinary(columns, element_name);
  if (!bytes.ok()) return {bytes.status().code(), path + ": " + bytes.status().message()};
  return WriteStringToFile(path, *bytes);
}

std::vector<PlyColumn> PlyColumnsOfScan(const Scan& scan) {
  std::vector<float> x, y, z, intensity;
  x.reserve(scan.size());
  y.reserve(scan.size());
  z.reserve(scan.size());
  intensity.reserve(scan.size());
  for (const PointXYZI& p : scan.points_sensor) {
    x.push_back(p.x);
    y.push_back(p.y);
    z.push_back(p.z);
    intensity.push_back(p.intensity);
  }
  std::vector<PlyColumn> columns;
  columns.push_back({"x", std::move(x)});
  columns.push_back({"y", std::move(y)});
  columns.push_back({"z", std::move(z)});
  columns.push_back({"intensity", std::move(intensity)});
  if (scan.has_ring()) columns.push_back({"ring", scan.ring});
  return columns;
}

}  // namespace mapserver::readers
