#include "fusiondepth/nets/resnet.h"

#include <caffe2/serialize/inline_container.h>
#include <caffe2/serialize/read_adapter_interface.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <memory>
#include <unordered_map>
#include <utility>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/layers.h"

namespace fd::nets {

namespace {

// ---------------------------------------------------------------------------------------------
// Blocks (torchvision's BasicBlock and Bottleneck, same submodule names).

torch::nn::Conv2d conv3x3(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Conv2d(
      torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false));
}

torch::nn::Conv2d conv1x1(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1).stride(stride).bias(false));
}

// downsample: "0" 1x1 conv with the block's stride, "1" batch norm.
torch::nn::Sequential make_downsample(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Sequential(conv1x1(in, out, stride), torch::nn::BatchNorm2d(out));
}

class BasicBlockImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kExpansion = 1;

  BasicBlockImpl(int64_t inplanes, int64_t planes, int64_t stride) {
    conv1 = register_module("conv1", conv3x3(inplanes, planes, stride));
    bn1 = register_module("bn1", torch::nn::BatchNorm2d(planes));
    conv2 = register_module("conv2", conv3x3(planes, planes, 1));
    bn2 = register_module("bn2", torch::nn::BatchNorm2d(planes));
    if (stride != 1 || inplanes != planes * kExpansion) {
      downsample = register_module("downsample", make_downsample(inplanes, planes * kExpansion, stride));
    }
  }

  torch::Tensor forward(torch::Tensor x) {
    auto identity = downsample.is_empty() ? x : downsample->forward(x);
    auto out = bn1->forward(conv1->forward(x)).relu_();
    out = bn2->forward(conv2->forward(out));
    out += identity;
    return torch::relu_(out);
  }

 private:
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(BasicBlock);

// torchvision's Bottleneck (ResNet v1.5): the stride sits on the 3x3 conv2.
class BottleneckImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kExpansion = 4;

  BottleneckImpl(int64_t inplanes, int64_t planes, int64_t stride) {
    conv1 = register_module("conv1", conv1x1(inplanes, planes, 1));
    bn1 = register_module("bn1", torch::nn::BatchNorm2d(planes));
    conv2 = register_module("conv2", conv3x3(planes, planes, stride));
    bn2 = register_module("bn2", torch::nn::BatchNorm2d(planes));
    conv3 = register_module("conv3", conv1x1(planes, planes * kExpansion, 1));
    bn3 = register_module("bn3", torch::nn::BatchNorm2d(planes * kExpansion));
    if (stride != 1 || inplanes != planes * kExpansion) {
      downsample = register_module("downsample", make_downsample(inplanes, planes * kExpansion, stride));
    }
  }

  torch::Tensor forward(torch::Tensor x) {
    auto identity = downsample.is_empty() ? x : downsample->forward(x);
    auto out = bn1->forward(conv1->forward(x)).relu_();
    out = bn2->forward(conv2->forward(out)).relu_();
    out = bn3->forward(conv3->forward(out));
    out += identity;
    return torch::relu_(out);
  }

 private:
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(Bottleneck);

template <typename Block>
torch::nn::Sequential make_layer(int64_t& inplanes, int64_t planes, int blocks, int64_t stride) {
  torch::nn::Sequential layer;
  layer->push_back(Block(inplanes, planes, stride));
  inplanes = planes * Block::Impl::kExpansion;
  for (int i = 1; i < blocks; ++i) layer->push_back(Block(inplanes, planes, 1));
  return layer;
}

std::vector<int> block_counts(int num_layers) {
  if (num_layers == 18) return {2, 2, 2, 2};
  return {3, 4, 6, 3};  // 34 and 50
}


// ---------------------------------------------------------------------------------------------
// A small unpickler for state_dict files. LibTorch 1.13's torch::pickle_load turns every
// collections.OrderedDict into None, so the OrderedDict that Python's Module.state_dict() returns
// cannot be read with it (pytorch/pytorch#100741). This reader covers what torch.save writes for a
// dict of tensors (pickle protocol 2, also protocol 4 opcodes): containers, scalars, strings,
// globals, persistent storage ids and torch._utils._rebuild_tensor_v2. Other objects become
// opaque values; BUILD states (the OrderedDict's _metadata) are dropped.

