#include "readers/pcd.h"

#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "readers/file_util.h"
#include "readers/lzf.h"
#include "readers/xz.h"

namespace mapserver::readers {
namespace {

// Far beyond any real cloud; keeps size arithmetic free of overflow.
constexpr uint64_t kMaxPoints = uint64_t{1} << 36;
constexpr int kMaxFieldCount = 1 << 16;
constexpr size_t kMaxPointSize = size_t{1} << 20;

// A field we use, located in the header.
struct FieldRef {
  const PcdField* field = nullptr;
  explicit operator bool() const { return field != nullptr; }
  const PcdField* operator->() const { return field; }
};

FieldRef FindField(const PcdHeader& header, std::initializer_list<std::string_view> names) {
  for (std::string_view name : names) {
    for (const PcdField& f : header.fields) {
      if (f.name == name) return {&f};
    }
  }
  return {};
}

// One binary element of the given type, little-endian.
double LoadElement(const char* p, char type, int size) {
  switch (type) {
    case 'F':
      return size == 4 ? static_cast<double>(LoadLittleEndian<float>(p)) : LoadLittleEndian<double>(p);
    case 'U':
      switch (size) {
        case 1: return LoadLittleEndian<uint8_t>(p);
        case 2: return LoadLittleEndian<uint16_t>(p);
        case 4: return LoadLittleEndian<uint32_t>(p);
        default: return static_cast<double>(LoadLittleEndian<uint64_t>(p));
      }
    default:
      switch (size) {
        case 1: return LoadLittleEndian<int8_t>(p);
        case 2: return LoadLittleEndian<int16_t>(p);
        case 4: return LoadLittleEndian<int32_t>(p);
        default: return static_cast<double>(LoadLittleEndian<int64_t>(p));
      }
  }
}

Status HeaderError(const std::string& name, size_t line, uint64_t offset, const std::string& what) {
  return ErrorAtLine(StatusCode::kInvalidArgument, name, line, offset, "PCD header: " + what);
}

// Where the fields we use sit; validated once per file.
struct Layout {
  FieldRef x, y, z, intensity, ring;
};

StatusOr<Layout> ResolveLayout(const PcdHeader& h, const std::string& name) {
  Layout layout{FindField(h, {"x"}), FindField(h, {"y"}), FindField(h, {"z"}),
                FindField(h, {"intensity", "i", "reflectance"}), FindField(h, {"ring"})};
  if (!layout.x || !layout.y || !layout.z) {
    return HeaderError(name, h.data_line, h.data_offset, "FIELDS must include x, y and z");
  }
  for (const FieldRef& ref : {layout.x, layout.y, layout.z, layout.intensity, layout.ring}) {
    if (ref && ref.field->count != 1) {
      return HeaderError(name, h.data_line, h.data_offset,
                         "field '" + ref.field->name + "' must have COUNT 1");
    }
  }
  if (layout.ring && layout.ring->type == 'F') {
    return HeaderError(name, h.data_line, h.data_offset, "field 'ring' must be an integer type");
  }
  return layout;
}

Status StoreRing(double value, size_t point, const std::string& name, uint64_t offset,
                 std::vector<uint16_t>* ring) {
  if (!(value >= 0.0 && value <= 65535.0)) {
    return ErrorAtOffset(StatusCode::kInvalidArgument, name, offset,
                         "ring of point " + std::to_string(point) + " is out of range 0..65535");
  }
  (*ring)[point] = static_cast<uint16_t>(value);
  return Status::Ok();
}

// Reads point records laid out as `element(point, field)` says.
template <typename ElementPtr>
StatusOr<Scan> DecodeBinary(const PcdHeader& h, const Layout& layout, const std::string& name,
                            ElementPtr element_ptr, uint64_t base_offset) {
  Scan scan;
  const size_t n = static_cast<size_t>(h.points);
  scan.points_sensor.resize(n);
  if (layout.ring) scan.ring.resize(n);
  for (size_t i = 0; i < n; ++i) {
    PointXYZI& p = scan.points_sensor[i];
    const auto load = [&](const PcdField& f) { return LoadElement(element_ptr(i, f), f.type, f.size); };
    p.x = static_cast<float>(load(*layout.x.field));
    p.y = static_cast<float>(load(*layout.y.field));
    p.z = static_cast<float>(load(*layout.z.field));
    if (layout.intensity) p.intensity = static_cast<float>(load(*layout.intensity.field));
    if (layout.ring) {
      MAPSERVER_RETURN_IF_ERROR(StoreRing(load(*layout.ring.field), i, name,
                                          base_offset + i * h.point_size + layout.ring->offset,
                                          &scan.ring));
    }
  }
  return scan;
}

StatusOr<Scan> DecodeAscii(std::string_view data, const PcdHeader& h, const Layout& layout,
                           const std::string& name) {
  Scan scan;
  const size_t n = static_cast<size_t>(h.points);
  // Each ASCII point needs at least two bytes per value; never reserve more than that allows.
  scan.points_sensor.reserve(std::min<size_t>(n, (data.size() - h.data_offset) / 2 + 1));
  size_t total_count = 0;
  for (const PcdField& f : h.fields) total_count += static_cast<size_t>(f.count);
  // Element index of each field's first element within a line.
  std::vector<size_t> first_element;
  size_t e = 0;
  for (const PcdField& f : h.fields) {
    first_element.push_back(e);
    e += static_cast<size_t>(f.count);
  }
  const auto index_of = [&](const FieldRef& ref) {
    return first_element[static_cast<size_t>(ref.field - h.fields.data())];
  };
  const std::string_view body = data.substr(h.data_offset);
  std::vector<TextLine> lines = SplitLines(body);
  size_t line_index = 0;
  uint64_t end_offset = data.size();
  for (size_t i = 0; i < n; ++i) {
    // Skip blank lines between points.
    while (line_index < lines.size() && lines[line_index].IsBlank()) ++line_index;
    if (line_index >= lines.size()) {
      return ErrorAtLine(StatusCode::kDataLoss, name, h.data_line + 1 + lines.size(), end_offset,
                         "file ends after " + std::to_string(i) + " of " + std::to_string(n) +
                             " points");
    }
    TextLine line = lines[line_index++];
    line.number += h.data_line;
    line.offset += h.data_offset;
    std::vector<TextToken> tokens = line.Tokens();
    for (TextToken& t : tokens) t.offset += h.data_offset;
    if (tokens.size() != total_count) {
      const bool cut = tokens.size() < total_count && !line.has_newline;
      return ErrorAtLine(cut ? StatusCode::kDataLoss : StatusCode::kInvalidArgument, name,
                         line.number, line.offset,
                         "point " + std::to_string(i) + " has " + std::to_string(tokens.size()) +
                             " values, expected " + std::to_string(total_count));
    }
    const auto value = [&](const FieldRef& ref) -> StatusOr<double> {
      const TextToken& t = tokens[index_of(ref)];
      const std::optional<double> v = ParseDouble(t.text);
      if (!v) {
        return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, t.offset,
                           "not a number: '" + std::string(t.text.substr(0, 40)) + "'");
      }
      return *v;
    };
    PointXYZI p;
    StatusOr<double> x = value(layout.x);
    if (!x.ok()) return x.status();
    StatusOr<double> y = value(layout.y);
    if (!y.ok()) return y.status();
    StatusOr<double> z = value(layout.z);
    if (!z.ok()) return z.status();
    p.x = static_cast<float>(*x);
    p.y = static_cast<float>(*y);
    p.z = static_cast<float>(*z);
    if (layout.intensity) {
      StatusOr<double> v = value(layout.intensity);
      if (!v.ok()) return v.status();
      p.intensity = static_cast<float>(*v);
    }
    scan.points_sensor.push_back(p);
    if (layout.ring) {
      StatusOr<double> v = value(layout.ring);
      if (!v.ok()) return v.status();
      scan.ring.push_back(0);
      MAPSERVER_RETURN_IF_ERROR(StoreRing(*v, i, name, tokens[index_of(layout.ring)].offset, &scan.ring));
    }
  }
  return scan;
}

}  // namespace

