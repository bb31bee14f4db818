#include "fusiondepth/io/state_dict.h"

#include <caffe2/serialize/inline_container.h>
#include <caffe2/serialize/read_adapter_interface.h>
#include <torch/torch.h>

#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <memory>
#include <unordered_map>
#include <utility>

#include "fusiondepth/core/check.h"

namespace fd::io {

namespace {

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

// A view (size, stride, offset) must lie inside its storage of `numel` elements (overflow-safe).
void check_view(const std::vector<int64_t>& size, const std::vector<int64_t>& stride, int64_t offset, int64_t numel) {
  FD_CHECK(size.size() == stride.size(), "malformed tensor (", size.size(), " sizes, ", stride.size(), " strides)");
  FD_CHECK(offset >= 0, "malformed tensor (negative storage offset)");
  int64_t last = offset;  // the highest element the view reaches
  for (size_t i = 0; i < size.size(); ++i) {
    FD_CHECK(size[i] >= 0 && stride[i] >= 0, "malformed tensor (negative size or stride)");
    if (size[i] == 0) return;  // an empty view reads nothing
    int64_t reach = 0;
    FD_CHECK(!__builtin_mul_overflow(size[i] - 1, stride[i], &reach) && !__builtin_add_overflow(last, reach, &last),
             "malformed tensor (its view overflows)");
  }
  FD_CHECK(last < numel, "malformed tensor (a view of ",
           size.size(), " dims reaches element ", last, " of a storage of ", numel, ")");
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
      const auto size = int_tuple(args->items[2], "size");
      const auto stride = int_tuple(args->items[3], "stride");
      const int64_t offset = args->items[1]->int_value;
      check_view(size, stride, offset, args->items[0]->tensor.numel());
      auto value = make_value(PyValue::Kind::kTensor);
      value->tensor = args->items[0]->tensor.as_strided(size, stride, offset);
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
  auto load_storage = [&reader, &bytes](const std::string& key, c10::ScalarType dtype, int64_t numel) {
    FD_CHECK(numel >= 0, "negative storage size");
    // No storage is larger than the file that holds it: checked before anything is allocated.
    const auto element = static_cast<int64_t>(c10::elementSize(dtype));
    FD_CHECK(numel <= static_cast<int64_t>(bytes.size()) / element, "storage data/", key, " of ", numel,
             " elements does not fit in a file of ", bytes.size(), " bytes");
    auto storage = torch::empty({numel}, torch::TensorOptions().dtype(dtype));
    if (numel == 0) return storage;
    const std::string record = reader.hasRecord("data/" + key) ? "data/" + key : key;
    FD_CHECK(reader.hasRecord(record), "storage record data/", key, " missing");
    auto [data, data_size] = reader.getRecord(record);
    const size_t nbytes = static_cast<size_t>(numel * element);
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

}  // namespace

std::map<std::string, torch::Tensor> read_state_dict(const std::vector<char>& bytes, const std::string& path) {
  FD_CHECK_FILE(!bytes.empty(), path, ": the weights file is empty");
  // Not torch::pickle_load: LibTorch 1.13's reads past the end of the buffer on a malformed zip
  // (its VectorReader copies whatever length miniz asks for; found by fuzzing), and it cannot
  // read Python's OrderedDict. This reader goes through a bounded adapter.
  try {
    return read_pickled_dict(bytes);
  } catch (const std::exception& e) {
    FD_CHECK_FILE(false, path,
                  ": cannot read a state_dict (expected a zip file written by Python's "
                  "torch.save(model.state_dict(), path), PyTorch >= 1.6, or by torch::pickle_save of a dict "
                  "of tensors): ",
                  core::first_line(e.what()));
  }
  return {};
}

std::map<std::string, torch::Tensor> read_state_dict(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), path, ": cannot open the weights file");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  FD_CHECK_FILE(!in.bad(), path, ": cannot read the weights file");
  return read_state_dict(bytes, path);
}

}  // namespace fd::io
