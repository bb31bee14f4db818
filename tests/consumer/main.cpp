// A program outside the project that links the installed library.
#include <fusiondepth/eval/metrics.h>

#include <cstdio>

#include <ATen/ATen.h>

int main() {
  auto gt = at::full({4, 4}, 10.0);
  auto pred = at::full({4, 4}, 5.0);
  fd::eval::DepthErrorOptions options;
  options.median_scaling = true;
  const auto e = fd::eval::compute_depth_errors(pred, gt, options);
  std::printf("consumer: abs_rel=%g a1=%g scale=%g\n", e.abs_rel, e.a1, e.scale);
  return (e.abs_rel < 1e-9 && e.a1 == 1.0 && e.scale == 2.0) ? 0 : 1;
}
