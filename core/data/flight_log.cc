#include "core/data/flight_log.h"

#include <fcntl.h>
#include <stdio.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <utility>

#include <lcm/lcm-cpp.hpp>
#include <nanotune_msgs/image_t.hpp>
#include <nanotune_msgs/mocap_pose_t.hpp>
#include <nanotune_msgs/odometry_t.hpp>
#include <nanotune_msgs/subject_hold_t.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/data/lcm_messages.h"
#include "core/util/atomic_file.h"

namespace nanotune::data {
namespace {

namespace fs = std::filesystem;
using geometry::Pose4d;

// An LCM log event on disk: magic, eventnum (8), timestamp (8), channel length (4),
// data length (4), channel, data; integers big-endian.
constexpr std::array<uint8_t, 4> kEventMagic = {0xED, 0xA1, 0xDA, 0x01};
constexpr int kEventHeaderBytes = 4 + 8 + 8 + 4 + 4;
// lcm-logger's own limit on channel names.
constexpr int32_t kMaxChannelBytes = 1000;
// Odometry and motion capture older than this are not matched to a frame.
constexpr int64_t kMatchWindowUs = 50'000;

constexpr const char* kDroneBody = "drone";
constexpr const char* kSubjectBody = "subject";

std::string Quoted(const std::string& path) { return "'" + path + "'"; }

std::string Describe(const std::string& channel, int64_t utime) {
  return channel + " at utime " + std::to_string(utime);
}

int64_t BigEndian(const uint8_t* bytes, int count) {
  uint64_t value = 0;
  for (int i = 0; i < count; ++i) value = (value << 8) | bytes[i];
  return static_cast<int64_t>(value);
}

// ---------------------------------------------------------------------------
// Reading events robustly.

// lcm::LogFile trusts the length fields of an event header (a corrupt data length
// makes LCM 1.3.1 allocate up to 2 GB, or dereference a failed allocation), so each
// header is checked here before LCM reads the event.
bool HeaderLooksIntact(FILE* file, int64_t offset, int64_t file_size) {
  if (file_size - offset < kEventHeaderBytes) return false;
  std::array<uint8_t, kEventHeaderBytes> header{};
  if (fseeko(file, offset, SEEK_SET) != 0) return false;
  const bool read = fread(header.data(), 1, header.size(), file) == header.size();
  fseeko(file, offset, SEEK_SET);
  if (!read || !std::equal(kEventMagic.begin(), kEventMagic.end(), header.begin())) return false;
  const int64_t channel_bytes = static_cast<int32_t>(BigEndian(&header[20], 4));
  const int64_t data_bytes = static_cast<int32_t>(BigEndian(&header[24], 4));
  return channel_bytes > 0 && channel_bytes < kMaxChannelBytes && data_bytes >= 0 &&
         kEventHeaderBytes + channel_bytes + data_bytes <= file_size - offset;
}

// The offset of the next event magic at or after `from`, if any.
std::optional<int64_t> FindNextMagic(FILE* file, int64_t from, int64_t file_size) {
  constexpr size_t kChunk = 1 << 16;
  std::vector<uint8_t> buffer(kChunk + kEventMagic.size() - 1);
  for (int64_t start = from; start < file_size; start += kChunk) {
    if (fseeko(file, start, SEEK_SET) != 0) return std::nullopt;
    const size_t got = fread(buffer.data(), 1, buffer.size(), file);
    if (got < kEventMagic.size()) return std::nullopt;
    const auto end = buffer.begin() + static_cast<std::ptrdiff_t>(got);
    const auto hit = std::search(buffer.begin(), end, kEventMagic.begin(), kEventMagic.end());
    if (hit != end) return start + (hit - buffer.begin());
  }
  return std::nullopt;
}

// Reports one damaged stretch of a log.
class DamageTracker {
 public:
  explicit DamageTracker(std::vector<LogIssue>& issues) : issues_(issues) {}

  void GoodEvent(const LogEventView& event) {
    if (damage_start_) {
      Report("bytes " + std::to_string(*damage_start_) + " to " + std::to_string(event.file_offset) +
             " are damaged and were skipped; reading resumed at " +
             Describe(std::string(event.channel), event.timestamp));
      damage_start_.reset();
    }
    last_channel_ = std::string(event.channel);
    last_timestamp_ = event.timestamp;
    have_last_ = true;
  }

  void Damage(int64_t offset) {
    if (!damage_start_) damage_start_ = offset;
  }