StatusOr<PcdHeader> ParsePcdHeader(std::string_view data, const std::string& name) {
  return GuardExceptions<StatusOr<PcdHeader>>(name, [&]() -> StatusOr<PcdHeader> {
    PcdHeader h;
    std::vector<std::string> field_names;
    std::vector<int> sizes;
    std::vector<char> types;
    std::vector<int> counts;
    bool have_width = false;
    bool have_points = false;
    size_t pos = 0;
    size_t line_number = 0;
    while (true) {
      if (pos >= data.size()) {
        return ErrorAtLine(StatusCode::kDataLoss, name, line_number + 1, data.size(),
                           "file ends inside the PCD header (no DATA line)");
      }
      const std::optional<TextLine> next = NextHeaderLine(data, &pos, &line_number);
      if (!next) {
        return ErrorAtLine(StatusCode::kDataLoss, name, line_number, pos,
                           "file ends inside the PCD header (no complete DATA line)");
      }
      const TextLine& line = *next;
      const std::vector<TextToken> tokens = line.Tokens();
      if (tokens.empty() || tokens[0].text.front() == '#') continue;
      const std::string_view key = tokens[0].text;
      const auto values = [&] { return std::vector<TextToken>(tokens.begin() + 1, tokens.end()); };
      const auto need_values = [&](size_t n) -> Status {
        if (tokens.size() - 1 == n) return Status::Ok();
        return HeaderError(name, line.number, tokens[0].offset,
                           std::string(key) + " needs " + std::to_string(n) + " values, found " +
                               std::to_string(tokens.size() - 1));
      };
      const auto uint_at = [&](const TextToken& t, uint64_t max) -> StatusOr<uint64_t> {
        const std::optional<uint64_t> v = ParseUint64(t.text);
        if (!v || *v > max) {
          return HeaderError(name, line.number, t.offset,
                             std::string(key) + ": bad value '" + std::string(t.text.substr(0, 40)) + "'");
        }
        return *v;
      };
      if (key == "VERSION") {
        MAPSERVER_RETURN_IF_ERROR(need_values(1));
        h.version = std::string(tokens[1].text);
      } else if (key == "FIELDS" || key == "COLUMNS") {
        for (const TextToken& t : values()) field_names.emplace_back(t.text);
      } else if (key == "SIZE") {
        for (const TextToken& t : values()) {
          StatusOr<uint64_t> v = uint_at(t, 8);
          if (!v.ok()) return v.status();
          if (*v != 1 && *v != 2 && *v != 4 && *v != 8) {
            return HeaderError(name, line.number, t.offset, "SIZE must be 1, 2, 4 or 8");
          }
          sizes.push_back(static_cast<int>(*v));
        }
      } else if (key == "TYPE") {
        for (const TextToken& t : values()) {
          if (t.text.size() != 1 || (t.text[0] != 'F' && t.text[0] != 'U' && t.text[0] != 'I')) {
            return HeaderError(name, line.number, t.offset, "TYPE must be F, U or I");
          }
          types.push_back(t.text[0]);
        }
      } else if (key == "COUNT") {
        for (const TextToken& t : values()) {
          StatusOr<uint64_t> v = uint_at(t, kMaxFieldCount);
          if (!v.ok()) return v.status();
          if (*v == 0) return HeaderError(name, line.number, t.offset, "COUNT must be positive");
          counts.push_back(static_cast<int>(*v));
        }
      } else if (key == "WIDTH") {
        MAPSERVER_RETURN_IF_ERROR(need_values(1));
        StatusOr<uint64_t> v = uint_at(tokens[1], kMaxPoints);
        if (!v.ok()) return v.status();
        h.width = *v;
        have_width = true;
      } else if (key == "HEIGHT") {
        MAPSERVER_RETURN_IF_ERROR(need_values(1));
        StatusOr<uint64_t> v = uint_at(tokens[1], kMaxPoints);
        if (!v.ok()) return v.status();
        h.height = *v;
      } else if (key == "VIEWPOINT") {
        MAPSERVER_RETURN_IF_ERROR(need_values(7));
        for (size_t i = 0; i < 7; ++i) {
          const std::optional<double> v = ParseDouble(tokens[i + 1].text);
          if (!v) return HeaderError(name, line.number, tokens[i + 1].offset, "VIEWPOINT: not a number");
          h.viewpoint[i] = *v;
        }
      } else if (key == "POINTS") {
        MAPSERVER_RETURN_IF_ERROR(need_values(1));
        StatusOr<uint64_t> v = uint_at(tokens[1], kMaxPoints);
        if (!v.ok()) return v.status();
        h.points = *v;
        have_points = true;
      } else if (key == "DATA") {
        MAPSERVER_RETURN_IF_ERROR(need_values(1));
        const std::string_view format = tokens[1].text;
        if (format == "ascii") {
          h.data = PcdDataFormat::kAscii;
        } else if (format == "binary") {
          h.data = PcdDataFormat::kBinary;
        } else if (format == "binary_compressed") {
          h.data = PcdDataFormat::kBinaryCompressed;
        } else {
          return HeaderError(name, line.number, tokens[1].offset,
                             "DATA must be ascii, binary or binary_compressed");
        }
        h.data_offset = pos;
        h.data_line = line.number;
        break;
      } else {
        return HeaderError(name, line.number, tokens[0].offset,
                           "unknown keyword '" + std::string(key.substr(0, 40)) + "'");
      }
    }
    // Consistency, reported at the DATA line (where the header is complete).
    const auto fail = [&](const std::string& what) {
      return HeaderError(name, h.data_line, h.data_offset, what);
    };
    if (field_names.empty()) return fail("no FIELDS");
    if (sizes.size() != field_names.size()) return fail("SIZE and FIELDS differ in length");
    if (types.size() != field_names.size()) return fail("TYPE and FIELDS differ in length");
    if (counts.empty()) counts.assign(field_names.size(), 1);
    if (counts.size() != field_names.size()) return fail("COUNT and FIELDS differ in length");
    if (!have_width) return fail("no WIDTH");
    // Each is at most 2^36, their product is not: WIDTH 2^36 x HEIGHT 2^28 wrapped to 0 points
    // (seen while writing tests/fuzz/pcd_fuzzer; the sanitizers do not flag unsigned wrap-around).
    if (h.height != 0 && h.width > kMaxPoints / h.height) {
      return fail("WIDTH x HEIGHT = " + std::to_string(h.width) + " x " + std::to_string(h.height) +
                  " exceeds " + std::to_string(kMaxPoints) + " points");
    }
    const uint64_t wh = h.width * h.height;  // checked above: at most 2^36
    if (!have_points) h.points = wh;
    if (wh != h.points) {
      return fail("WIDTH x HEIGHT = " + std::to_string(wh) + " differs from POINTS = " +
                  std::to_string(h.points));
    }
    size_t offset = 0;
    for (size_t i = 0; i < field_names.size(); ++i) {
      if (types[i] == 'F' && sizes[i] != 4 && sizes[i] != 8) {
        return fail("field '" + field_names[i] + "': TYPE F needs SIZE 4 or 8");
      }
      h.fields.push_back({field_names[i], sizes[i], types[i], counts[i], offset});
      offset += static_cast<size_t>(sizes[i]) * static_cast<size_t>(counts[i]);
    }
    if (offset > kMaxPointSize) return fail("point record of " + std::to_string(offset) + " bytes is too large");
    h.point_size = offset;
    return h;
  });
}

