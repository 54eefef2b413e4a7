// A raw HTTP client for the tests of the HTTP listener: a TCP connection of the test's own,
// which sends what it is given and reads what arrives, so that a test can act as a client
// that means harm (or merely as a scraper).
#ifndef RATSLAM_TESTS_SERVER_RAW_CONNECTION_H_
#define RATSLAM_TESTS_SERVER_RAW_CONNECTION_H_

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <string>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace ratslam::server::testing {

// A TCP connection of the test's own to 127.0.0.1:`port`, from `source`: another loopback
// address stands for another client host.
class RawConnection {
 public:
  RawConnection(int port, const std::string& source = "127.0.0.1") {
    fd_ = socket(AF_INET, SOCK_STREAM, 0);
    if (fd_ < 0) return;
    sockaddr_in from{};
    from.sin_family = AF_INET;
    inet_pton(AF_INET, source.c_str(), &from.sin_addr);
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<uint16_t>(port));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    const timeval send_timeout{5, 0};  // a server that neither reads nor closes fails a Send
    setsockopt(fd_, SOL_SOCKET, SO_SNDTIMEO, &send_timeout, sizeof send_timeout);
    if (bind(fd_, reinterpret_cast<const sockaddr*>(&from), sizeof from) != 0 ||
        connect(fd_, reinterpret_cast<const sockaddr*>(&to), sizeof to) != 0) {
      close(fd_);
      fd_ = -1;
    }
  }
  RawConnection(RawConnection&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  ~RawConnection() { Close(); }
  void Close() {
    if (fd_ >= 0) close(fd_);
    fd_ = -1;
  }
  bool ok() const { return fd_ >= 0; }

  // Sends all of `bytes`; false once the server has closed (or stopped reading for 5 s).
  bool Send(const std::string& bytes) {
    size_t sent = 0;
    while (sent < bytes.size()) {
      const ssize_t n = send(fd_, bytes.data() + sent, bytes.size() - sent, MSG_NOSIGNAL);
      if (n <= 0) return false;
      sent += static_cast<size_t>(n);
    }
    return true;
  }
  // What arrives until the server closes, `until` appears, or `wait` passes (what has
  // arrived already is read even when `wait` is 0).
  std::string Receive(std::chrono::milliseconds wait, const std::string& until = "") {
    std::string got;
    const auto deadline = std::chrono::steady_clock::now() + wait;
    char buffer[4096];
    while (!closed_ && (until.empty() || got.find(until) == std::string::npos)) {
      pollfd p{fd_, POLLIN, 0};
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (poll(&p, 1, static_cast<int>(std::max<int64_t>(left.count(), 0))) <= 0) break;
      const ssize_t n = recv(fd_, buffer, sizeof buffer, 0);
      if (n <= 0) {
        closed_ = true;
        break;
      }
      got.append(buffer, static_cast<size_t>(n));
    }
    return got;
  }
  // One whole answer: its header and, by its Content-Length, its body; for an event
  // stream, up to its first event.
  std::string ReadAnswer(std::chrono::milliseconds wait) {
    const auto deadline = std::chrono::steady_clock::now() + wait;
    const auto left = [&] {
      return std::max(std::chrono::milliseconds(0), std::chrono::duration_cast<std::chrono::milliseconds>(
                                                        deadline - std::chrono::steady_clock::now()));
    };
    std::string got = Receive(left(), "\r\n\r\n");
    const size_t end = got.find("\r\n\r\n");
    if (end == std::string::npos) return got;
    if (absl::StrContains(got.substr(0, end), "text/event-stream")) {
      if (!absl::StrContains(got, "data: ")) got += Receive(left(), "data: ");
      return got;
    }
    const size_t length_at = got.find("Content-Length: ");
    if (length_at == std::string::npos || length_at > end) return got;
    const size_t body = std::stoul(got.substr(length_at + 16));
    while (got.size() < end + 4 + body && left().count() > 0 && !closed_) {
      got += Receive(std::min(left(), std::chrono::milliseconds(50)), "");
    }
    return got;
  }
  // True when the server closes the connection within `wait` (what it sends is dropped).
  bool ClosedWithin(std::chrono::milliseconds wait) {
    const auto deadline = std::chrono::steady_clock::now() + wait;
    do {
      Receive(std::max(std::chrono::milliseconds(0), std::chrono::duration_cast<std::chrono::milliseconds>(
                                                         deadline - std::chrono::steady_clock::now())));
    } while (!closed_ && std::chrono::steady_clock::now() < deadline);
    return closed_;
  }

 private:
  int fd_ = -1;
  bool closed_ = false;
};

inline std::string Get(const std::string& path, const std::string& token = "") {
  return absl::StrCat("GET ", path, " HTTP/1.1\r\nHost: 127.0.0.1\r\n",
                      token.empty() ? "" : absl::StrCat("Authorization: Bearer ", token, "\r\n"), "\r\n");
}

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_RAW_CONNECTION_H_