  void EndOfFile(int64_t file_size) {
    if (!damage_start_) return;
    Report("the log is truncated or damaged from byte " + std::to_string(*damage_start_) + " of " +
           std::to_string(file_size) + " to its end; reading stopped there");
    damage_start_.reset();
  }

 private:
  void Report(const std::string& what) {
    issues_.push_back({have_last_ ? last_channel_ : std::string("(start of log)"),
                       have_last_ ? last_timestamp_ : 0,
                       (have_last_ ? "after this event, " : "before the first event, ") + what});
  }

  std::vector<LogIssue>& issues_;
  std::optional<int64_t> damage_start_;
  std::string last_channel_;
  int64_t last_timestamp_ = 0;
  bool have_last_ = false;
};

// ---------------------------------------------------------------------------
// Messages <-> samples.

// A value of a stream at a time (a channel's poses, the previous odometry).
template <typename T>
struct Timed {
  int64_t utime;
  T value;
};


bool IsFinite(const Pose4d& pose) {
  return std::isfinite(pose.x) && std::isfinite(pose.y) && std::isfinite(pose.z) &&
         std::isfinite(pose.phi);
}

// Angles already in (-pi, pi] are kept bit for bit; WrapAngle could move them by an ulp.
double CanonicalAngle(double angle) {
  return (angle > -std::numbers::pi && angle <= std::numbers::pi) ? angle
                                                                   : geometry::WrapAngle(angle);
}



// The odometry's rate of change since the previous sample (zero for the first).
Pose4d OdometryRate(const Sample& sample, const std::optional<Timed<Pose4d>>& previous) {
  if (!previous) return {};
  const double dt = (sample.utime - previous->utime) * 1e-6;
  return {(sample.odometry.x - previous->value.x) / dt, (sample.odometry.y - previous->value.y) / dt,
          (sample.odometry.z - previous->value.z) / dt,
          geometry::WrapAngle(sample.odometry.phi - previous->value.phi) / dt};
}

// Throws std::invalid_argument when `sample` (number `index`, following one at
// `previous_utime`) could not be read back as it is.
void CheckSample(const Sample& sample, int64_t index, std::optional<int64_t> previous_utime) {
  const std::string where =
      "sample " + std::to_string(index) + " (utime " + std::to_string(sample.utime) + ")";
  if (previous_utime && sample.utime <= *previous_utime) {
    throw std::invalid_argument(where + ": utimes must strictly increase");
  }
  if (sample.image.type() != CV_8UC1 || sample.image.rows != kFrameHeight ||
      sample.image.cols != kFrameWidth) {
    throw std::invalid_argument(where + ": the frame is " + std::to_string(sample.image.cols) +
                                "x" + std::to_string(sample.image.rows) + " of OpenCV type " +
                                std::to_string(sample.image.type()) + ", not " +
                                std::to_string(kFrameWidth) + "x" + std::to_string(kFrameHeight) +
                                " CV_8UC1");
  }
  if (!IsFinite(sample.odometry)) throw std::invalid_argument(where + ": non-finite odometry");
  if (sample.drone_truth && !IsFinite(*sample.drone_truth)) {
    throw std::invalid_argument(where + ": non-finite drone pose");
  }
  if (sample.subject_truth && !IsFinite(*sample.subject_truth)) {
    throw std::invalid_argument(where + ": non-finite subject pose");
  }
}

// Throws std::invalid_argument when the holds could not be read back as they are.
void CheckHolds(const std::vector<SubjectHold>& holds) {
  for (size_t i = 0; i < holds.size(); ++i) {
    if (auto problem = HoldProblem(holds[i])) {
      throw std::invalid_argument("hold " + std::to_string(i) + ": " + *problem);
    }
    if (i > 0 && holds[i].utime_begin <= holds[i - 1].utime_end) {
      throw std::invalid_argument("hold " + std::to_string(i) + " (from utime " + std::to_string(holds[i].utime_begin) +
                                  ") begins before hold " + std::to_string(i - 1) + " ends (utime " +
                                  std::to_string(holds[i - 1].utime_end) + ")");
    }
  }
}

// The reader tells streams apart by channel only, and LCM stores names of 1 to 999 bytes.
void CheckChannels(const FlightChannels& channels) {
  const std::array<const std::string*, 5> names = {&channels.camera, &channels.odometry, &channels.drone_mocap,
                                                   &channels.subject_mocap, &channels.hold};
  for (size_t i = 0; i < names.size(); ++i) {
    if (names[i]->empty() || names[i]->size() >= static_cast<size_t>(kMaxChannelBytes)) {
      throw std::invalid_argument("flight log channel name '" + *names[i] +
                                  "' must have 1 to 999 bytes");
    }
    for (size_t j = 0; j < i; ++j) {
      if (*names[i] == *names[j]) {
        throw std::invalid_argument("flight log channel '" + *names[i] + "' is used twice");
      }
    }
  }
}

// The lookup the reader uses on a channel's values, sorted by utime.
template <typename T>
std::optional<T> LatestWithin(const std::vector<Timed<T>>& series, int64_t utime) {
  auto after = std::upper_bound(series.begin(), series.end(), utime,
                                [](int64_t t, const Timed<T>& item) { return t < item.utime; });
  if (after == series.begin()) return std::nullopt;
  const Timed<T>& latest = *std::prev(after);
  if (utime - latest.utime > kMatchWindowUs) return std::nullopt;
  return latest.value;
}

// LCM's generated decoders trust the one length field of each logged type: a negative
// image `size` makes vector::resize throw "vector::_M_default_append" (and a huge one
// allocates up to 2 GB before the bytes run out); a mocap `body` length of 0 or less makes
// string::assign throw. So that field is checked against the event's bytes first. Where
// it sits: after the 8-byte fingerprint, image_t's utime, seq, width, height,
// pixel_format and stride (8 + 8 + 4 x 4 bytes); mocap_pose_t's utime (8 bytes). The
// daemon walks the whole layout (services/message_intake.cc); a log needs only this.
struct LengthField {
  int offset;      // of the int32 length, from the start of the event's data
  int32_t minimum;  // bytes: image data may be empty, a string holds at least its NUL
};
template <typename Message>
constexpr std::optional<LengthField> kLengthField = std::nullopt;
template <>
constexpr std::optional<LengthField> kLengthField<nanotune_msgs::image_t> = LengthField{8 + 8 + 8 + 4 * 4, 0};
template <>
constexpr std::optional<LengthField> kLengthField<nanotune_msgs::mocap_pose_t> = LengthField{8 + 8, 1};

// What is wrong with the length field of `Message` in `event`, or nullopt.
template <typename Message>
std::optional<std::string> LengthFieldProblem(const LogEventView& event) {
  constexpr std::optional<LengthField> field = kLengthField<Message>;
  if (!field) return std::nullopt;
  if (event.size < field->offset + 4) return std::nullopt;  // the decoder finds it short
  const uint8_t* p = event.data + field->offset;
  const auto length = static_cast<int32_t>((uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) |
                                           (uint32_t{p[2]} << 8) | uint32_t{p[3]});
  const int64_t available = int64_t{event.size} - field->offset - 4;
  if (length < field->minimum || length > available) {
    return "its length field says " + std::to_string(length) + " bytes where " +
           std::to_string(field->minimum) + ".." + std::to_string(available) + " can follow";
  }
  return std::nullopt;
}

template <typename Message>
std::optional<Message> Decode(const LogEventView& event, std::vector<LogIssue>& issues) {
  const std::string undecodable = "the event does not decode as nanotune_msgs." + std::string(Message::getTypeName());
  if (auto problem = LengthFieldProblem<Message>(event)) {
    issues.push_back({std::string(event.channel), event.timestamp, undecodable + " (" + *problem + "); skipped"});
    return std::nullopt;
  }
  Message message{};  // LCM types have no initialisers
  if (message.decode(event.data, 0, event.size) < 0) {
    issues.push_back({std::string(event.channel), event.timestamp, undecodable + "; skipped"});
    return std::nullopt;
  }
  return message;
}

std::optional<cv::Mat> FrameFromMessage(const nanotune_msgs::image_t& message,
                                        const std::string& channel,
                                        std::vector<LogIssue>& issues) {
  if (auto problem = FrameMessageProblem(message)) {
    issues.push_back({channel, message.utime, "frame skipped: " + *problem});
    return std::nullopt;
  }
  return FrameImage(message);
}

// `pose` as sent at `utime`, its yaw wrapped, or nullopt (reported) when it is not physical.
std::optional<Timed<Pose4d>> PoseFromMessage(int64_t utime, const Pose4d& pose, const std::string& channel,
                                             std::vector<LogIssue>& issues) {
  if (auto problem = PoseProblem(pose)) {
    issues.push_back({channel, utime, "pose skipped: " + *problem});
    return std::nullopt;
  }
  return Timed<Pose4d>{utime, {pose.x, pose.y, pose.z, CanonicalAngle(pose.phi)}};
}

}  // namespace

void ForEachLogEvent(const std::string& path, const std::function<void(const LogEventView&)>& visit,
                     std::vector<LogIssue>& issues) {
  std::error_code error;
  if (!fs::is_regular_file(path, error)) {
    throw std::runtime_error("flight log " + Quoted(path) + " does not exist or is not a file");
  }
  // A file we may not read (no permission) is unreadable, not "not an LCM log".
  const int probe = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (probe < 0) {
    throw std::runtime_error("flight log " + Quoted(path) + " cannot be read: " + std::strerror(errno));
  }
  ::close(probe);
  const int64_t file_size = static_cast<int64_t>(fs::file_size(path, error));
  if (error) throw std::runtime_error("cannot read flight log " + Quoted(path));
  if (file_size == 0) return;
  {
    std::array<char, 4> start{};
    std::ifstream in(path, std::ios::binary);
    if (!in.read(start.data(), start.size()) ||
        !std::equal(kEventMagic.begin(), kEventMagic.end(), start.begin(),
                    [](uint8_t a, char b) { return a == static_cast<uint8_t>(b); })) {
      throw std::runtime_error(Quoted(path) +
                               " is not an LCM log: it does not start with an event header");
    }
  }
  lcm::LogFile log(path, "r");
  if (!log.good()) throw std::runtime_error("cannot open flight log " + Quoted(path));
  FILE* file = log.getFilePtr();

  DamageTracker damage(issues);
  int64_t offset = 0;  // where the next event should start
  while (offset < file_size) {
    const lcm::LogEvent* event =
        HeaderLooksIntact(file, offset, file_size) ? log.readNextEvent() : nullptr;
    if (event != nullptr) {
      const LogEventView view{event->channel, event->timestamp,
                              static_cast<const uint8_t*>(event->data), event->datalen, offset};
      damage.GoodEvent(view);
      visit(view);
      // The next event starts right after this one (LCM's own file position may be
      // past a few trailing bytes it could not read as a header).
      offset += kEventHeaderBytes + static_cast<int64_t>(event->channel.size()) + event->datalen;
      fseeko(file, offset, SEEK_SET);
      continue;
    }
    damage.Damage(offset);
    const std::optional<int64_t> next = FindNextMagic(file, offset + 1, file_size);
    if (!next) break;
    offset = *next;
    fseeko(file, offset, SEEK_SET);
  }
  damage.EndOfFile(file_size);
}

struct FlightLogWriter::State {
  std::string path;
  std::unique_ptr<AtomicFile> file;  // LCM writes its temporary file; Commit() publishes it
  FlightChannels channels;
  std::unique_ptr<lcm::LogFile> log;
  int64_t samples = 0;
  std::optional<Timed<Pose4d>> previous_odometry;