struct PyValue;
using PyRef = std::shared_ptr<PyValue>;

struct PyValue {
  enum class Kind { kNone, kBool, kInt, kFloat, kString, kTuple, kList, kDict, kGlobal, kTensor, kOpaque };
  Kind kind = Kind::kNone;
  int64_t int_value = 0;
  double float_value = 0.0;
  std::string text;                               // string; global: module
  std::string name;                               // global: attribute name
  std::vector<PyRef> items;                       // tuple, list
  std::vector<std::pair<PyRef, PyRef>> entries;   // dict, in insertion order
  torch::Tensor tensor;                           // tensor (storages are 1-D tensors)
};

PyRef make_value(PyValue::Kind kind) {
  auto value = std::make_shared<PyValue>();
  value->kind = kind;
  return value;
}

// Storage element type from the pickled storage class (torch.FloatStorage, ...).
c10::ScalarType storage_dtype(const PyRef& type) {
  FD_CHECK(type->kind == PyValue::Kind::kGlobal && type->text == "torch",
           "unexpected storage type in a persistent id");
  static const std::unordered_map<std::string, c10::ScalarType> kTypes = {
      {"FloatStorage", torch::kFloat},   {"DoubleStorage", torch::kDouble},
      {"HalfStorage", torch::kHalf},     {"BFloat16Storage", torch::kBFloat16},
      {"LongStorage", torch::kLong},     {"IntStorage", torch::kInt},
      {"ShortStorage", torch::kShort},   {"CharStorage", torch::kChar},
      {"ByteStorage", torch::kByte},     {"BoolStorage", torch::kBool}};
  auto it = kTypes.find(type->name);
  FD_CHECK(it != kTypes.end(), "unsupported storage type torch.", type->name);
  return it->second;
}

std::vector<int64_t> int_tuple(const PyRef& value, const char* what) {
  FD_CHECK(value->kind == PyValue::Kind::kTuple || value->kind == PyValue::Kind::kList,
           "expected a tuple for the tensor ", what);
  std::vector<int64_t> out;
  for (const auto& item : value->items) {
    FD_CHECK(item->kind == PyValue::Kind::kInt, "expected integers in the tensor ", what);
    out.push_back(item->int_value);
  }
  return out;
}

class StateDictUnpickler {
 public:
  // load_storage(key, dtype, numel) returns the storage record `key` as a 1-D tensor.
  using StorageLoader = std::function<torch::Tensor(const std::string&, c10::ScalarType, int64_t)>;

  StateDictUnpickler(const char* data, size_t size, StorageLoader load_storage)
      : data_(data), size_(size), load_storage_(std::move(load_storage)) {}

