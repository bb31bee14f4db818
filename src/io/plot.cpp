#include "fusiondepth/io/plot.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

extern char** environ;

namespace fd::io {
namespace {

namespace fs = std::filesystem;

// matplotlib's tab10.
const char* const kPalette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};

// A gnuplot string literal: single quotes, a quote doubled.
std::string quoted(const std::string& text) {
  std::string out = "'";
  for (const char ch : text) {
    if (ch == '\'') out += "''";
    else if (ch == '\n' || ch == '\r') out += ' ';
    else out += ch;
  }
  return out + "'";
}

std::string number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.9g", v);
  return buffer;
}

std::string find_gnuplot() {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path != nullptr ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    if (dir.empty()) continue;
    const fs::path candidate = fs::path(dir) / "gnuplot";
    if (::access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  return "";
}

// Runs `gnuplot script`, its output into `log`; the exit status (-1 when it could not start).
int run_gnuplot(const std::string& gnuplot, const std::string& script, const std::string& log) {
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  std::string arg0 = gnuplot, arg1 = script;
  char* argv[] = {arg0.data(), arg1.data(), nullptr};
  pid_t pid = 0;
  const int spawned = posix_spawn(&pid, gnuplot.c_str(), &actions, nullptr, argv, environ);
  posix_spawn_file_actions_destroy(&actions);
  if (spawned != 0) return -1;
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

}  // namespace

bool plotting_available() { return !find_gnuplot().empty(); }

void write_line_plot(const std::string& png_path, const PlotOptions& o, const std::vector<PlotLine>& lines) {
  FD_CHECK_ARG(o.width >= 64 && o.height >= 64, "plot ", png_path, ": size ", o.width, "x", o.height, " too small");
  std::string data, plot;
  bool any = false, right = false;
  for (size_t i = 0; i < lines.size(); ++i) {
    const auto& l = lines[i];
    FD_CHECK_ARG(l.x.size() == l.y.size(), "plot ", png_path, ": line '", l.title, "' has ", l.x.size(),
                 " x and ", l.y.size(), " y values");
    std::string block;
    for (size_t k = 0; k < l.x.size(); ++k) {
      const bool log_axis = l.right_axis && o.log_y2;
      if (std::isfinite(l.x[k]) && std::isfinite(l.y[k]) && (!log_axis || l.y[k] > 0)) {
        block += number(l.x[k]) + " " + number(l.y[k]) + "\n";
      }
    }
    if (block.empty()) continue;  // nothing to draw (a validation loss before its first value)
    any = true;
    right = right || l.right_axis;
    const std::string name = "$line" + std::to_string(i);
    data += name + " << EOD\n" + block + "EOD\n";
    const std::string colour = l.grey ? "#7f7f7f" : kPalette[((l.color % 10) + 10) % 10];
    plot += std::string(plot.empty() ? "plot " : ", \\\n     ") + name + " using 1:2" +
            (l.right_axis ? " axes x1y2" : "") + (l.points ? " with linespoints pt 7 ps 0.6" : l.steps ? " with steps" : " with lines") +
            " lw " + (l.dashed || l.grey ? "1.5" : "2") + (l.dashed ? " dt 2" : "") + " lc rgb '" + colour +
            "' title " + quoted(l.title);
  }
  FD_CHECK_ARG(any, "plot ", png_path, ": no line has a finite point");

  const fs::path target(png_path);
  if (target.has_parent_path()) create_directories(target.parent_path().string());
  const std::string stem = png_path + ".tmp" + std::to_string(::getpid());
  const std::string tmp_png = stem + ".png", script_path = stem + ".gp", log_path = stem + ".log";
  std::string script = "set terminal pngcairo size " + std::to_string(o.width) + "," + std::to_string(o.height) +
                       " noenhanced font 'DejaVu Sans,10'\nset output " + quoted(tmp_png) + "\n" + data +
                       "set title " + quoted(o.title) + "\nset xlabel " + quoted(o.xlabel) + "\nset ylabel " +
                       quoted(o.ylabel) + "\nset grid\nset key below\n";
  if (std::isfinite(o.x_min) || std::isfinite(o.x_max)) {
    script += "set xrange [" + (std::isfinite(o.x_min) ? number(o.x_min) : std::string("*")) + ":" +
              (std::isfinite(o.x_max) ? number(o.x_max) : std::string("*")) + "]\n";
  }
  if (o.y_from_zero) script += "set yrange [0:*]\n";
  if (right) {
    script += "set ytics nomirror\nset y2tics\nset y2label " + quoted(o.y2label) + "\n";
    if (o.log_y2) script += "set logscale y2\nset format y2 '%.0e'\n";
  }
  script += plot + "\nset output\n";
  const auto cleanup = [&] {
    std::error_code ec;
    fs::remove(script_path, ec);
    fs::remove(log_path, ec);
    fs::remove(tmp_png, ec);
  };
  write_file_atomic(script_path, script, /*durable=*/false);
  const std::string gnuplot = find_gnuplot();
  const int status = gnuplot.empty() ? -1 : run_gnuplot(gnuplot, script_path, log_path);
  std::string message;
  if (status != 0) {
    std::ifstream log(log_path);
    std::getline(log, message);
  }
  const bool written = status == 0 && fs::exists(tmp_png) && fs::file_size(tmp_png) > 0;
  if (written) {
    std::error_code ec;
    fs::rename(tmp_png, png_path, ec);
    cleanup();
    FD_CHECK_FILE(!ec, "plot ", png_path, ": cannot write it (", ec.message(), ")");
    return;
  }
  cleanup();
  FD_CHECK_FILE(!gnuplot.empty(), "plot ", png_path, ": gnuplot not found on the PATH (Debian: apt-get install gnuplot-nox)");
  FD_CHECK_FILE(false, "plot ", png_path, ": gnuplot failed",
                message.empty() ? std::string() : " (" + core::printable(message) + ")");
}

}  // namespace fd::io
