// Fuzz target: one PLY file (ascii, binary little or big endian) -> ParsePlyVertices and
// ParsePly.
//
// Properties beyond "no crash": errors carry the documented codes; every vertex column has one
// value per declared vertex; an accepted scan has one point per vertex and survives
// EncodePlyBinary -> ParsePly bit for bit.
#include "readers/ply.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

void CheckVertices(const readers::PlyVertexData& v) {
  Require(v.names.size() == v.columns.size(), "one column per name");
  for (const std::vector<double>& column : v.columns) Require(column.size() == v.count, "a value per vertex");
}

void CheckScan(const readers::PlyVertexData& v, const Scan& scan) {
  Require(scan.size() == v.count, "a point per vertex");
  Require(scan.ring.empty() || scan.ring.size() == scan.size(), "one ring per point or none");
  StatusOr<std::string> bytes = readers::EncodePlyBinary(readers::PlyColumnsOfScan(scan));
  Require(bytes.ok(), "EncodePlyBinary of a parsed scan");
  StatusOr<Scan> again = readers::ParsePly(*bytes, "again.ply");
  Require(again.ok() && again->size() == scan.size() && again->ring == scan.ring &&
              SameBytes(again->points_sensor.data(), scan.points_sensor.data(), scan.size() * sizeof(PointXYZI)),
          "EncodePlyBinary -> ParsePly round trip");
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  const std::string_view bytes = fuzz::AsBytes(data, size);
  StatusOr<readers::PlyVertexData> vertices = readers::ParsePlyVertices(bytes, "fuzz.ply");
  if (!vertices.ok()) {
    fuzz::RequireDocumentedError(vertices.status(), {StatusCode::kInvalidArgument, StatusCode::kDataLoss},
                                 "ParsePlyVertices");
    return 0;
  }
  fuzz::CheckVertices(*vertices);
  StatusOr<Scan> scan = readers::ParsePly(bytes, "fuzz.ply");
  if (!scan.ok()) {
    fuzz::RequireDocumentedError(scan.status(), {StatusCode::kInvalidArgument}, "ParsePly");
    return 0;
  }
  fuzz::CheckScan(*vertices, *scan);
  return 0;
}
