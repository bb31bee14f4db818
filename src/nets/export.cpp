#include "fusiondepth/nets/export.h"

#include <torch/csrc/jit/api/module.h>
#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/torch.h>

#include <cctype>
#include <sstream>
#include <unordered_map>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/text.h"

namespace fd::nets {

namespace {

// "fd::nets::ResNetEncoderImpl" -> "ResNetEncoder" (TorchScript class names are identifiers).
std::string class_name(const torch::nn::Module& m) {
  std::string name = m.name();
  const auto colon = name.rfind("::");
  if (colon != std::string::npos) name = name.substr(colon + 2);
  if (name.size() > 4 && name.compare(name.size() - 4, 4, "Impl") == 0) name.resize(name.size() - 4);
  for (auto& c : name) {
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  }
  return name.empty() ? "Module" : name;
}

// Mirrors an nn::Module tree as TorchScript modules holding the *same* tensors, so that the
// tracer (given the root as `self`) records every use of a parameter as an attribute read
// instead of baking it into the graph as a constant.
void mirror(torch::nn::Module& from, torch::jit::Module& to,
            const std::shared_ptr<torch::jit::CompilationUnit>& cu, const std::string& qualname) {
  for (const auto& p : from.named_parameters(/*recurse=*/false)) {
    to.register_parameter(p.key(), p.value(), /*is_buffer=*/false);
  }
  for (const auto& b : from.named_buffers(/*recurse=*/false)) {
    to.register_buffer(b.key(), b.value());
  }
  for (const auto& c : from.named_children()) {
    torch::jit::Module child(c10::QualifiedName(qualname, class_name(*c.value())), cu, /*shouldMangle=*/true);
    mirror(*c.value(), child, cu, qualname);
    to.register_module(c.key(), child);
  }
}

std::string options_json(const DepthNetOptions& o, const ExportOptions& e) {
  const io::Json json = {{"num_layers", o.num_layers},
                         {"min_depth", o.min_depth},
                         {"max_depth", o.max_depth},
                         {"uncertainty", o.uncertainty},
                         {"traced_at", {e.trace_height, e.trace_width}},
                         {"outputs", {"depth", "inv_depth_std"}}};
  return io::json_text(json);
}

}  // namespace

void export_depth_net(DepthNet& net, const std::string& path, const ExportOptions& e) {
  FD_CHECK_ARG(e.trace_height % 32 == 0 && e.trace_width % 32 == 0 && e.trace_height >= 64 && e.trace_width >= 64,
               "export: the trace size must be multiples of 32, at least 64, got ", e.trace_height, "x",
               e.trace_width);
  net->to(torch::kCPU);
  net->eval();
  const DepthNetOptions o = net->options();

  auto cu = std::make_shared<torch::jit::CompilationUnit>();
  const std::string ns = "__torch__.fusiondepth";
  torch::jit::Module root(c10::QualifiedName(ns, "DepthNet"), cu, /*shouldMangle=*/true);
  mirror(*net, root, cu, ns);

  torch::NoGradGuard no_grad;
  const auto example = torch::rand({1, 3, e.trace_height, e.trace_width});
  auto traced = [&](torch::jit::Stack inputs) -> torch::jit::Stack {
    const auto image = inputs.at(0).toTensor();
    const auto e = depth_estimate(net->forward(image), o);
    const auto inv_std = e.inv_depth_std.defined() ? e.inv_depth_std : image.narrow(1, 0, 0);
    return {c10::ivalue::Tuple::create({e.depth, inv_std})};
  };
  auto result = torch::jit::tracer::trace(
      {example}, traced, [](const torch::autograd::Variable&) { return std::string(); },
      /*strict=*/true, /*force_outplace=*/false, &root, {"image"});
  auto graph = result.first->graph;
  auto fn = cu->create_function(c10::QualifiedName(*root.type()->name(), "forward"), graph);
  root.type()->addMethod(fn);

  std::ostringstream bytes;
  root.save(bytes, {{"fusiondepth.json", options_json(o, e)}});
  io::write_file_atomic(path, bytes.str());
}

}  // namespace fd::nets
