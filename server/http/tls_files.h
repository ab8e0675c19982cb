// Loading and checking the server's TLS certificate and key (config tls.cert_file /
// tls.key_file) once, with OpenSSL, so that gRPC and HTTP refuse the same bad files with the
// same message naming the file and the reason (instead of gRPC's "cannot listen").
// Thread-safety: free function.
#pragma once

#include <string>

#include "common/status.h"

namespace mapserver::http {

struct TlsFiles {
  std::string cert_pem;  // the certificate chain, PEM
  std::string key_pem;   // the private key, PEM
};

// Reads both files and checks that the first holds at least one PEM certificate, the second a
// private key, and that the key belongs to the certificate. FAILED_PRECONDITION naming
// `tls.cert_file` or `tls.key_file`, the path and OpenSSL's reason.
StatusOr<TlsFiles> LoadTlsFiles(const std::string& cert_file, const std::string& key_file);

}  // namespace mapserver::http
