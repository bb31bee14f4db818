// Line plots with axes, ticks, labels, a legend and a title, rendered as PNG by gnuplot (Debian's
// gnuplot-nox; any gnuplot 5 with the pngcairo terminal). The sparsification curves and the
// learning curve of a training run are drawn with it.
#pragma once

#include <cmath>
#include <string>
#include <vector>

namespace fd::io {

struct PlotLine {
  std::string title;           // legend entry
  std::vector<double> x, y;    // the same length; points with a non-finite x or y are left out
  int color = 0;               // index into a ten-colour palette (matplotlib's "tab10")
  bool dashed = false;
  bool points = false;         // a mark at every value (sparse series such as a validation loss)
  bool steps = false;          // a step function: each value holds until the next x (a schedule)
  bool grey = false;           // drawn in grey whatever `color` says (a reference line)
  bool right_axis = false;     // against the right-hand axis (y2label)
};

struct PlotOptions {
  std::string title, xlabel, ylabel;
  std::string y2label;          // the right-hand axis, when a line uses it
  bool log_y2 = false;          // logarithmic right-hand axis (a learning rate)
  bool y_from_zero = false;     // the left axis starts at 0
  double x_min = NAN, x_max = NAN;  // NaN: gnuplot's automatic range
  int width = 800, height = 500;    // pixels
};

// True when a gnuplot program is on the PATH.
bool plotting_available();

// Renders `lines` into a PNG at `png_path`, atomically (a temporary file renamed over it). Throws
// FileError naming the path when gnuplot is missing, fails, or writes nothing; std::invalid_argument
// for lines of unequal length or no line with a finite point.
void write_line_plot(const std::string& png_path, const PlotOptions& options, const std::vector<PlotLine>& lines);

}  // namespace fd::io