StatusOr<Scan> ParsePcd(std::string_view data, const std::string& name) {
  return GuardExceptions<StatusOr<Scan>>(name, [&]() -> StatusOr<Scan> {
    StatusOr<PcdHeader> header = ParsePcdHeader(data, name);
    if (!header.ok()) return header.status();
    const PcdHeader& h = *header;
    StatusOr<Layout> layout = ResolveLayout(h, name);
    if (!layout.ok()) return layout.status();
    const uint64_t body_bytes = h.points * h.point_size;  // < 2^36 * 2^19: no overflow
    const uint64_t available = data.size() - h.data_offset;
    switch (h.data) {
      case PcdDataFormat::kAscii:
        return DecodeAscii(data, h, *layout, name);
      case PcdDataFormat::kBinary: {
        if (available < body_bytes) {
          const uint64_t complete = h.point_size == 0 ? 0 : available / h.point_size;
          return ErrorAtOffset(StatusCode::kDataLoss, name, h.data_offset + complete * h.point_size,
                               "binary data ends inside point " + std::to_string(complete) + " of " +
                                   std::to_string(h.points) + " (needs " +
                                   std::to_string(body_bytes) + " bytes after the header, has " +
                                   std::to_string(available) + ")");
        }
        const char* base = data.data() + h.data_offset;
        return DecodeBinary(h, *layout, name,
                            [&](size_t i, const PcdField& f) { return base + i * h.point_size + f.offset; },
                            h.data_offset);
      }
      case PcdDataFormat::kBinaryCompressed: {
        if (available < 8) {
          return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(),
                               "binary_compressed data ends inside its size words");
        }
        const char* sizes = data.data() + h.data_offset;
        const uint32_t compressed_size = LoadLittleEndian<uint32_t>(sizes);
        const uint32_t uncompressed_size = LoadLittleEndian<uint32_t>(sizes + 4);
        if (uncompressed_size != body_bytes) {
          return ErrorAtOffset(StatusCode::kInvalidArgument, name, h.data_offset + 4,
                               "binary_compressed declares " + std::to_string(uncompressed_size) +
                                   " uncompressed bytes, the header needs " +
                                   std::to_string(body_bytes));
        }
        if (available - 8 < compressed_size) {
          return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(),
                               "binary_compressed data is cut: needs " +
                                   std::to_string(compressed_size) + " compressed bytes after offset " +
                                   std::to_string(h.data_offset + 8) + ", has " +
                                   std::to_string(available - 8) + "; file ends");
        }
        StatusOr<std::string> raw = LzfDecompress(data.substr(h.data_offset + 8, compressed_size),
                                                  uncompressed_size, name, h.data_offset + 8);
        if (!raw.ok()) return raw.status();
        // Decompressed, the fields are stored one after another (all x, then all y, ...).
        const char* base = raw->data();
        const uint64_t points = h.points;
        return DecodeBinary(h, *layout, name,
                            [&](size_t i, const PcdField& f) {
                              return base + points * f.offset + i * static_cast<size_t>(f.size * f.count);
                            },
                            h.data_offset + 8);
      }
    }
    return InternalError(name + ": unknown PCD data format");
  });
}

