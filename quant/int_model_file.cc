#include "quant/int_model_file.h"

#include <zlib.h>

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/util/atomic_file.h"

namespace nanotune::quant {
namespace {

constexpr int64_t kMaxElements = int64_t{1} << 28;

uint32_t Crc32(std::string_view bytes) {
  return static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(bytes.data()), static_cast<uInt>(bytes.size())));
}

class Writer {
 public:
  template <typename T>
  void Put(T v) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));  // x86-64 and RISC-V are little-endian
    out_.append(b, sizeof(T));
  }
  template <typename T>
  void PutArray(const std::vector<T>& v) {
    Put<uint32_t>(static_cast<uint32_t>(v.size()));
    out_.append(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  }
  std::string& bytes() { return out_; }

 private:
  std::string out_;
};

class Reader {
 public:
  Reader(const std::string& bytes, const std::string& path) : bytes_(bytes), path_(path) {}
  [[noreturn]] void Fail(const std::string& field, const std::string& what) const {
    throw std::runtime_error(path_ + ": field '" + field + "' at byte " + std::to_string(pos_) + ": " + what);
  }
  template <typename T>
  T Get(const std::string& field) {
    if (pos_ + sizeof(T) > bytes_.size()) Fail(field, "file is truncated");
    T v;
    std::memcpy(&v, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return v;
  }
  template <typename T>
  std::vector<T> GetArray(const std::string& field, int64_t expected) {
    const uint32_t n = Get<uint32_t>(field + ".size");
    if (n != expected) Fail(field, "has " + std::to_string(n) + " values, the shapes say " + std::to_string(expected));
    if (pos_ + int64_t{n} * sizeof(T) > bytes_.size()) Fail(field, "file is truncated");
    std::vector<T> v(n);
    std::memcpy(v.data(), bytes_.data() + pos_, n * sizeof(T));
    pos_ += n * sizeof(T);
    return v;
  }
  size_t pos() const { return pos_; }

 private:
  const std::string& bytes_;
  const std::string& path_;
  size_t pos_ = 0;
};

// The int32 fields of a stage, in file order.
#define NANOTUNE_STAGE_FIELDS(X)                                                                        \
  X(in_c) X(in_h) X(in_w) X(out_c) X(out_h) X(out_w) X(kernel) X(stride) X(padding) X(in_exp) X(out_exp) \
      X(scale_shift) X(offset_exp) X(weight_scale_shift) X(spec_layer) X(bn_layer) X(relu_layer)

}  // namespace

std::string SerializeIntModel(const IntModel& model) {
  CheckIntModel(model);
  Writer w;
  w.bytes().append(kIntModelMagic, 4);
  w.Put<uint32_t>(kIntModelFileVersion);
  w.Put<uint32_t>(static_cast<uint32_t>(model.name.size()));
  w.bytes().append(model.name);
  w.Put<int32_t>(model.in_c);
  w.Put<int32_t>(model.in_h);
  w.Put<int32_t>(model.in_w);
  w.Put<uint32_t>(static_cast<uint32_t>(model.stages.size()));
  for (const Stage& s : model.stages) {
    w.Put<int32_t>(static_cast<int32_t>(s.kind));
#define NANOTUNE_PUT(field) w.Put<int32_t>(s.field);
    NANOTUNE_STAGE_FIELDS(NANOTUNE_PUT)
#undef NANOTUNE_PUT
    if (s.kind == StageKind::kDropout) w.Put<int32_t>(s.dropout_drop_q31);  // version 2
    if (!s.has_parameters()) continue;
    w.PutArray(s.weight);
    w.PutArray(s.weight_master);
    w.PutArray(s.multiplier);
    w.PutArray(s.offset);
    w.PutArray(s.weight_scale);
  }
  w.Put<uint32_t>(Crc32(w.bytes()));
  return std::move(w.bytes());
}

void SaveIntModel(const IntModel& model, const std::string& path, bool overwrite) {
  WriteFileAtomically(path, SerializeIntModel(model), overwrite ? Overwrite::kYes : Overwrite::kNo);
}

