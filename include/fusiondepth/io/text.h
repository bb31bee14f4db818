// Small file utilities: line reading with positions for error messages, number parsing,
// atomic writes, directories.
#pragma once

#include <string>
#include <vector>

namespace fd::io {

// All lines of a text file (without newline characters). Throws FileError naming the path when
// the file is missing or unreadable.
std::vector<std::string> read_lines(const std::string& path);

// Whitespace-separated numbers of `text`. Throws FileError "<path>:<line>: ..." on a token that is
// not a finite number. `line` is 1-based and only used for the message.
std::vector<double> parse_numbers(const std::string& text, const std::string& path, int line);

// Writes `content` to `path` atomically: a temporary file in the same folder, flushed, fsynced and
// renamed over the target. A failed write (full disk, permissions) throws FileError with the path
// and leaves any previous file untouched. durable = false skips the fsync (images and other
// outputs that are cheap to rewrite): a crash may then lose the file, but never leaves a torn one
// under its name.
void write_file_atomic(const std::string& path, const std::string& content, bool durable = true);

// Creates the folder and its parents; throws FileError naming it on failure.
void create_directories(const std::string& path);

// Throws FileError "<what> not found: <path>" when the path does not exist.
void require_exists(const std::string& path, const std::string& what);

}  // namespace fd::io
