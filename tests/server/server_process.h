// ratslam-server, the program, as a child process of a test (RATSLAM_SERVER_BINARY).
#ifndef RATSLAM_TESTS_SERVER_SERVER_PROCESS_H_
#define RATSLAM_TESTS_SERVER_SERVER_PROCESS_H_

#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace ratslam::server::testing {

// ratslam-server as a child process, its output appended to `log`, where a line says
// where it listens. Killed when it goes, if still running (a test that fails half way, or
// never stops its servers, leaves none behind).
class ServerProcess {
 public:
  ServerProcess() = default;
  ServerProcess(ServerProcess&& other) noexcept : pid_(other.pid_), address_(std::move(other.address_)) {
    other.pid_ = -1;
  }
  ServerProcess& operator=(ServerProcess&& other) noexcept {
    if (this != &other) {
      Kill();
      pid_ = other.pid_;
      address_ = std::move(other.address_);
      other.pid_ = -1;
    }
    return *this;
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;
  ~ServerProcess() { Kill(); }

  // `--listen 127.0.0.1:0 --db db`, then `extra` arguments (a --config, say); with
  // `nofile`, under that descriptor limit (soft and hard).
  static std::optional<ServerProcess> Start(const std::string& db, const std::string& log,
                                            const std::vector<std::string>& extra = {}, rlim_t nofile = 0) {
    const off_t log_start = [&] {
      struct stat st {};
      return stat(log.c_str(), &st) == 0 ? st.st_size : 0;
    }();
    const pid_t pid = fork();
    if (pid < 0) return std::nullopt;
    if (pid == 0) {
      const int out = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (out >= 0) {
        dup2(out, STDOUT_FILENO);
        dup2(out, STDERR_FILENO);
      }
      if (nofile != 0) {
        const rlimit limit{nofile, nofile};
        if (setrlimit(RLIMIT_NOFILE, &limit) != 0) _exit(126);
      }
      std::vector<std::string> args = {RATSLAM_SERVER_BINARY, "--listen", "127.0.0.1:0", "--db", db};
      args.insert(args.end(), extra.begin(), extra.end());
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(RATSLAM_SERVER_BINARY, argv.data());
      _exit(127);
    }
    ServerProcess server;
    server.pid_ = pid;
    const std::string prefix = "listening on ";
    for (int attempt = 0; attempt < 500; ++attempt) {
      std::ifstream in(log);
      in.seekg(log_start);
      for (std::string line; std::getline(in, line);) {
        if (line.rfind(prefix, 0) == 0) {
          server.address_ = line.substr(prefix.size());
          return server;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    server.Kill();
    return std::nullopt;
  }

  const std::string& address() const { return address_; }
  pid_t pid() const { return pid_; }

  // Resident memory now (VmRSS), bytes; 0 when unreadable.
  uint64_t ResidentBytes() const {
    std::ifstream status("/proc/" + std::to_string(pid_) + "/status");
    for (std::string line; std::getline(status, line);) {
      if (line.rfind("VmRSS:", 0) == 0) return std::strtoull(line.c_str() + 6, nullptr, 10) * 1024;
    }
    return 0;
  }

  // SIGKILL; returns once the process is gone.
  void Kill() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

  // SIGTERM; the exit status.
  int Stop() {
    kill(pid_, SIGTERM);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

 private:
  pid_t pid_ = -1;
  std::string address_;
};

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_SERVER_PROCESS_H_
