#include "server/http/tls_files.h"

#include <openssl/bio.h>
#include <openssl/err.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>

namespace mapserver::http {
namespace {

// The reasons OpenSSL queued (then cleared), or `fallback` when it queued none.
std::string OpenSslReason(const std::string& fallback) {
  std::string reasons;
  while (const unsigned long code = ERR_get_error()) {
    char text[256];
    ERR_error_string_n(code, text, sizeof(text));
    if (!reasons.empty()) reasons += "; ";
    reasons += text;
  }
  return reasons.empty() ? fallback : reasons;
}

StatusOr<std::string> ReadFile(const std::string& key, const std::string& path) {
  if (path.empty()) return FailedPreconditionError(key + ": required when the other TLS file is set");
  std::ifstream file(path, std::ios::binary);
  if (!file) return FailedPreconditionError(key + " " + path + ": cannot read: " + std::strerror(errno));
  std::ostringstream text;
  text << file.rdbuf();
  if (text.str().empty()) return FailedPreconditionError(key + " " + path + ": empty file");
  return text.str();
}

struct BioFree {
  void operator()(BIO* bio) const { BIO_free(bio); }
};
struct X509Free {
  void operator()(X509* x) const { X509_free(x); }
};
struct KeyFree {
  void operator()(EVP_PKEY* k) const { EVP_PKEY_free(k); }
};

std::unique_ptr<BIO, BioFree> MemoryBio(const std::string& text) {
  return std::unique_ptr<BIO, BioFree>(BIO_new_mem_buf(text.data(), static_cast<int>(text.size())));
}

}  // namespace

StatusOr<TlsFiles> LoadTlsFiles(const std::string& cert_file, const std::string& key_file) {
  TlsFiles files;
  auto cert = ReadFile("tls.cert_file", cert_file);
  if (!cert.ok()) return cert.status();
  auto key = ReadFile("tls.key_file", key_file);
  if (!key.ok()) return key.status();
  files.cert_pem = std::move(*cert);
  files.key_pem = std::move(*key);

  ERR_clear_error();
  auto cert_bio = MemoryBio(files.cert_pem);
  std::unique_ptr<X509, X509Free> x509(PEM_read_bio_X509(cert_bio.get(), nullptr, nullptr, nullptr));
  if (x509 == nullptr) {
    return FailedPreconditionError("tls.cert_file " + cert_file + ": not a PEM certificate (" +
                                   OpenSslReason("no certificate found") + ")");
  }
  auto key_bio = MemoryBio(files.key_pem);
  std::unique_ptr<EVP_PKEY, KeyFree> pkey(PEM_read_bio_PrivateKey(key_bio.get(), nullptr, nullptr, nullptr));
  if (pkey == nullptr) {
    return FailedPreconditionError("tls.key_file " + key_file + ": not a PEM private key (" +
                                   OpenSslReason("no private key found") + ")");
  }
  if (X509_check_private_key(x509.get(), pkey.get()) != 1) {
    return FailedPreconditionError("tls.key_file " + key_file + ": does not belong to the certificate in tls.cert_file " +
                                   cert_file + " (" + OpenSslReason("key and certificate differ") + ")");
  }
  return files;
}

}  // namespace mapserver::http