  // Hands LCM's stdio buffer to the kernel.
  void Flush() {
    FILE* stream = log->getFilePtr();
    if (fflush(stream) != 0 || ferror(stream) != 0) {
      throw std::runtime_error("writing flight log " + Quoted(path) + " failed: " + std::strerror(errno));
    }
  }

  void Write(const std::string& channel, int64_t utime, std::vector<uint8_t> bytes) {
    lcm::LogEvent event;
    event.eventnum = 0;  // LCM numbers events itself
    event.timestamp = utime;
    event.channel = channel;
    event.datalen = static_cast<int32_t>(bytes.size());
    event.data = bytes.data();
    if (log->writeEvent(&event) != 0) {
      throw std::runtime_error("writing flight log " + Quoted(path) + " failed at " +
                               Describe(channel, utime) + ": " + std::strerror(errno));
    }
  }
};

FlightLogWriter::FlightLogWriter(const std::string& path, const FlightChannels& channels)
    : state_(std::make_unique<State>()) {
  CheckChannels(channels);
  if (fs::exists(path)) throw std::runtime_error("flight log " + Quoted(path) + " already exists");
  state_->path = path;
  state_->file = std::make_unique<AtomicFile>(path, Overwrite::kNo);
  state_->channels = channels;
  state_->log = std::make_unique<lcm::LogFile>(state_->file->temporary_path(), "w");
  if (!state_->log->good()) {
    throw std::runtime_error("cannot create flight log " + Quoted(path) + " (temporary " +
                             Quoted(state_->file->temporary_path()) + "): " + std::strerror(errno));
  }
}

// Not closed: the AtomicFile removes the temporary file, nothing is left behind.
FlightLogWriter::~FlightLogWriter() { state_->log.reset(); }

void FlightLogWriter::Append(const Sample& sample) {
  if (!state_->log) throw std::logic_error("FlightLogWriter::Append after Close");
  CheckSample(sample, state_->samples,
              state_->previous_odometry ? std::optional(state_->previous_odometry->utime)
                                        : std::nullopt);
  const FlightChannels& channels = state_->channels;
  state_->Write(channels.camera, sample.utime,
                EncodeMessage(FrameMessage(sample.image, sample.utime, state_->samples)));
  const Pose4d rate = OdometryRate(sample, state_->previous_odometry);
  state_->Write(channels.odometry, sample.utime, EncodeMessage(OdometryMessage(sample.utime, sample.odometry, rate)));
  if (sample.drone_truth) {
    state_->Write(channels.drone_mocap, sample.utime,
                  EncodeMessage(MocapMessage(sample.utime, kDroneBody, *sample.drone_truth)));
  }
  if (sample.subject_truth) {
    state_->Write(channels.subject_mocap, sample.utime,
                  EncodeMessage(MocapMessage(sample.utime, kSubjectBody, *sample.subject_truth)));
  }
  state_->previous_odometry = Timed<Pose4d>{sample.utime, sample.odometry};
  ++state_->samples;
  state_->Flush();
}

void FlightLogWriter::AppendHold(const SubjectHold& hold) {
  if (!state_->log) throw std::logic_error("FlightLogWriter::AppendHold after Close");
  if (auto problem = HoldProblem(hold)) throw std::invalid_argument("hold not logged: " + *problem);
  state_->Write(state_->channels.hold, hold.utime_begin, EncodeMessage(HoldMessage(hold.utime_begin, hold)));
  state_->Flush();
}

void FlightLogWriter::Sync() {
  if (!state_->log) throw std::logic_error("FlightLogWriter::Sync after Close");
  state_->Flush();
  if (::fdatasync(fileno(state_->log->getFilePtr())) != 0) {
    throw std::runtime_error("writing flight log " + Quoted(state_->path) + " failed: " + std::strerror(errno));
  }
}

void FlightLogWriter::Close() {
  if (!state_->log) throw std::logic_error("FlightLogWriter::Close called twice");
  state_->Flush();
  state_->log.reset();  // closes LCM's handle; Commit() fsyncs the file and renames it
  state_->file->Commit();
}

int64_t FlightLogWriter::samples_written() const { return state_->samples; }

void WriteFlightLog(const Flight& flight, const std::string& path, const FlightChannels& channels) {
  // Check everything first, so a bad sample costs no writing.
  for (size_t i = 0; i < flight.samples.size(); ++i) {
    CheckSample(flight.samples[i], static_cast<int64_t>(i),
                i > 0 ? std::optional(flight.samples[i - 1].utime) : std::nullopt);
  }
  CheckHolds(flight.holds);
  FlightLogWriter writer(path, channels);
  size_t next_hold = 0;
  for (const Sample& sample : flight.samples) {
    for (; next_hold < flight.holds.size() && flight.holds[next_hold].utime_begin <= sample.utime; ++next_hold) {
      writer.AppendHold(flight.holds[next_hold]);
    }
    writer.Append(sample);
  }
  for (; next_hold < flight.holds.size(); ++next_hold) writer.AppendHold(flight.holds[next_hold]);
  writer.Close();
}

FlightLogReadResult ReadFlightLog(const std::string& path, const FlightChannels& channels) {
  FlightLogReadResult result;
  std::vector<LogIssue>& issues = result.issues;
  std::vector<Timed<cv::Mat>> frames;
  std::vector<Timed<Pose4d>> odometry, drone, subject;
  std::vector<SubjectHold> holds;

  ForEachLogEvent(
      path,
      [&](const LogEventView& event) {
        const std::string channel(event.channel);
        if (channel == channels.camera) {
          if (auto message = Decode<nanotune_msgs::image_t>(event, issues)) {
            if (auto image = FrameFromMessage(*message, channel, issues)) {
              frames.push_back({message->utime, std::move(*image)});
            }
          }
        } else if (channel == channels.odometry) {
          if (auto message = Decode<nanotune_msgs::odometry_t>(event, issues)) {
            if (auto pose = PoseFromMessage(message->utime, OdometryPose(*message), channel, issues)) {
              odometry.push_back(*pose);
            }
          }
        } else if (channel == channels.drone_mocap || channel == channels.subject_mocap) {
          if (auto message = Decode<nanotune_msgs::mocap_pose_t>(event, issues)) {
            if (auto pose = PoseFromMessage(message->utime, MocapPose(*message), channel, issues)) {
              (channel == channels.drone_mocap ? drone : subject).push_back(*pose);
            }
          }
        } else if (channel == channels.hold) {
          if (auto message = Decode<nanotune_msgs::subject_hold_t>(event, issues)) {
            const SubjectHold hold = HoldFromMessage(*message);
            if (auto problem = HoldProblem(hold)) {
              issues.push_back({channel, message->utime, "hold skipped: " + *problem});
            } else {
              holds.push_back({hold.utime_begin, hold.utime_end,
                               {hold.pose.x, hold.pose.y, hold.pose.z, CanonicalAngle(hold.pose.phi)}});
            }
          }
        }
      },
      issues);

  auto by_time = [](const auto& a, const auto& b) { return a.utime < b.utime; };
  std::stable_sort(frames.begin(), frames.end(), by_time);
  std::stable_sort(odometry.begin(), odometry.end(), by_time);
  std::stable_sort(drone.begin(), drone.end(), by_time);
  std::stable_sort(subject.begin(), subject.end(), by_time);

  result.flight.name = fs::path(path).stem().string();
  std::stable_sort(holds.begin(), holds.end(),
                   [](const SubjectHold& a, const SubjectHold& b) { return a.utime_begin < b.utime_begin; });
  for (const SubjectHold& hold : holds) {
    if (!result.flight.holds.empty() && hold.utime_begin <= result.flight.holds.back().utime_end) {
      issues.push_back({channels.hold, hold.utime_begin,
                        "hold skipped: it begins before the previous hold ends (utime " +
                            std::to_string(result.flight.holds.back().utime_end) + ")"});
      continue;
    }
    result.flight.holds.push_back(hold);
  }
  for (size_t i = 0; i < frames.size(); ++i) {
    const int64_t utime = frames[i].utime;
    if (i > 0 && utime == frames[i - 1].utime) {
      issues.push_back({channels.camera, utime, "a second frame with the same utime; skipped"});
      continue;
    }
    const std::optional<Pose4d> odometry_pose = LatestWithin(odometry, utime);
    if (!odometry_pose) {
      issues.push_back({channels.camera, utime,
                        "frame skipped: no odometry at its utime or within 50 ms before it"});
      continue;
    }
    Sample sample;
    sample.utime = utime;
    sample.image = std::move(frames[i].value);
    sample.odometry = *odometry_pose;
    sample.drone_truth = LatestWithin(drone, utime);
    sample.subject_truth = LatestWithin(subject, utime);
    if (sample.drone_truth && sample.subject_truth) {
      sample.label = sample.drone_truth->Between(*sample.subject_truth);
    }
    result.flight.samples.push_back(std::move(sample));
  }
  return result;
}

std::string FramePngName(int64_t utime) {
  char name[32];
  std::snprintf(name, sizeof(name), "%012lld.png", static_cast<long long>(utime));
  return name;
}

int WriteFramePngs(const Flight& flight, const std::string& dir, bool overwrite) {
  const fs::path folder(dir);
  std::error_code error;
  if (fs::exists(folder, error) && !fs::is_directory(folder, error)) {
    throw std::runtime_error(Quoted(dir) + " exists and is not a directory");
  }
  std::vector<fs::path> files;
  files.reserve(flight.samples.size());
  for (const Sample& sample : flight.samples) {
    files.push_back(folder / FramePngName(sample.utime));
    if (!overwrite && fs::exists(files.back(), error)) {
      throw std::runtime_error(Quoted(files.back().string()) +
                               " already exists; refusing to overwrite it");
    }
  }
  fs::create_directories(folder);
  // Encoded in memory and written through AtomicFile: on a full disk cv::imwrite left a
  // truncated PNG behind; now a failed frame leaves nothing, and the error names it.
  std::vector<uint8_t> png;
  for (size_t i = 0; i < files.size(); ++i) {
    if (!cv::imencode(".png", flight.samples[i].image, png)) {
      throw std::runtime_error("cannot encode " + Quoted(files[i].string()) + " as PNG");
    }
    WriteFileAtomically(files[i].string(), std::string_view(reinterpret_cast<const char*>(png.data()), png.size()),
                        overwrite ? Overwrite::kYes : Overwrite::kNo);
  }
  return static_cast<int>(files.size());
}

}  // namespace nanotune::data
