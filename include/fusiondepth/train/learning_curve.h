// The learning curve of a training run: training loss, validation loss and learning rate against
// the step, drawn from its log.csv (io/plot.h).
#pragma once

#include <string>

namespace fd::train {

// Reads log.csv (a header with step, loss, val_loss and lr columns) and writes the PNG: the
// training loss (solid), the validation loss where it was measured (marks), the learning rate on a
// logarithmic right-hand axis (dashed). Throws FileError naming the file for a log without those
// columns or rows, and as io::write_line_plot does.
void write_learning_curve(const std::string& log_csv, const std::string& png_path, const std::string& title);

}  // namespace fd::train
