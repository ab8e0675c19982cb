// A raw TCP client for tests of the HTTP front: sends exactly the bytes a test chooses (half a
// header, one byte at a time, nothing at all) and reads with deadlines, so that slow, idle and
// misbehaving clients can be played. POSIX sockets, loopback only.
// Thread-safety: one RawConnection per thread.
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace mapserver::testdata {

class RawConnection {
 public:
  // Connects to 127.0.0.1:port; check connected().
  explicit RawConnection(int port);
  ~RawConnection();
  RawConnection(RawConnection&& other) noexcept;
  RawConnection& operator=(RawConnection&&) = delete;
  RawConnection(const RawConnection&) = delete;
  RawConnection& operator=(const RawConnection&) = delete;

  bool connected() const { return fd_ >= 0; }
  // All of `bytes`; false when the peer closed or the socket failed.
  bool Send(const std::string& bytes);
  // Bytes received until `marker` was seen (included), the peer closed or `timeout` passed.
  std::string ReadUntil(const std::string& marker, std::chrono::milliseconds timeout);
  // True when the peer closes (or resets) the connection within `timeout`; data read meanwhile
  // is discarded.
  bool ClosedWithin(std::chrono::milliseconds timeout);
  void Close();

 private:
  int fd_ = -1;
};

// One request on a fresh connection: the whole answer (status line, headers, body) as sent
// until the server closes ("Connection: close" is added), or what came within `timeout`.
std::string RawRequest(int port, const std::string& request_text, std::chrono::milliseconds timeout);

// The status code of an answer's first line (0 when there is none).
int StatusOf(const std::string& answer);

}  // namespace mapserver::testdata