StatusOr<Scan> ReadPcd(const std::string& path) {
  StatusOr<std::string> data = ReadFileMaybeXz(path);
  if (!data.ok()) return data.status();
  return ParsePcd(*data, path);
}

std::string EncodePcd(const Scan& scan, PcdDataFormat format) {
  const bool ring = scan.has_ring();
  const size_t n = scan.size();
  std::string out;
  out += "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n";
  out += ring ? "FIELDS x y z intensity ring\nSIZE 4 4 4 4 2\nTYPE F F F F U\nCOUNT 1 1 1 1 1\n"
              : "FIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n";
  out += "WIDTH " + std::to_string(n) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n";
  out += "POINTS " + std::to_string(n) + "\n";
  switch (format) {
    case PcdDataFormat::kAscii: {
      out += "DATA ascii\n";
      char buffer[128];
      for (size_t i = 0; i < n; ++i) {
        const PointXYZI& p = scan.points_sensor[i];
        // %.9g round-trips float32 exactly.
        int len = std::snprintf(buffer, sizeof(buffer), "%.9g %.9g %.9g %.9g",
                                static_cast<double>(p.x), static_cast<double>(p.y),
                                static_cast<double>(p.z), static_cast<double>(p.intensity));
        out.append(buffer, static_cast<size_t>(len));
        if (ring) {
          len = std::snprintf(buffer, sizeof(buffer), " %u", static_cast<unsigned>(scan.ring[i]));
          out.append(buffer, static_cast<size_t>(len));
        }
        out += '\n';
      }
      break;
    }
    case PcdDataFormat::kBinary:
      out += "DATA binary\n";
      for (size_t i = 0; i < n; ++i) {
        const PointXYZI& p = scan.points_sensor[i];
        AppendLittleEndian(p.x, &out);
        AppendLittleEndian(p.y, &out);
        AppendLittleEndian(p.z, &out);
        AppendLittleEndian(p.intensity, &out);
        if (ring) AppendLittleEndian(scan.ring[i], &out);
      }
      break;
    case PcdDataFormat::kBinaryCompressed: {
      out += "DATA binary_compressed\n";
      std::string soa;
      for (const PointXYZI& p : scan.points_sensor) AppendLittleEndian(p.x, &soa);
      for (const PointXYZI& p : scan.points_sensor) AppendLittleEndian(p.y, &soa);
      for (const PointXYZI& p : scan.points_sensor) AppendLittleEndian(p.z, &soa);
      for (const PointXYZI& p : scan.points_sensor) AppendLittleEndian(p.intensity, &soa);
      if (ring) {
        for (uint16_t r : scan.ring) AppendLittleEndian(r, &soa);
      }
      const std::string compressed = LzfCompress(soa);
      AppendLittleEndian(static_cast<uint32_t>(compressed.size()), &out);
      AppendLittleEndian(static_cast<uint32_t>(soa.size()), &out);
      out += compressed;
      break;
    }
  }
  return out;
}

Status WritePcdBinary(const std::string& path, const Scan& scan) {
  return GuardExceptions<Status>(path, [&] { return WriteStringToFile(path, EncodePcd(scan, PcdDataFormat::kBinary)); });
}

Status WritePcdAscii(const std::string& path, const Scan& scan) {
  return GuardExceptions<Status>(path, [&] { return WriteStringToFile(path, EncodePcd(scan, PcdDataFormat::kAscii)); });
}

Status WritePcdBinaryCompressed(const std::string& path, const Scan& scan) {
  return GuardExceptions<Status>(path, [&] {
    return WriteStringToFile(path, EncodePcd(scan, PcdDataFormat::kBinaryCompressed));
  });
}

}  // namespace mapserver::readers