  PyRef run() {
    while (true) {
      const auto op = read<uint8_t>();
      switch (op) {
        case 0x80: read<uint8_t>(); break;   // PROTO
        case 0x95: read<uint64_t>(); break;  // FRAME
        case '.':                            // STOP
          FD_CHECK(!stack_.empty(), "empty pickle");
          return stack_.back();
        case '(': marks_.push_back(stack_.size()); break;  // MARK
        case '0': pop(); break;                              // POP
        case '1': pop_to_mark(); break;                      // POP_MARK
        case '2': push(top()); break;                        // DUP
        case 'N': push(make_value(PyValue::Kind::kNone)); break;
        case 0x88: push_bool(true); break;   // NEWTRUE
        case 0x89: push_bool(false); break;  // NEWFALSE
        case 'J': push_int(read<int32_t>()); break;
        case 'K': push_int(read<uint8_t>()); break;
        case 'M': push_int(read<uint16_t>()); break;
        case 0x8a: push_int(read_long(read<uint8_t>())); break;   // LONG1
        case 0x8b: push_int(read_long(read<uint32_t>())); break;  // LONG4
        case 'G': {                                                // BINFLOAT, big endian
          unsigned char bytes[8];
          for (int i = 7; i >= 0; --i) bytes[i] = read<uint8_t>();
          double value = 0.0;
          std::memcpy(&value, bytes, sizeof(value));
          auto v = make_value(PyValue::Kind::kFloat);
          v->float_value = value;
          push(v);
        } break;
        case 'X': push_string(read<uint32_t>()); break;  // BINUNICODE
        case 0x8c: push_string(read<uint8_t>()); break;  // SHORT_BINUNICODE
        case 0x8d: push_string(read<uint64_t>()); break; // BINUNICODE8
        case 'U': push_string(read<uint8_t>()); break;   // SHORT_BINSTRING
        case 'T': push_string(read<uint32_t>()); break;  // BINSTRING
        case 'C': push_string(read<uint8_t>()); break;   // SHORT_BINBYTES
        case 'B': push_string(read<uint32_t>()); break;  // BINBYTES
        case 0x8e: push_string(read<uint64_t>()); break; // BINBYTES8
        case ')': push(make_value(PyValue::Kind::kTuple)); break;  // EMPTY_TUPLE
        case 't': push_sequence(PyValue::Kind::kTuple, pop_to_mark()); break;
        case 0x85: push_sequence(PyValue::Kind::kTuple, pop_n(1)); break;  // TUPLE1
        case 0x86: push_sequence(PyValue::Kind::kTuple, pop_n(2)); break;  // TUPLE2
        case 0x87: push_sequence(PyValue::Kind::kTuple, pop_n(3)); break;  // TUPLE3
        case ']': push(make_value(PyValue::Kind::kList)); break;  // EMPTY_LIST
        case 'l': push_sequence(PyValue::Kind::kList, pop_to_mark()); break;
        case 'a': {  // APPEND
          auto value = pop();
          if (top()->kind == PyValue::Kind::kList) top()->items.push_back(value);
        } break;
        case 'e': {  // APPENDS
          auto values = pop_to_mark();
          if (top()->kind == PyValue::Kind::kList) {
            top()->items.insert(top()->items.end(), values.begin(), values.end());
          }
        } break;
        case '}': push(make_value(PyValue::Kind::kDict)); break;  // EMPTY_DICT
        case 'd': {                                                // DICT
          auto dict = make_value(PyValue::Kind::kDict);
          set_items(dict, pop_to_mark());
          push(dict);
        } break;
        case 's': {  // SETITEM
          auto value = pop();
          auto key = pop();
          set_items(top(), {key, value});
        } break;
        case 'u': {  // SETITEMS
          auto values = pop_to_mark();
          set_items(top(), values);
        } break;
        case 'c': {  // GLOBAL
          auto module = read_line();
          auto name = read_line();
          push_global(std::move(module), std::move(name));
        } break;
        case 0x93: {  // STACK_GLOBAL
          auto name = pop();
          auto module = pop();
          push_global(module->text, name->text);
        } break;
        case 'q': memo_put(read<uint8_t>()); break;   // BINPUT
        case 'r': memo_put(read<uint32_t>()); break;  // LONG_BINPUT
        case 0x94: memo_put(memo_.size()); break;     // MEMOIZE
        case 'h': memo_get(read<uint8_t>()); break;   // BINGET
        case 'j': memo_get(read<uint32_t>()); break;  // LONG_BINGET
        case 'Q': push(persistent_load(pop())); break;  // BINPERSID
        case 'R': {                                      // REDUCE
          auto args = pop();
          auto callable = pop();
          push(reduce(callable, args));
        } break;
        case 0x81: {  // NEWOBJ
          pop();
          pop();
          push(make_value(PyValue::Kind::kOpaque));
        } break;
        case 0x92: {  // NEWOBJ_EX
          pop();
          pop();
          pop();
          push(make_value(PyValue::Kind::kOpaque));
        } break;
        case 'b': {  // BUILD: the object's state (OrderedDict._metadata) is not needed
          pop();
          FD_CHECK(!stack_.empty(), "pickle BUILD on an empty stack");
        } break;
        default:
          FD_CHECK(false, "unsupported pickle opcode ", static_cast<int>(op), " at byte ", pos_ - 1);
      }
    }
  }

