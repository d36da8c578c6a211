#pragma once
// The daemon's state directory: model files, collected flight logs and a journal of
// what was done, surviving crashes and restarts.
//
//   DIR/models/<id>.onnx     every model the daemon has used or produced
//   DIR/collections/*.lcmlog collected flights (core/data/flight_log.h format)
//   DIR/journal.json         {"models": [{id, file, sha256, parent}], "live": [ids],
//                            "events": [...]}; rewritten whole, atomically
//
// Every file goes through core/util/atomic_file.h (temporary file, fsync, rename,
// fsync of the folder), and a model's SHA-256 is in the journal: on start the newest
// live model whose file still has its checksum and imports is loaded; a missing,
// corrupt or unreadable file is reported (Problems()) and skipped, never loaded.

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/nn/model.h"

namespace nanotune::services {

struct StoredModel {
  std::string id;
  std::shared_ptr<const nn::Model> model;
};

class ModelStore {
 public:
  // Creates DIR, DIR/models and DIR/collections when missing and reads the journal
  // (a journal that is not valid JSON is an error naming it: it is never guessed at).
  // Holds DIR for as long as it lives (an flock on DIR/lock, released by the kernel
  // when the process dies): a second store on DIR, in this process or another, throws
  // std::runtime_error, so two daemons never write one journal.
  explicit ModelStore(std::string dir);

  // Adds a model (written atomically, checksummed, journaled) and returns its id:
  // `prefix` + a counter + the first 12 hex digits of its SHA-256. A model already
  // stored under the same bytes gets its existing id.
  std::string Add(const nn::Model& model, const std::string& prefix, const std::string& parent);
  // Makes a stored model the live one (journaled).
  void MakeLive(const std::string& id);
  // The live model before the current one, made live again; nullopt when there is none
  // (or none that still verifies).
  std::optional<StoredModel> Rollback();
  // The newest live model that verifies, or nullopt (each failure is in Problems()).
  std::optional<StoredModel> LoadLastGood();
  // Reads, checks and imports one stored model; nullopt (and a problem) when it fails.
  std::optional<StoredModel> Load(const std::string& id);

  // Appends an event to the journal ({"event": ..., "utime": ...} plus `fields`).
  void Record(const std::string& event, nlohmann::json fields = nlohmann::json::object());

  std::vector<std::string> Problems() const;
  std::string live_id() const;
  const std::string& dir() const { return dir_; }
  std::string collections_dir() const { return dir_ + "/collections"; }
  std::string ModelPath(const std::string& id) const { return dir_ + "/models/" + id + ".onnx"; }
  // Collection logs recorded as complete in the journal, oldest first.
  std::vector<std::string> Collections() const;

 private:
  void SaveJournalLocked();
  std::optional<StoredModel> LoadLocked(const std::string& id);
  const nlohmann::json* FindModelLocked(const std::string& id) const;

  // An open descriptor closed on destruction (which releases the flock), also when the
  // constructor throws after taking it.
  struct Descriptor {
    int fd = -1;
    Descriptor() = default;
    Descriptor(const Descriptor&) = delete;
    Descriptor& operator=(const Descriptor&) = delete;
    ~Descriptor();
  };

  std::string dir_;
  Descriptor lock_;
  mutable std::mutex mutex_;
  nlohmann::json journal_;
  std::vector<std::string> problems_;
};

// The ONNX bytes of a model (ExportOnnx through a scratch file in `scratch_dir`).
std::string OnnxBytes(const nn::Model& model, const std::string& scratch_dir);

}  // namespace nanotune::services
