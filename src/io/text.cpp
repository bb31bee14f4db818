#include "fusiondepth/io/text.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fusiondepth/core/check.h"

namespace fd::io {

namespace fs = std::filesystem;

std::vector<std::string> read_lines(const std::string& path) {
  std::ifstream in(path);
  FD_CHECK_FILE(in.good(), "cannot open ", path, ": ",
                fs::exists(path) ? "file is not readable" : "file not found");
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.push_back(line);
  }
  FD_CHECK_FILE(!in.bad(), "error while reading ", path);
  return lines;
}

std::vector<double> parse_numbers(const std::string& text, const std::string& path, int line) {
  std::vector<double> values;
  std::istringstream stream(text);
  std::string token;
  while (stream >> token) {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(token.c_str(), &end);
    FD_CHECK_FILE(end != token.c_str() && *end == '\0' && errno != ERANGE && std::isfinite(v), path,
                  ":", line, ": expected a number, got '", core::printable(token), "'");
    values.push_back(v);
  }
  return values;
}

void write_file_atomic(const std::string& path, const std::string& content, bool durable) {
  const fs::path target(path);
  if (target.has_parent_path()) create_directories(target.parent_path().string());
  static std::atomic<uint64_t> counter{0};
  const std::string tmp = path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  FD_CHECK_FILE(fd >= 0, "cannot write ", path, ": ", std::strerror(errno));
  size_t written = 0;
  while (written < content.size()) {
    const ssize_t n = ::write(fd, content.data() + written, content.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      FD_CHECK_FILE(false, "cannot write ", path, ": ", std::strerror(err));
    }
    written += static_cast<size_t>(n);
  }
  const bool synced = !durable || ::fsync(fd) == 0;
  const int sync_err = errno;
  const bool closed = ::close(fd) == 0;
  if (!synced || !closed) {
    ::unlink(tmp.c_str());
    FD_CHECK_FILE(false, "cannot write ", path, ": ", std::strerror(synced ? errno : sync_err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    FD_CHECK_FILE(false, "cannot write ", path, ": ", std::strerror(err));
  }
}

void create_directories(const std::string& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  FD_CHECK_FILE(!ec && fs::is_directory(path), "cannot create directory ", path, ": ",
                ec ? ec.message() : "a file with that name exists");
}

void require_exists(const std::string& path, const std::string& what) {
  FD_CHECK_FILE(fs::exists(path), what, " not found: ", path);
}

}  // namespace fd::io