 private:
  template <typename T>
  T read() {
    FD_CHECK(pos_ + sizeof(T) <= size_, "truncated pickle");
    T value;
    std::memcpy(&value, data_ + pos_, sizeof(T));  // little endian, as pickle's binary ints
    pos_ += sizeof(T);
    return value;
  }

  std::string read_bytes(uint64_t n) {
    FD_CHECK(n <= size_ - pos_, "truncated pickle");
    std::string out(data_ + pos_, n);
    pos_ += n;
    return out;
  }

  std::string read_line() {
    const auto* begin = data_ + pos_;
    const auto* end = static_cast<const char*>(std::memchr(begin, '\n', size_ - pos_));
    FD_CHECK(end != nullptr, "truncated pickle");
    pos_ += (end - begin) + 1;
    return std::string(begin, end);
  }

  // Little-endian two's complement integer of n bytes (at most 8).
  int64_t read_long(uint64_t n) {
    FD_CHECK(n <= 8, "pickled integer too large");
    uint64_t value = 0;
    uint8_t last = 0;
    for (uint64_t i = 0; i < n; ++i) {
      last = read<uint8_t>();
      value |= static_cast<uint64_t>(last) << (8 * i);
    }
    if (n > 0 && n < 8 && (last & 0x80)) value |= ~uint64_t{0} << (8 * n);
    return static_cast<int64_t>(value);
  }

  void push(PyRef value) { stack_.push_back(std::move(value)); }

  PyRef pop() {
    FD_CHECK(!stack_.empty(), "malformed pickle (stack underflow)");
    auto value = std::move(stack_.back());
    stack_.pop_back();
    return value;
  }

  PyRef& top() {
    FD_CHECK(!stack_.empty(), "malformed pickle (empty stack)");
    return stack_.back();
  }

  std::vector<PyRef> pop_n(size_t n) {
    FD_CHECK(stack_.size() >= n, "malformed pickle (stack underflow)");
    std::vector<PyRef> out(stack_.end() - static_cast<std::ptrdiff_t>(n), stack_.end());
    stack_.resize(stack_.size() - n);
    return out;
  }

  std::vector<PyRef> pop_to_mark() {
    FD_CHECK(!marks_.empty() && marks_.back() <= stack_.size(), "malformed pickle (no mark)");
    const size_t start = marks_.back();
    marks_.pop_back();
    return pop_n(stack_.size() - start);
  }

  void push_bool(bool value) {
    auto v = make_value(PyValue::Kind::kBool);
    v->int_value = value ? 1 : 0;
    push(v);
  }

  void push_int(int64_t value) {
    auto v = make_value(PyValue::Kind::kInt);
    v->int_value = value;
    push(v);
  }

  void push_string(uint64_t length) {
    auto v = make_value(PyValue::Kind::kString);
    v->text = read_bytes(length);
    push(v);
  }

  void push_sequence(PyValue::Kind kind, std::vector<PyRef> items) {
    auto v = make_value(kind);
    v->items = std::move(items);
    push(v);
  }

  void push_global(std::string module, std::string name) {
    auto v = make_value(PyValue::Kind::kGlobal);
    v->text = std::move(module);
    v->name = std::move(name);
    push(v);
  }

  static void set_items(const PyRef& dict, const std::vector<PyRef>& flat) {
    FD_CHECK(flat.size() % 2 == 0, "malformed pickle (odd number of dict items)");
    if (dict->kind != PyValue::Kind::kDict) return;  // state of an opaque object
    for (size_t i = 0; i < flat.size(); i += 2) dict->entries.emplace_back(flat[i], flat[i + 1]);
  }

  void memo_put(uint64_t id) { memo_[id] = top(); }

  void memo_get(uint64_t id) {
    auto it = memo_.find(id);
    FD_CHECK(it != memo_.end(), "malformed pickle (memo ", id, " unset)");
    push(it->second);
  }

