// Stanford PLY files without PCL: ascii, binary_little_endian and binary_big_endian.
//
// The reader returns the scalar properties of element `vertex`; other elements and list
// properties (e.g. faces' vertex_indices) are parsed and skipped, so truncation anywhere is
// reported. The writer exports named columns (map exports, labelled clouds).
// Thread-safety: plain value types and free functions.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

enum class PlyFormat { kAscii, kBinaryLittleEndian, kBinaryBigEndian };

// The scalar properties of the `vertex` element, each as doubles, in file order.
struct PlyVertexData {
  PlyFormat format = PlyFormat::kAscii;
  size_t count = 0;
  std::vector<std::string> names;
  std::vector<std::vector<double>> columns;  // columns[k][i]: property names[k] of vertex i

  // The column of property `name`, or nullptr.
  const std::vector<double>* Column(std::string_view name) const;
};

// Parses a whole PLY file. Errors: INVALID_ARGUMENT for a malformed header or body (names line
// and offset for text, offset for binary); DATA_LOSS when the file ends early (names the offset
// and, for ascii, the line). A file without a `vertex` element is INVALID_ARGUMENT.
StatusOr<PlyVertexData> ParsePlyVertices(std::string_view data, const std::string& name);
StatusOr<PlyVertexData> ReadPlyVertices(const std::string& path);

// A scan from the vertices: x, y, z (float or double) required [m, sensor frame]; intensity
// (also named `i`, `reflectance` or `scalar_intensity`) optional, else 0; `ring` optional.
StatusOr<Scan> ParsePly(std::string_view data, const std::string& name);
StatusOr<Scan> ReadPly(const std::string& path);

// One column of the writer, stored with the PLY type that matches its C++ type.
struct PlyColumn {
  std::string name;
  std::variant<std::vector<float>, std::vector<double>, std::vector<uint8_t>, std::vector<uint16_t>,
               std::vector<uint32_t>, std::vector<int32_t>>
      values;
  size_t size() const;
};

// Writes one element `element_name` with the given columns, binary_little_endian.
// Errors: INVALID_ARGUMENT when the columns differ in length or a name is empty / has blanks;
// UNAVAILABLE on I/O failure.
Status WritePlyBinary(const std::string& path, const std::vector<PlyColumn>& columns,
                      const std::string& element_name = "vertex");
// The same file bytes in memory.
StatusOr<std::string> EncodePlyBinary(const std::vector<PlyColumn>& columns,
                                      const std::string& element_name = "vertex");

// Columns x, y, z, intensity (+ ring as uint16 when present) of a scan.
std::vector<PlyColumn> PlyColumnsOfScan(const Scan& scan);

}  // namespace mapserver::readers
