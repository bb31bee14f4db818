#include "fusiondepth/train/learning_curve.h"

#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/plot.h"
#include "fusiondepth/io/text.h"

namespace fd::train {
namespace {

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream stream(line);
  std::string cell;
  while (std::getline(stream, cell, ',')) out.push_back(cell);
  return out;
}

double to_number(const std::string& text) {
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  return end != text.c_str() && *end == '\0' ? v : NAN;
}

}  // namespace

void write_learning_curve(const std::string& log_csv, const std::string& png_path, const std::string& title) {
  const auto lines = io::read_lines(log_csv);
  FD_CHECK_FILE(lines.size() >= 2, log_csv, ": no training step logged yet");
  const auto header = split(lines[0]);
  std::map<std::string, size_t> column;
  for (size_t i = 0; i < header.size(); ++i) column[header[i]] = i;
  for (const char* name : {"step", "loss", "val_loss", "lr"}) {
    FD_CHECK_FILE(column.count(name) == 1, log_csv, ": no '", name, "' column in its header");
  }
  io::PlotLine loss, val, lr;
  loss.title = "training loss";
  val.title = "validation loss";
  lr.title = "learning rate (right axis)";
  loss.color = 0;
  val.color = 1;
  val.points = true;
  lr.grey = true;
  lr.dashed = true;
  lr.right_axis = true;
  lr.steps = true;
  for (size_t i = 1; i < lines.size(); ++i) {
    const auto cells = split(lines[i]);
    if (cells.size() != header.size()) continue;  // a row being written when the file was read
    const double step = to_number(cells[column["step"]]);
    loss.x.push_back(step);
    loss.y.push_back(to_number(cells[column["loss"]]));
    val.x.push_back(step);
    val.y.push_back(to_number(cells[column["val_loss"]]));
    lr.x.push_back(step);
    lr.y.push_back(to_number(cells[column["lr"]]));
  }
  io::PlotOptions o;
  o.title = title;
  o.xlabel = "step";
  o.ylabel = "loss";
  o.y2label = "learning rate";
  o.log_y2 = true;
  io::write_line_plot(png_path, o, {loss, val, lr});
}

}  // namespace fd::train