  // ('storage', torch.FloatStorage, key, location, numel) -> a 1-D tensor of the record.
  PyRef persistent_load(const PyRef& pid) {
    FD_CHECK(pid->kind == PyValue::Kind::kTuple && pid->items.size() >= 5 &&
                 pid->items[0]->kind == PyValue::Kind::kString && pid->items[0]->text == "storage" &&
                 pid->items[2]->kind == PyValue::Kind::kString &&
                 pid->items[4]->kind == PyValue::Kind::kInt,
             "unsupported persistent id (expected a storage)");
    const auto dtype = storage_dtype(pid->items[1]);
    const auto& key = pid->items[2]->text;
    auto it = storages_.find(key);
    if (it == storages_.end()) {
      auto value = make_value(PyValue::Kind::kTensor);
      value->tensor = load_storage_(key, dtype, pid->items[4]->int_value);
      it = storages_.emplace(key, value).first;
    }
    return it->second;
  }

  PyRef reduce(const PyRef& callable, const PyRef& args) {
    if (callable->kind != PyValue::Kind::kGlobal) return make_value(PyValue::Kind::kOpaque);
    const auto& module = callable->text;
    const auto& name = callable->name;
    const bool tuple_args = args->kind == PyValue::Kind::kTuple;
    if (module == "collections" && name == "OrderedDict") return make_value(PyValue::Kind::kDict);
    if (module == "torch._utils" && (name == "_rebuild_tensor_v2" || name == "_rebuild_tensor")) {
      FD_CHECK(tuple_args && args->items.size() >= 4 &&
                   args->items[0]->kind == PyValue::Kind::kTensor &&
                   args->items[1]->kind == PyValue::Kind::kInt,
               "malformed ", name, " arguments");
      auto value = make_value(PyValue::Kind::kTensor);
      value->tensor = args->items[0]->tensor.as_strided(int_tuple(args->items[2], "size"),
                                                        int_tuple(args->items[3], "stride"),
                                                        args->items[1]->int_value);
      return value;
    }
    if ((module == "torch._utils" && name == "_rebuild_parameter") ||
        (module == "torch.jit._pickle")) {  // restore_type_tag, build_*list: the first argument
      FD_CHECK(tuple_args && !args->items.empty(), "malformed ", name, " arguments");
      return args->items[0];
    }
    return make_value(PyValue::Kind::kOpaque);
  }

  const char* data_;
  size_t size_;
  size_t pos_ = 0;
  StorageLoader load_storage_;
  std::vector<PyRef> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PyRef> memo_;
  std::unordered_map<std::string, PyRef> storages_;
};

class BytesReadAdapter : public caffe2::serialize::ReadAdapterInterface {
 public:
  explicit BytesReadAdapter(const std::vector<char>& bytes) : bytes_(bytes) {}
  size_t size() const override { return bytes_.size(); }
  size_t read(uint64_t pos, void* buf, size_t n, const char* /*what*/) const override {
    if (pos >= bytes_.size()) return 0;
    n = std::min<size_t>(n, bytes_.size() - pos);
    std::memcpy(buf, bytes_.data() + pos, n);
    return n;
  }

 private:
  const std::vector<char>& bytes_;
};

// The zip archive's data.pkl through StateDictUnpickler (storages from data/<key>).
std::map<std::string, torch::Tensor> read_pickled_dict(const std::vector<char>& bytes) {
  caffe2::serialize::PyTorchStreamReader reader(std::make_shared<BytesReadAdapter>(bytes));
  FD_CHECK(reader.hasRecord("data.pkl"), "no data.pkl in the archive");
  auto [pickle, pickle_size] = reader.getRecord("data.pkl");
  auto load_storage = [&reader](const std::string& key, c10::ScalarType dtype, int64_t numel) {
    FD_CHECK(numel >= 0, "negative storage size");
    auto storage = torch::empty({numel}, torch::TensorOptions().dtype(dtype));
    if (numel == 0) return storage;
    const std::string record = reader.hasRecord("data/" + key) ? "data/" + key : key;
    FD_CHECK(reader.hasRecord(record), "storage record data/", key, " missing");
    auto [data, data_size] = reader.getRecord(record);
    const size_t nbytes = static_cast<size_t>(numel) * c10::elementSize(dtype);
    FD_CHECK(data_size >= nbytes, "storage record data/", key, " too short");
    std::memcpy(storage.data_ptr(), data.get(), nbytes);
    return storage;
  };
  StateDictUnpickler unpickler(static_cast<const char*>(pickle.get()), pickle_size, load_storage);
  auto root = unpickler.run();
  FD_CHECK(root->kind == PyValue::Kind::kDict, "not a dict (a state_dict is a dict of tensors)");
  std::map<std::string, torch::Tensor> out;
  for (const auto& [key, value] : root->entries) {
    if (key->kind == PyValue::Kind::kString && value->kind == PyValue::Kind::kTensor) {
      out[key->text] = value->tensor;
    }
  }
  return out;
}

