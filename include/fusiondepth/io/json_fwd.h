// io::Json declared for headers that only name it (see fusiondepth/io/json.h for the rest).
#pragma once

#include <nlohmann/json_fwd.hpp>

namespace fd::io {

using Json = nlohmann::ordered_json;

}  // namespace fd::io
