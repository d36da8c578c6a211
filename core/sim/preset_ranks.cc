#include "core/sim/preset_ranks.h"

#include <cmath>
#include <cstring>
#include <stdexcept>

#include "core/data/flight_log.h"

namespace nanotune::sim {
namespace {

constexpr int kSegmentTag = 29;

template <typename T>
void Put(std::string& out, const T& value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof value);
}

void PutPose(std::string& out, const geometry::Pose4d& p) {
  for (double v : {p.x, p.y, p.z, p.phi}) Put(out, v);
}

void PutOptionalPose(std::string& out, const std::optional<geometry::Pose4d>& p) {
  Put(out, static_cast<uint8_t>(p.has_value()));
  if (p) PutPose(out, *p);
}

class Reader {
 public:
  explicit Reader(const std::string& bytes) : bytes_(bytes) {}
  template <typename T>
  T Get() {
    T value;
    Take(&value, sizeof value);
    return value;
  }
  void Take(void* out, size_t size) {
    if (bytes_.size() - at_ < size) throw std::runtime_error("MPI: a segment message is truncated");
    std::memcpy(out, bytes_.data() + at_, size);
    at_ += size;
  }
  geometry::Pose4d Pose() {
    geometry::Pose4d p;
    p.x = Get<double>();
    p.y = Get<double>();
    p.z = Get<double>();
    p.phi = Get<double>();
    return p;
  }
  std::optional<geometry::Pose4d> OptionalPose() {
    if (Get<uint8_t>() == 0) return std::nullopt;
    return Pose();
  }
  bool done() const { return at_ == bytes_.size(); }

 private:
  const std::string& bytes_;
  size_t at_ = 0;
};

}  // namespace

std::string EncodeSamples(const data::Flight& flight) {
  std::string out;
  Put(out, static_cast<uint64_t>(flight.samples.size()));
  for (const data::Sample& s : flight.samples) {
    Put(out, s.utime);
    Put(out, static_cast<int32_t>(s.image.rows));
    Put(out, static_cast<int32_t>(s.image.cols));
    for (int r = 0; r < s.image.rows; ++r) out.append(s.image.ptr<char>(r), static_cast<size_t>(s.image.cols));
    PutPose(out, s.odometry);
    PutOptionalPose(out, s.drone_truth);
    PutOptionalPose(out, s.subject_truth);
    PutOptionalPose(out, s.label);
  }
  return out;
}

data::Flight DecodeSamples(const std::string& bytes, const std::string& name) {
  Reader in(bytes);
  data::Flight flight;
  flight.name = name;
  flight.samples.resize(in.Get<uint64_t>());
  for (data::Sample& s : flight.samples) {
    s.utime = in.Get<int64_t>();
    const int rows = in.Get<int32_t>(), cols = in.Get<int32_t>();
    if (rows < 0 || cols < 0 || rows > 4096 || cols > 4096) throw std::runtime_error("MPI: a segment's frame size is corrupt");
    s.image.create(rows, cols, CV_8UC1);
    for (int r = 0; r < rows; ++r) in.Take(s.image.ptr<char>(r), static_cast<size_t>(cols));
    s.odometry = in.Pose();
    s.drone_truth = in.OptionalPose();
    s.subject_truth = in.OptionalPose();
    s.label = in.OptionalPose();
  }
  if (!in.done()) throw std::runtime_error("MPI: a segment message has bytes after its samples");
  return flight;
}

data::Flight WritePresetFileOverRanks(const PresetFile& file, const std::string& path, const MpiWorld* world,
                                      const std::function<void(FlightSpec&)>& adjust,
                                      const ProgressCallback& progress) {
  if (world == nullptr || world->size() == 1) return WritePresetFile(file, path, adjust, progress);
  const int ranks = world->size();
  auto render = [&](size_t i) {
    FlightSpec spec = file.segments[i];
    if (adjust) adjust(spec);
    return SimulateFlight(spec);
  };
  if (world->rank() != 0) {
    for (size_t i = static_cast<size_t>(world->rank()); i < file.segments.size(); i += static_cast<size_t>(ranks)) {
      world->Send(0, kSegmentTag, EncodeSamples(render(i)));
    }
    return {};
  }
  // Rank 0: the writer of WritePresetFile, fed segment by segment from their ranks.
  size_t total = 0;
  for (const FlightSpec& spec : file.segments) total += static_cast<size_t>(std::lround(spec.duration_s * spec.rate_hz));
  data::FlightLogWriter writer(path);
  data::Flight all;
  all.name = file.file_name;
  for (size_t i = 0; i < file.segments.size(); ++i) {
    const int owner = static_cast<int>(i % static_cast<size_t>(ranks));
    data::Flight flight = owner == 0 ? render(i) : DecodeSamples(world->Receive(owner, kSegmentTag), file.file_name);
    // The holds are the spec's, not sent: every rank knows the specs.
    FlightSpec spec = file.segments[i];
    if (adjust) adjust(spec);
    flight.holds = StatedHolds(spec);
    for (const data::SubjectHold& hold : flight.holds) writer.AppendHold(hold);
    all.holds.insert(all.holds.end(), flight.holds.begin(), flight.holds.end());
    for (data::Sample& sample : flight.samples) {
      writer.Append(sample);
      sample.image.release();
      all.samples.push_back(std::move(sample));
    }
    if (progress) progress(all.samples.size(), total);
  }
  writer.Close();
  return all;
}

}  // namespace nanotune::sim