bool ends_with(const std::string& text, const std::string& suffix) {
  return text.size() >= suffix.size() &&
         text.compare(text.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

// -----------------------------------------------------------------------------------------------

ResNetEncoderImpl::ResNetEncoderImpl(const ResNetOptions& options) : options_(options) {
  options_.Check();
  conv1 = register_module(
      "conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(3 * options_.num_input_images, 64, 7)
                                     .stride(2)
                                     .padding(3)
                                     .bias(false)));
  bn1 = register_module("bn1", torch::nn::BatchNorm2d(64));
  const auto counts = block_counts(options_.num_layers);
  int64_t inplanes = 64;
  auto make = [&](int64_t planes, int blocks, int64_t stride) {
    return options_.num_layers == 50 ? make_layer<Bottleneck>(inplanes, planes, blocks, stride)
                                     : make_layer<BasicBlock>(inplanes, planes, blocks, stride);
  };
  layer1 = register_module("layer1", make(64, counts[0], 1));
  layer2 = register_module("layer2", make(128, counts[1], 2));
  layer3 = register_module("layer3", make(256, counts[2], 2));
  layer4 = register_module("layer4", make(512, counts[3], 2));

  // torchvision's initialisation.
  for (const auto& module : modules(/*include_self=*/false)) {
    if (auto* conv = module->as<torch::nn::Conv2dImpl>()) {
      torch::nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = module->as<torch::nn::BatchNorm2dImpl>()) {
      torch::nn::init::ones_(bn->weight);
      torch::nn::init::zeros_(bn->bias);
    }
  }
}

torch::Tensor ResNetEncoderImpl::normalize_input(const torch::Tensor& x) { return (x - 0.45) / 0.225; }

std::vector<int64_t> ResNetEncoderImpl::channels() const {
  const int64_t e = options_.num_layers == 50 ? 4 : 1;
  return {64, 64 * e, 128 * e, 256 * e, 512 * e};
}

// The stem convolution. On CPU, a stack of n > 1 images is convolved as n three-channel
// convolutions with the matching slices of the weight, summed (the same sum over the input
// channels, regrouped): oneDNN's kernel for three input channels is much faster than its
// general one (bench_ops, the PoseNet's stem forward + backward: 28.8 ms as one six-channel
// convolution, 20.2 ms as two at 96x320 batch 4).
torch::Tensor ResNetEncoderImpl::stem_conv(const torch::Tensor& x) {
  const int64_t n = options_.num_input_images;
  if (n == 1 || !x.device().is_cpu()) return conv1->forward(x);
  namespace F = torch::nn::functional;
  const auto opts = F::Conv2dFuncOptions().stride(conv1->options.stride()).padding(conv1->options.padding());
  torch::Tensor sum;
  for (int64_t i = 0; i < n; ++i) {
    auto part = F::conv2d(x.narrow(1, 3 * i, 3), conv1->weight.narrow(1, 3 * i, 3), opts);
    sum = i == 0 ? part : sum + part;
  }
  return sum;
}

std::vector<torch::Tensor> ResNetEncoderImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == 3 * options_.num_input_images, "ResNetEncoder: input must be [B,",
              3 * options_.num_input_images, ",H,W], got ", x.sizes());
  std::vector<torch::Tensor> features;
  features.reserve(5);
  features.push_back(bn1->forward(stem_conv(normalize_input(x))).relu_());
  features.push_back(layer1->forward(max_pool2d(features.back(), 3, 2, 1)));
  features.push_back(layer2->forward(features.back()));
  features.push_back(layer3->forward(features.back()));
  features.push_back(layer4->forward(features.back()));
  return features;
}

