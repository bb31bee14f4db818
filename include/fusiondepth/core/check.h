// Errors and checks. Everything that can go wrong with input data, files or options throws;
// `main` catches once, prints one line and exits non-zero. Tensor contracts use TORCH_CHECK.
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace fd::core {

// Concatenates the arguments with operator<< into one string.
template <typename... Args>
std::string str_cat(Args&&... args) {
  std::ostringstream stream;
  (stream << ... << std::forward<Args>(args));
  return stream.str();
}

// Text from a file or the user made safe to put in a one-line message: bytes outside printable
// ASCII become \xNN (a NUL would cut the message short, a newline would split it), and more than
// max_length characters are cut with "...".
std::string printable(const std::string& text, size_t max_length = 60);

// The first line of a message (LibTorch's and yaml-cpp's errors append backtraces and context on
// further lines): what goes into our one-line errors.
inline std::string first_line(const std::string& text) { return text.substr(0, text.find('\n')); }

// A file that is missing, unreadable or malformed. The message names the path (and line).
class FileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace fd::core

// Throws std::runtime_error with the message built from the remaining arguments.
#define FD_CHECK(cond, ...)                                                  \
  do {                                                                       \
    if (!(cond)) throw std::runtime_error(::fd::core::str_cat(__VA_ARGS__)); \
  } while (false)

// Throws std::invalid_argument: for bad options, config values and command-line arguments.
#define FD_CHECK_ARG(cond, ...)                                                  \
  do {                                                                           \
    if (!(cond)) throw std::invalid_argument(::fd::core::str_cat(__VA_ARGS__)); \
  } while (false)

// Throws fd::core::FileError: for missing or malformed files. Name the path in the message.
#define FD_CHECK_FILE(cond, ...)                                                \
  do {                                                                          \
    if (!(cond)) throw ::fd::core::FileError(::fd::core::str_cat(__VA_ARGS__)); \
  } while (false)