IntModel ParseIntModel(const std::string& bytes, const std::string& path) {
  Reader r(bytes, path);
  if (bytes.size() < 4 || std::memcmp(bytes.data(), kIntModelMagic, 4) != 0) {
    r.Fail("magic", "not a nanotune integer model (expected 'NTQM')");
  }
  r.Get<uint32_t>("magic");
  const uint32_t version = r.Get<uint32_t>("version");
  if (version != kIntModelFileVersion && version != 1) {
    r.Fail("version", std::to_string(version) + " is not supported (this build reads versions 1 to " +
                          std::to_string(kIntModelFileVersion) + ")");
  }
  IntModel model;
  const uint32_t name_size = r.Get<uint32_t>("name.size");
  if (name_size > 4096 || r.pos() + name_size > bytes.size()) r.Fail("name", "impossible length " + std::to_string(name_size));
  model.name = bytes.substr(r.pos(), name_size);
  for (uint32_t k = 0; k < name_size; ++k) r.Get<char>("name");
  model.in_c = r.Get<int32_t>("in_c");
  model.in_h = r.Get<int32_t>("in_h");
  model.in_w = r.Get<int32_t>("in_w");
  const uint32_t stages = r.Get<uint32_t>("stages");
  if (stages > 1024) r.Fail("stages", "impossible count " + std::to_string(stages));
  for (uint32_t i = 0; i < stages; ++i) {
    const std::string prefix = "stages[" + std::to_string(i) + "].";
    Stage s;
    const int32_t kind = r.Get<int32_t>(prefix + "kind");
    if (kind < 0 || kind > 3) r.Fail(prefix + "kind", "unknown stage kind " + std::to_string(kind));
    s.kind = static_cast<StageKind>(kind);
#define NANOTUNE_GET(field) s.field = r.Get<int32_t>(prefix + #field);
    NANOTUNE_STAGE_FIELDS(NANOTUNE_GET)
#undef NANOTUNE_GET
    if (s.kind == StageKind::kDropout) {
      // Version 1 had no ratio: its integer path always dropped half.
      s.dropout_drop_q31 = version >= 2 ? r.Get<int32_t>(prefix + "dropout_drop_q31") : int32_t{1} << 30;
      if (s.dropout_drop_q31 < 0) r.Fail(prefix + "dropout_drop_q31", "negative ratio");
    }
    for (int v : {s.in_c, s.in_h, s.in_w, s.out_c, s.out_h, s.out_w, s.kernel}) {
      if (v < 1 || v > (1 << 20)) r.Fail(prefix + "shape", "impossible dimension " + std::to_string(v));
    }
    // In 64 bits before any int product of the Stage (taps(), out_pixels()) is formed:
    // hostile dimensions would overflow them.
    if (s.in_count() > kMaxElements || s.out_count() > kMaxElements) {
      r.Fail(prefix + "shape", "impossible size " + std::to_string(s.in_count()) + " -> " +
                                   std::to_string(s.out_count()) + " elements");
    }
    if (s.has_parameters()) {
      const int64_t taps = int64_t{s.in_c} * s.kernel * s.kernel;  // <= 2^60
      if (taps > kMaxElements) r.Fail(prefix + "weight", "impossible size");
      const int64_t weights = int64_t{s.out_c} * taps;                 // <= 2^48 now
      if (weights > kMaxElements) r.Fail(prefix + "weight", "impossible size");
      s.weight = r.GetArray<int8_t>(prefix + "weight", weights);
      s.weight_master = r.GetArray<int32_t>(prefix + "weight_master", weights);
      s.multiplier = r.GetArray<int32_t>(prefix + "multiplier", s.out_c);
      s.offset = r.GetArray<int32_t>(prefix + "offset", s.out_c);
      s.weight_scale = r.GetArray<int32_t>(prefix + "weight_scale", s.out_c);
      const std::vector<int8_t> stored = s.weight;
      RefreshWeights(s);
      if (stored != s.weight) r.Fail(prefix + "weight", "int8 weights do not match their master copy");
    }
    model.stages.push_back(std::move(s));
  }
  const size_t payload = r.pos();
  const uint32_t checksum = r.Get<uint32_t>("checksum");
  if (checksum != Crc32(std::string_view(bytes).substr(0, payload))) {
    r.Fail("checksum", "CRC-32 mismatch: the file is corrupt");
  }
  if (r.pos() != bytes.size()) r.Fail("end", std::to_string(bytes.size() - r.pos()) + " unexpected trailing bytes");
  try {
    CheckIntModel(model);
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  return model;
}

IntModel LoadIntModel(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open the integer model file");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return ParseIntModel(buffer.str(), path);
}

}  // namespace nanotune::quant