// -----------------------------------------------------------------------------------------------

std::map<std::string, torch::Tensor> read_state_dict(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), path, ": cannot open the weights file");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  FD_CHECK_FILE(!in.bad(), path, ": cannot read the weights file");
  FD_CHECK_FILE(!bytes.empty(), path, ": the weights file is empty");

  std::string error;
  try {
    const c10::IValue value = torch::pickle_load(bytes);
    FD_CHECK_FILE(value.isGenericDict(), path, ": not a state_dict (expected a dict of tensors, got ",
                  value.tagKind(), ")");
    std::map<std::string, torch::Tensor> out;
    for (const auto& entry : value.toGenericDict()) {
      if (entry.key().isString() && entry.value().isTensor()) {
        out[entry.key().toStringRef()] = entry.value().toTensor();
      }
    }
    return out;
  } catch (const core::FileError&) {
    throw;
  } catch (const std::exception& e) {
    error = core::first_line(e.what());
  }
  // torch::pickle_load failed: Python's OrderedDict state_dicts land here.
  try {
    return read_pickled_dict(bytes);
  } catch (const std::exception& e) {
    const std::string reason = core::first_line(e.what());
    FD_CHECK_FILE(false, path,
                  ": cannot read a state_dict (expected a zip file written by Python's "
                  "torch.save(model.state_dict(), path), PyTorch >= 1.6, or by "
                  "save_resnet_weights): ",
                  reason, reason == error ? "" : " (torch::pickle_load: " + error + ")");
  }
  return {};
}

int64_t load_resnet_weights(ResNetEncoder& encoder, const std::string& path) {
  const auto state = read_state_dict(path);
  const auto& options = encoder->options();
  const int64_t n = options.num_input_images;
  // Check everything first, so that a failed load leaves the encoder untouched.
  std::vector<std::pair<torch::Tensor, torch::Tensor>> copies;  // (target, source)
  auto match = [&](const std::string& name, const torch::Tensor& target, bool required) {
    auto it = state.find(name);
    if (it == state.end()) {
      FD_CHECK_FILE(!required, path, ": parameter '", name, "' of the ResNet-", options.num_layers,
                    " encoder is missing from the file");
      return;
    }
    auto source = it->second;
    if (name == "conv1.weight" && n > 1 && source.dim() == 4 && target.dim() == 4 &&
        source.size(1) * n == target.size(1) && source.size(0) == target.size(0) &&
        source.size(2) == target.size(2) && source.size(3) == target.size(3)) {
      source = source.repeat({1, n, 1, 1}) / static_cast<double>(n);
    }
    FD_CHECK_FILE(source.sizes() == target.sizes(), path, ": parameter '", name, "' has shape ",
                  source.sizes(), " in the file but ", target.sizes(), " in the ResNet-",
                  options.num_layers, " encoder");
    copies.emplace_back(target, source);
  };
  for (const auto& item : encoder->named_parameters()) match(item.key(), item.value(), true);
  for (const auto& item : encoder->named_buffers()) {
    match(item.key(), item.value(), !ends_with(item.key(), "num_batches_tracked"));
  }
  torch::NoGradGuard no_grad;
  for (auto& [target, source] : copies) target.copy_(source);
  return static_cast<int64_t>(copies.size());
}

void save_resnet_weights(const ResNetEncoder& encoder, const std::string& path) {
  c10::Dict<std::string, torch::Tensor> dict;
  for (const auto& item : encoder->named_parameters()) dict.insert(item.key(), item.value().detach());
  for (const auto& item : encoder->named_buffers()) dict.insert(item.key(), item.value().detach());
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(dict));
  io::write_file_atomic(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace fd::nets
