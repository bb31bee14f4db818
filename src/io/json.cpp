#include "fusiondepth/io/json.h"

#include <fstream>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::io {

std::string json_text(const Json& value) {
  return value.dump(-1, ' ', /*ensure_ascii=*/false, nlohmann::json::error_handler_t::replace) + "\n";
}

void write_json(const std::string& path, const Json& value) { write_file_atomic(path, json_text(value)); }

Json read_json(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "JSON file not found or unreadable: ", path);
  std::stringstream buffer;
  buffer << in.rdbuf();
  try {
    return Json::parse(buffer.str());
  } catch (const nlohmann::json::exception& e) {
    FD_CHECK_FILE(false, path, ": not valid JSON (", e.what(), ")");
  }
  return {};
}

}  // namespace fd::io
