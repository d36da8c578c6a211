#include "services/model_store.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "core/nn/onnx_io.h"
#include "core/util/atomic_file.h"
#include "services/command_auth.h"

namespace nanotune::services {
namespace {

namespace fs = std::filesystem;

int64_t NowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::optional<std::string> ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::stringstream buffer;
  buffer << in.rdbuf();
  return buffer.str();
}

}  // namespace

std::string OnnxBytes(const nn::Model& model, const std::string& scratch_dir) {
  static std::atomic<int> counter{0};
  const std::string scratch =
      scratch_dir + "/.export-" + std::to_string(getpid()) + "-" + std::to_string(counter++) + ".onnx";
  nn::ExportOnnx(model, scratch);
  std::optional<std::string> bytes = ReadBytes(scratch);
  std::error_code ignored;
  fs::remove(scratch, ignored);
  if (!bytes) throw std::runtime_error("cannot read back the exported model " + scratch);
  return *bytes;
}

ModelStore::ModelStore(std::string dir) : dir_(std::move(dir)) {
  fs::create_directories(dir_);
  const std::string lock_path = dir_ + "/lock";
  lock_.fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (lock_.fd < 0) throw std::runtime_error("cannot open " + lock_path + ": " + std::strerror(errno));
  if (::flock(lock_.fd, LOCK_EX | LOCK_NB) != 0) {
    const std::string why = errno == EWOULDBLOCK ? "another daemon is using it" : std::strerror(errno);
    throw std::runtime_error("state directory " + dir_ + " is locked: " + why);
  }
  fs::create_directories(dir_ + "/models");
  fs::create_directories(dir_ + "/collections");
  const std::string path = dir_ + "/journal.json";
  if (fs::exists(path)) {
    std::optional<std::string> text = ReadBytes(path);
    if (!text) throw std::runtime_error("cannot read the journal " + path);
    try {
      journal_ = nlohmann::json::parse(*text);
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error("the journal " + path + " is not valid JSON (" + e.what() +
                               "); move it away to start the state directory afresh");
    }
  }
  if (!journal_.is_object()) journal_ = nlohmann::json::object();
  for (const char* key : {"models", "live", "events"}) {
    if (!journal_.contains(key) || !journal_[key].is_array()) journal_[key] = nlohmann::json::array();
  }
}

ModelStore::Descriptor::~Descriptor() {
  if (fd >= 0) ::close(fd);
}

void ModelStore::SaveJournalLocked() {
  WriteFileAtomically(dir_ + "/journal.json", journal_.dump(1), Overwrite::kYes);
}

const nlohmann::json* ModelStore::FindModelLocked(const std::string& id) const {
  for (const auto& entry : journal_["models"]) {
    if (entry.value("id", "") == id) return &entry;
  }
  return nullptr;
}

std::string ModelStore::Add(const nn::Model& model, const std::string& prefix, const std::string& parent) {
  const std::string bytes = OnnxBytes(model, dir_ + "/models");
  const std::string sha = Sha256Hex(bytes.data(), bytes.size());
  std::lock_guard lock(mutex_);
  for (const auto& entry : journal_["models"]) {
    if (entry.value("sha256", "") == sha && fs::exists(ModelPath(entry.value("id", "")))) {
      return entry.value("id", "");
    }
  }
  const std::string id = prefix + std::to_string(journal_["models"].size()) + "-" + sha.substr(0, 12);
  WriteFileAtomically(ModelPath(id), bytes, Overwrite::kYes);
  journal_["models"].push_back({{"id", id}, {"file", "models/" + id + ".onnx"}, {"sha256", sha},
                                {"parent", parent}, {"utime", NowUs()}});
  SaveJournalLocked();
  return id;
}

void ModelStore::MakeLive(const std::string& id) {
  std::lock_guard lock(mutex_);
  if (FindModelLocked(id) == nullptr) throw std::invalid_argument("no stored model " + id);
  journal_["live"].push_back(id);
  journal_["events"].push_back({{"event", "live"}, {"model_id", id}, {"utime", NowUs()}});
  SaveJournalLocked();
}

std::optional<StoredModel> ModelStore::LoadLocked(const std::string& id) {
  const nlohmann::json* entry = FindModelLocked(id);
  if (entry == nullptr) {
    problems_.push_back("model " + id + " is not in the journal");
    return std::nullopt;
  }
  const std::string path = ModelPath(id);
  std::optional<std::string> bytes = ReadBytes(path);
  if (!bytes) {
    problems_.push_back(path + " is missing");
    return std::nullopt;
  }
  const std::string sha = Sha256Hex(bytes->data(), bytes->size());
  if (sha != entry->value("sha256", "")) {
    problems_.push_back(path + " is corrupt (SHA-256 " + sha.substr(0, 12) + ", journal says " +
                        entry->value("sha256", "").substr(0, 12) + "); skipped");
    return std::nullopt;
  }
  try {
    auto model = std::make_shared<nn::Model>(nn::ImportOnnx(path));
    if (!AllParametersFinite(*model)) {
      problems_.push_back(path + " has non-finite parameters; skipped");
      return std::nullopt;
    }
    return StoredModel{id, std::move(model)};
  } catch (const std::exception& e) {
    problems_.push_back(path + " cannot be imported (" + e.what() + "); skipped");
    return std::nullopt;
  }
}

std::optional<StoredModel> ModelStore::Load(const std::string& id) {
  std::lock_guard lock(mutex_);
  return LoadLocked(id);
}

std::optional<StoredModel> ModelStore::LoadLastGood() {
  std::lock_guard lock(mutex_);
  const auto& live = journal_["live"];
  for (size_t k = live.size(); k-- > 0;) {
    if (auto stored = LoadLocked(live[k].get<std::string>())) return stored;
  }
  return std::nullopt;
}

std::optional<StoredModel> ModelStore::Rollback() {
  std::lock_guard lock(mutex_);
  auto& live = journal_["live"];
  if (live.size() < 2) return std::nullopt;
  const std::string current = live.back().get<std::string>();
  for (size_t k = live.size() - 1; k-- > 0;) {
    const std::string id = live[k].get<std::string>();
    if (id == current) continue;
    if (auto stored = LoadLocked(id)) {
      live.push_back(id);
      journal_["events"].push_back({{"event", "rollback"}, {"from", current}, {"to", id}, {"utime", NowUs()}});
      SaveJournalLocked();
      return stored;
    }
  }
  return std::nullopt;
}

void ModelStore::Record(const std::string& event, nlohmann::json fields) {
  std::lock_guard lock(mutex_);
  fields["event"] = event;
  fields["utime"] = NowUs();
  journal_["events"].push_back(std::move(fields));
  SaveJournalLocked();
}

std::vector<std::string> ModelStore::Problems() const {
  std::lock_guard lock(mutex_);
  return problems_;
}

std::string ModelStore::live_id() const {
  std::lock_guard lock(mutex_);
  return journal_["live"].empty() ? "" : journal_["live"].back().get<std::string>();
}

std::vector<std::string> ModelStore::Collections() const {
  std::lock_guard lock(mutex_);
  std::vector<std::string> out;
  for (const auto& event : journal_["events"]) {
    if (event.value("event", "") == "collection_done") out.push_back(dir_ + "/" + event.value("file", ""));
  }
  return out;
}

}  // namespace nanotune::services
