#include "core/train/checkpoint.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/util/atomic_file.h"

namespace nanotune::train {
namespace {

constexpr std::string_view kMagic = "nanotune-checkpoint 1\n";

// The tensors of a checkpoint in file order, by name: the model's layers, then Adam's.
template <typename Model, typename Moments, typename Visit>
void ForEachTensor(Model& model, Moments& adam, Visit&& visit) {
  for (size_t l = 0; l < model.layers.size(); ++l) {
    const std::string layer = "layer" + std::to_string(l) + ".";
    visit(layer + "weight", model.layers[l].weight);
    visit(layer + "bias", model.layers[l].bias);
    visit(layer + "running_mean", model.layers[l].running_mean);
    visit(layer + "running_var", model.layers[l].running_var);
  }
  for (auto& [name, moments] : adam) {
    visit("adam." + name + ".m", moments.m);
    visit("adam." + name + ".v", moments.v);
  }
}

nlohmann::json ShapeJson(const nn::Shape& s) { return {s.n, s.c, s.h, s.w}; }

[[noreturn]] void Corrupt(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + " is not a usable checkpoint: " + what);
}

}  // namespace

std::string EncodeCheckpoint(const TrainingCheckpoint& checkpoint) {
  nlohmann::json manifest = nlohmann::json::array();
  ForEachTensor(checkpoint.model, checkpoint.adam, [&](const std::string& name, const nn::Tensor& t) {
    manifest.push_back({{"name", name}, {"shape", ShapeJson(t.shape())}});
  });
  nlohmann::json adam_steps = nlohmann::json::object();
  for (const auto& [name, moments] : checkpoint.adam) adam_steps[name] = moments.step;
  const nlohmann::json header = {{"run", checkpoint.run},
                                 {"epochs_done", checkpoint.epochs_done},
                                 {"steps_done", checkpoint.steps_done},
                                 {"next_order_size", checkpoint.next_order.size()},
                                 {"bookkeeping", checkpoint.bookkeeping},
                                 {"adam_steps", adam_steps},
                                 {"tensors", manifest}};
  const std::string text = header.dump();
  std::string bytes(kMagic);
  const uint64_t length = text.size();
  bytes.append(reinterpret_cast<const char*>(&length), sizeof length);  // x86-64: little-endian
  bytes += text;
  ForEachTensor(checkpoint.model, checkpoint.adam, [&](const std::string&, const nn::Tensor& t) {
    bytes.append(reinterpret_cast<const char*>(t.data()), static_cast<size_t>(t.size()) * sizeof(float));
  });
  bytes.append(reinterpret_cast<const char*>(checkpoint.next_order.data()),
               checkpoint.next_order.size() * sizeof(int64_t));
  return bytes;
}

TrainingCheckpoint DecodeCheckpoint(std::string_view bytes, const nn::Model& like, const std::string& path) {
  if (bytes.substr(0, kMagic.size()) != kMagic) Corrupt(path, "it does not start with '" + std::string(kMagic.substr(0, 19)) + "'");
  size_t at = kMagic.size();
  uint64_t length = 0;
  if (bytes.size() < at + sizeof length) Corrupt(path, "truncated header");
  std::memcpy(&length, bytes.data() + at, sizeof length);
  at += sizeof length;
  if (length > bytes.size() - at) Corrupt(path, "truncated header");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(bytes.substr(at, length));
  } catch (const nlohmann::json::exception& error) {
    Corrupt(path, std::string("bad header: ") + error.what());
  }
  at += length;
  TrainingCheckpoint checkpoint;
  try {
    checkpoint.run = header.at("run");
    checkpoint.epochs_done = header.at("epochs_done").get<int>();
    checkpoint.steps_done = header.at("steps_done").get<uint64_t>();
    checkpoint.bookkeeping = header.at("bookkeeping");
    checkpoint.model = like;
    for (const auto& [name, step] : header.at("adam_steps").items()) checkpoint.adam[name].step = step.get<int64_t>();
    checkpoint.next_order.resize(header.at("next_order_size").get<size_t>());
  } catch (const nlohmann::json::exception& error) {
    Corrupt(path, std::string("bad header: ") + error.what());
  }
  const nlohmann::json& manifest = header.at("tensors");
  size_t index = 0;
  ForEachTensor(checkpoint.model, checkpoint.adam, [&](const std::string& name, nn::Tensor& t) {
    if (index >= manifest.size() || manifest[index].value("name", "") != name) {
      Corrupt(path, "tensor " + std::to_string(index) + " should be '" + name + "' (a checkpoint of another model?)");
    }
    const std::vector<int> shape = manifest[index++].at("shape").get<std::vector<int>>();
    if (shape.size() != 4) Corrupt(path, "'" + name + "' has no 4-d shape");
    const nn::Shape s{shape[0], shape[1], shape[2], shape[3]};
    const bool moment = name.rfind("adam.", 0) == 0;
    if (!moment && !(s == t.shape())) {
      Corrupt(path, "'" + name + "' is " + s.ToString() + ", the model has " + t.shape().ToString());
    }
    if (moment) t = nn::Tensor(s);
    const size_t size = static_cast<size_t>(s.count()) * sizeof(float);
    if (bytes.size() - at < size) Corrupt(path, "truncated at '" + name + "'");
    if (size > 0) std::memcpy(t.data(), bytes.data() + at, size);  // an empty tensor has no data pointer
    at += size;
  });
  if (index != manifest.size()) Corrupt(path, "the tensors do not match the model's");
  const size_t order_bytes = checkpoint.next_order.size() * sizeof(int64_t);
  if (bytes.size() - at != order_bytes) Corrupt(path, "the data order is truncated or followed by other bytes");
  if (order_bytes > 0) std::memcpy(checkpoint.next_order.data(), bytes.data() + at, order_bytes);
  return checkpoint;
}

void WriteCheckpoint(const std::string& path, const TrainingCheckpoint& checkpoint) {
  WriteFileAtomically(path, EncodeCheckpoint(checkpoint), Overwrite::kYes);
}

std::string ReadCheckpointBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read the checkpoint " + path + " (nothing to resume)");
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

void CheckSameRun(const nlohmann::json& checkpoint_run, const nlohmann::json& run, const std::string& path) {
  for (const auto& [key, value] : run.items()) {
    if (!checkpoint_run.contains(key) || checkpoint_run[key] != value) {
      throw std::invalid_argument("cannot resume from " + path + ": " + key + " is " + value.dump() +
                                  " but the checkpoint's run had " +
                                  (checkpoint_run.contains(key) ? checkpoint_run[key].dump() : "none") +
                                  " (give the same settings, or start afresh without --resume)");
    }
  }
}

}  // namespace nanotune::train
