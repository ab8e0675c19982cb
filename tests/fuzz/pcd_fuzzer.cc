// Fuzz target: one PCD file as ReadPcd sees it after reading it: xz-compressed (by magic) or
// plain, then ParsePcd (header, DATA ascii / binary / binary_compressed with LZF).
//
// Properties beyond "no crash": errors carry the documented codes; an accepted cloud has as
// many points as its header says (and as many rings, when it has a ring field), and survives
// EncodePcd -> ParsePcd bit for bit.
#include "readers/pcd.h"
#include "readers/xz.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

// ReadPcd allows 4 GiB of decompressed data; libFuzzer stops a process at 2 GiB of RSS, so a
// small xz bomb would be reported as a finding that is only the documented cap. 64 MiB is far
// above any input the fuzzer keeps and exercises the same RESOURCE_EXHAUSTED path.
constexpr uint64_t kFuzzMaxXzOutputBytes = uint64_t{64} << 20;

bool SamePoints(const Scan& a, const Scan& b) {
  return a.size() == b.size() && a.ring == b.ring &&
         SameBytes(a.points_sensor.data(), b.points_sensor.data(), a.size() * sizeof(PointXYZI));
}

void CheckAccepted(std::string_view pcd, const Scan& scan) {
  StatusOr<readers::PcdHeader> header = readers::ParsePcdHeader(pcd, "fuzz.pcd");
  Require(header.ok(), "the header of an accepted file parses");
  Require(scan.size() == header->points, "POINTS points");
  Require(scan.ring.empty() || scan.ring.size() == scan.size(), "one ring per point or none");
  for (const readers::PcdDataFormat format :
       {readers::PcdDataFormat::kBinary, readers::PcdDataFormat::kBinaryCompressed}) {
    StatusOr<Scan> again = readers::ParsePcd(readers::EncodePcd(scan, format), "again.pcd");
    Require(again.ok() && SamePoints(scan, *again), "EncodePcd -> ParsePcd round trip");
  }
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  const std::string_view bytes = fuzz::AsBytes(data, size);
  std::string decompressed;
  if (readers::HasXzMagic(bytes)) {
    StatusOr<std::string> plain = readers::DecompressXz(bytes, "fuzz.pcd.xz", fuzz::kFuzzMaxXzOutputBytes);
    if (!plain.ok()) {
      fuzz::RequireDocumentedError(
          plain.status(), {StatusCode::kInvalidArgument, StatusCode::kDataLoss, StatusCode::kResourceExhausted},
          "DecompressXz");
      return 0;
    }
    decompressed = std::move(*plain);
  }
  const std::string_view pcd = readers::HasXzMagic(bytes) ? std::string_view(decompressed) : bytes;
  StatusOr<Scan> scan = readers::ParsePcd(pcd, "fuzz.pcd");
  if (!scan.ok()) {
    fuzz::RequireDocumentedError(scan.status(), {StatusCode::kInvalidArgument, StatusCode::kDataLoss}, "ParsePcd");
    return 0;
  }
  fuzz::CheckAccepted(pcd, *scan);
  return 0;
}
