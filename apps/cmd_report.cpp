// fusiondepth report: the demo's report.json from the JSON of each evaluation, and the summary
// tables printed from it (overall rows, pixel groups, sparsification).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "commands.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/eval/metrics.h"
#include "fusiondepth/io/json.h"

namespace fd::apps {
namespace {

// "NAME=VALUE" -> {NAME, VALUE}; names are JSON keys of the report.
std::pair<std::string, std::string> split_assignment(const std::string& text, const char* what) {
  const auto eq = text.find('=');
  FD_CHECK_ARG(eq != std::string::npos && eq > 0 && eq + 1 < text.size(), "report: ", what,
               " expects NAME=VALUE, got '", text, "'");
  return {text.substr(0, eq), text.substr(eq + 1)};
}

std::string three(const io::Json& m) {
  const auto at = [&](const char* key) {
    if (!m.contains(key) || !m[key].is_number()) return std::string("nan");
    char buffer[32];
    std::snprintf(buffer, sizeof(buffer), "%.3f", m[key].get<double>());
    return std::string(buffer);
  };
  return at("abs_rel") + " / " + at("rmse") + " / " + at("one_minus_a1");
}

}  // namespace

Runner add_report(CLI::App& app) {
  struct Args {
    std::string out;
    std::vector<std::string> entries, meta;
    bool overwrite = false;
  };
  auto args = std::make_shared<Args>();
  app.footer(
      "Example:\n"
      "  fusiondepth report --out runs/demo/report.json mono=runs/demo/mono.json fused=runs/demo/fused.json \\\n"
      "      --meta low_texture_grain=0.4\n"
      "Each ENTRY is NAME=FILE, a JSON that evaluate --json wrote; report.json holds them under their names.");
  app.add_option("entries", args->entries, "NAME=FILE: an evaluation's JSON (evaluate --json)")->required();
  app.add_option("--out", args->out, "Write the report here (JSON)")->required();
  app.add_option("--meta", args->meta, "NAME=VALUE: a value of the run to keep beside the entries (repeatable)");
  app.add_flag("--overwrite", args->overwrite, "Replace an existing --out");
  return [=] {
    refuse_to_overwrite("report", args->out, args->overwrite, "a file");
    io::Json report = io::Json::object();
    std::vector<std::string> names;
    for (const auto& entry : args->entries) {
      const auto [name, path] = split_assignment(entry, "an entry");
      FD_CHECK_ARG(!report.contains(name), "report: entry '", name, "' given twice");
      io::Json json = io::read_json(path);
      eval::errors_from_json(json, path);  // an evaluation's JSON, or a clear error naming the file
      report[name] = std::move(json);
      names.push_back(name);
    }
    for (const auto& m : args->meta) {
      const auto [name, text] = split_assignment(m, "--meta");
      FD_CHECK_ARG(!report.contains(name), "report: --meta '", name, "' is also an entry's name");
      // A number or true/false stays one; anything else is a string.
      const io::Json value = io::Json::parse(text, nullptr, /*allow_exceptions=*/false);
      report[name] = value.is_discarded() || value.is_object() || value.is_array() ? io::Json(text) : value;
    }
    io::write_json(args->out, report);

    const auto label_of = [&](const std::string& name) {
      const auto& j = report[name];
      const std::string label = j.contains("label") && j["label"].is_string() ? j["label"].get<std::string>() : name;
      return j.contains("scaling") && j["scaling"].is_string() ? label + " [" + j["scaling"].get<std::string>() + "]"
                                                               : label;
    };
    size_t width = 0;
    for (const auto& name : names) {
      width = std::max(width, label_of(name).size());
      if (report[name].contains("groups")) {
        for (const auto& [group, _] : report[name]["groups"].items()) {
          width = std::max(width, label_of(name).size() + group.size() + 4);
        }
      }
    }
    const int w = static_cast<int>(width);
    std::string out = eval::table_header(w) + "\n";
    for (const auto& name : names) {
      out += eval::table_row(eval::errors_from_json(report[name], name), label_of(name), w) + "\n";
    }
    std::string groups;
    for (const auto& name : names) {
      if (!report[name].contains("groups")) continue;
      for (const auto& [group, errors] : report[name]["groups"].items()) {
        groups += eval::table_row(eval::errors_from_json(errors, name + "." + group), "  " + label_of(name) + ": " + group,
                                  w) + "\n";
      }
    }
    if (!groups.empty()) out += "\nper pixel group (synthetic labels):\n" + groups;
    std::string ause;
    for (const auto& name : names) {
      const auto& j = report[name];
      if (j.contains("ause_before") && j.contains("ause_after")) {
        ause += "  " + label_of(name) + ": before refinement " + three(j["ause_before"]) + ", after " +
                three(j["ause_after"]) + "\n";
      } else if (j.contains("ause")) {
        ause += "  " + label_of(name) + ": by uncertainty " + three(j["ause"]) +
                (j.contains("ause_entropy") ? ", by entropy " + three(j["ause_entropy"]) : std::string()) + "\n";
      }
    }
    if (!ause.empty()) out += "\nAUSE abs_rel / rmse / 1-d1 (sparsification against the oracle; lower is better):\n" + ause;
    std::fputs(out.c_str(), stdout);
    std::printf("\nreport: %s\n", args->out.c_str());
    return 0;
  };
}

}  // namespace fd::apps
