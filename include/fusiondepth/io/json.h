// JSON for every file the program writes and reads back (evaluation results, the demo's report,
// an export's metadata), through nlohmann/json. Keys keep the order in which they were set, so a
// file reads in the order the program reports.
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "fusiondepth/io/json_fwd.h"

namespace fd::io {

// One line, compact, with a trailing newline. Non-finite numbers are written as null and bytes
// that are not UTF-8 (a label from the command line) as U+FFFD.
std::string json_text(const Json& value);

// Writes json_text(value) atomically (write_file_atomic).
void write_json(const std::string& path, const Json& value);

// Parses a JSON file. Throws FileError naming the path when it is missing, unreadable or not JSON.
Json read_json(const std::string& path);

}  // namespace fd::io
