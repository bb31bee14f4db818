// Three layers of the Monodepth2 networks computed faster on CPU than LibTorch 1.13's own CPU
// kernels, with the same values and gradients (tested against them): the encoders' max pooling,
// the depth decoder's reflection padding and its one-channel heads. Elsewhere (other devices, inputs that are not
// contiguous NCHW, or while torch::jit::tracer records a module for export) they call the ATen
// operator itself, so that an exported module holds the standard operator.
#pragma once

#include <torch/types.h>

namespace fd::nets {

// torch::max_pool2d(x, kernel, stride, padding) of a [N,C,H,W] tensor. On CPU the pooling runs
// in ATen's channels-last kernel (13x faster than its NCHW kernel in forward: 0.64 against 8.3 ms
// at [4,64,48,160]) and the backward in its NCHW kernel from the same indices (the channels-last
// backward is the slower one); the result is NCHW again.
torch::Tensor max_pool2d(const torch::Tensor& x, int64_t kernel, int64_t stride, int64_t padding);

// torch::reflection_pad2d(x, {pad, pad, pad, pad}) of a [N,C,H,W] tensor, pad < H and pad < W. On
// CPU, forward and backward are one pass per image plane (row copies; the backward adds the
// reflected rows and columns in ATen's order, so the gradient has the same bits). It pads
// bfloat16 and half too (LibTorch 1.13 cannot; under autocast it pads in float32): the same
// values, the gradient summed in float32 and rounded once. Twice differentiable only through the
// ATen path.
torch::Tensor reflection_pad2d(const torch::Tensor& x, int64_t pad);

// torch::conv2d(x, weight, bias) for a 3x3 weight with one output channel ([1,C,3,3], stride 1, no
// padding; bias [1] or undefined): the depth decoder's disparity and uncertainty heads, which
// oneDNN runs at about 10 GFLOP/s. On CPU (float32/float64, not under autocast) a direct kernel:
// forward one pass per output row, input gradient one pass per input row, weight gradient nine
// sums per input channel in a fixed order (deterministic on a given machine: the AVX-512 copy may
// round differently through FMA). Equal to the convolution up to the order of its sums. Twice differentiable only through the ATen path.
torch::Tensor conv3x3_one_output(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);

namespace detail {
// Whether the CPU kernels above apply to x (enabled, CPU, 4-D, contiguous NCHW, floating, not
// tracing).
bool cpu_layer_kernel_applies(const torch::Tensor& x);
// On by default; off, the functions above call the ATen operator (for benchmarks' before/after).
void set_cpu_layer_kernels_enabled(bool enabled);
}  // namespace detail

}  // namespace fd::nets
