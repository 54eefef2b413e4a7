// ROS 2 bags (rosbag2 with its default SQLite storage): metadata.yaml through yaml-cpp,
// the .db3 files through SQLite, and the CDR messages through eProsima's libfastcdr.
#include <sqlite3.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <utility>

#include "absl/cleanup/cleanup.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "dataset/bag_image.h"
#include "dataset/bag_reader.h"
#include "fastcdr/Cdr.h"
#include "fastcdr/FastBuffer.h"
#include "fastcdr/exceptions/Exception.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "yaml-cpp/yaml.h"

namespace ratslam::dataset::bag {
namespace {

namespace fs = std::filesystem;
using eprosima::fastcdr::Cdr;
using eprosima::fastcdr::FastBuffer;

MessageKind KindOf(const std::string& type) {
  if (type == "sensor_msgs/msg/Image") return MessageKind::kImage;
  if (type == "sensor_msgs/msg/CompressedImage") return MessageKind::kCompressedImage;
  if (type == "nav_msgs/msg/Odometry") return MessageKind::kOdometry;
  return MessageKind::kOther;
}

// One message's CDR bytes, read field by field. Sequence lengths are checked against what
// is left before anything is allocated: a bag is a file from anywhere.
class CdrReader {
 public:
  CdrReader(const void* data, size_t size)
      : size_(size),
        buffer_(static_cast<char*>(const_cast<void*>(data)), size),
        cdr_(buffer_, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR) {
    cdr_.read_encapsulation();
  }
  template <typename T>
  T Read() {
    T value{};
    cdr_ >> value;
    return value;
  }
  double Stamp() {  // builtin_interfaces/Time
    const int32_t sec = Read<int32_t>();
    const uint32_t nanosec = Read<uint32_t>();
    return static_cast<double>(sec) + 1e-9 * static_cast<double>(nanosec);
  }
  std::string String() { return Read<std::string>(); }
  void Bytes(std::vector<uint8_t>* out) {
    const uint32_t n = Read<uint32_t>();
    if (n > size_ - cdr_.getSerializedDataLength()) {
      throw eprosima::fastcdr::exception::NotEnoughMemoryException("a sequence longer than its message");
    }
    out->resize(n);
    if (n > 0) cdr_.deserializeArray(out->data(), n);
  }
  void Skip(size_t doubles) {
    for (size_t i = 0; i < doubles; ++i) Read<double>();
  }

 private:
  size_t size_;
  FastBuffer buffer_;
  Cdr cdr_;
};

// std_msgs/Header: stamp, frame_id.
double ReadHeader(CdrReader& r) {
  const double stamp = r.Stamp();
  r.String();
  return stamp;
}

struct RawImage {
  double stamp = 0;
  uint32_t height = 0, width = 0, step = 0;
  std::string encoding;
  std::vector<uint8_t> data;
};

RawImage ReadImage(CdrReader& r) {
  RawImage m;
  m.stamp = ReadHeader(r);
  m.height = r.Read<uint32_t>();
  m.width = r.Read<uint32_t>();
  m.encoding = r.String();
  r.Read<uint8_t>();  // is_bigendian: 8-bit encodings only
  m.step = r.Read<uint32_t>();
  r.Bytes(&m.data);
  return m;
}

struct CompressedImage {
  double stamp = 0;
  std::string format;
  std::vector<uint8_t> data;
};

CompressedImage ReadCompressed(CdrReader& r) {
  CompressedImage m;
  m.stamp = ReadHeader(r);
  m.format = r.String();
  r.Bytes(&m.data);
  return m;
}

TwistSample ReadOdometry(CdrReader& r, double record_time) {
  TwistSample s;
  s.stamp = ReadHeader(r);
  s.record_time = record_time;
  r.String();                    // child_frame_id
  r.Skip(7 + 36);                // pose: position, orientation, covariance
  s.v_trans = r.Read<double>();  // twist.twist.linear.x
  r.Skip(4);                     // linear.y, linear.z, angular.x, angular.y
  s.v_rot = r.Read<double>();    // angular.z
  return s;
}

struct Db {
  std::string path;
  sqlite3* db = nullptr;
  std::map<int64_t, std::string> topic_names;  // topics.id -> name
};

absl::Status SqliteError(const Db& f, const std::string& what) {
  return absl::DataLossError(absl::StrCat(f.path, ": not a readable rosbag2 SQLite file (", what, ": ",
                                          f.db != nullptr ? sqlite3_errmsg(f.db) : "cannot open", ")"));
}

// A message's bytes at most: the largest image we read (4096 x 4096, 3 channels) with room.
constexpr int kMaxMessageBytes = 256 << 20;
// metadata.yaml at most.
constexpr uintmax_t kMaxMetadataBytes = 16 << 20;

// A .db3 is a file from anywhere, and SQLite runs what its schema says: a `topics` or
// `messages` that is a view over an endless recursive query hung the reader. So it is
// opened read-only in defensive mode with views, triggers and schema functions off, and
// both names must be plain tables; and no query here costs more than a pass over the
// messages and a sort (no join, no correlated subquery, rows found by rowid), whatever
// indexes the file has or lacks.
absl::Status OpenUntrusted(Db& f) {
  if (sqlite3_open_v2(f.path.c_str(), &f.db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    return SqliteError(f, "open");
  }
  sqlite3_db_config(f.db, SQLITE_DBCONFIG_DEFENSIVE, 1, nullptr);
  sqlite3_db_config(f.db, SQLITE_DBCONFIG_TRUSTED_SCHEMA, 0, nullptr);
  sqlite3_db_config(f.db, SQLITE_DBCONFIG_ENABLE_TRIGGER, 0, nullptr);
  sqlite3_db_config(f.db, SQLITE_DBCONFIG_ENABLE_VIEW, 0, nullptr);
  sqlite3_limit(f.db, SQLITE_LIMIT_LENGTH, kMaxMessageBytes);
  sqlite3_stmt* stmt = nullptr;
  if (sqlite3_prepare_v2(f.db, "SELECT name, type, sql FROM sqlite_schema WHERE name IN ('topics', 'messages')", -1,
                         &stmt, nullptr) != SQLITE_OK) {
    return SqliteError(f, "its schema");
  }
  absl::Cleanup finalize = [stmt] { sqlite3_finalize(stmt); };
  int tables = 0;
  int rc;
  while ((rc = sqlite3_step(stmt)) == SQLITE_ROW) {
    const auto text = [&](int column) {
      const unsigned char* t = sqlite3_column_text(stmt, column);
      return t != nullptr ? std::string(reinterpret_cast<const char*>(t)) : std::string();
    };
    const std::string name = text(0), type = text(1), sql = text(2);
    if (type != "table" || !absl::StartsWithIgnoreCase(sql, "CREATE TABLE")) {
      return absl::DataLossError(absl::StrCat(f.path, ": not a rosbag2 SQLite file: its `", name, "` is a ", type, " (",
                                              sql.substr(0, 60), "), not a table"));
    }
    ++tables;
  }
  if (rc != SQLITE_DONE) return SqliteError(f, "its schema");
  if (tables != 2)
    return absl::DataLossError(absl::StrCat(f.path, ": not a rosbag2 SQLite file: no topics and messages tables"));
  return absl::OkStatus();
}

class Ros2Reader final : public BagReader {
 public:
  ~Ros2Reader() override {
    for (Db& f : files_) sqlite3_close(f.db);
  }

  absl::Status Open(const std::string& path) {
    path_ = path;
    std::vector<std::string> files;
    std::error_code error;  // the non-throwing overloads: a path from anywhere may be too long, a loop, ...
    if (fs::is_directory(path, error)) {
      const fs::path metadata = fs::path(path) / "metadata.yaml";
      if (!fs::is_regular_file(metadata, error)) {
        return absl::NotFoundError(absl::StrCat(path, " is not a rosbag2 folder: it has no metadata.yaml"));
      }
      absl::StatusOr<std::vector<std::string>> listed = ReadMetadata(metadata.string());
      if (!listed.ok()) return listed.status();
      files = std::move(*listed);
    } else if (fs::is_regular_file(path, error)) {
      files.push_back(path);
    } else {
      return absl::NotFoundError(absl::StrCat("no ROS 2 bag at ", path));
    }
    std::map<std::string, size_t> index;  // topic name -> topics_ entry
    for (const std::string& file : files) {
      Db& f = files_.emplace_back();
      f.path = file;
      if (!fs::is_regular_file(file, error)) {
        return absl::NotFoundError(absl::StrCat(path, ": its file ", file, " is missing or not a file"));
      }
      if (absl::Status s = OpenUntrusted(f); !s.ok()) return s;
      absl::StatusOr<std::map<int64_t, uint64_t>> counts = MessageCounts(f);
      if (!counts.ok()) return counts.status();
      sqlite3_stmt* stmt = nullptr;
      if (sqlite3_prepare_v2(f.db, "SELECT id, name, type, serialization_format FROM topics ORDER BY id", -1, &stmt,
                             nullptr) != SQLITE_OK) {
        return SqliteError(f, "its topics");
      }
      absl::Cleanup finalize = [stmt] { sqlite3_finalize(stmt); };
      int rc;
      while ((rc = sqlite3_step(stmt)) == SQLITE_ROW) {
        const int64_t id = sqlite3_column_int64(stmt, 0);
        const auto text = [&](int column) {
          const unsigned char* t = sqlite3_column_text(stmt, column);
          return t != nullptr ? std::string(reinterpret_cast<const char*>(t)) : std::string();
        };
        const std::string name = text(1), type = text(2), serialization = text(3);
        f.topic_names[id] = name;
        auto [it, added] = index.emplace(name, topics_.size());
        if (added) {
          BagTopic t;
          t.topic = name;
          t.datatype = type;
          t.kind = KindOf(type);
          t.readable = t.kind != MessageKind::kOther && serialization == "cdr";
          serializations_[name] = serialization;
          topics_.push_back(std::move(t));
        } else if (topics_[it->second].datatype != type || serializations_[name] != serialization) {
          // One name recorded with two types or serializations: readable as neither.
          BagTopic& t = topics_[it->second];
          if (t.datatype != type) {
            t.datatype = absl::StrCat(t.datatype, " and ", type);
            t.kind = MessageKind::kOther;
          }
          t.readable = false;
        }
        if (auto count = counts->find(id); count != counts->end()) {
          topics_[it->second].messages += count->second;
          counts->erase(count);  // a topic id listed twice counts its messages once
        }
      }
      if (rc != SQLITE_DONE) return SqliteError(f, "its topics");
    }
    return absl::OkStatus();
  }

  absl::Status Scan(const std::string& image_topic, const std::string& odom_topic,
                    const std::function<void(const ImageStamp&)>& on_image,
                    const std::function<void(const TwistSample&)>& on_twist) override {
    images_.clear();
    image_topic_ = image_topic;
    uint64_t odometry_messages = 0;
    for (size_t file = 0; file < files_.size(); ++file) {
      Db& f = files_[file];
      // The topics' ids, taken from the topics table already read: no join on a file whose
      // indexes are whatever it says.
      std::string ids;
      for (const auto& [id, name] : f.topic_names) {
        if (name == image_topic || (!odom_topic.empty() && name == odom_topic)) {
          absl::StrAppend(&ids, ids.empty() ? "" : ", ", id);
        }
      }
      if (ids.empty()) continue;
      sqlite3_stmt* stmt = nullptr;
      // The order `ros2 bag play` publishes in: by receive time.
      if (sqlite3_prepare_v2(f.db,
                             absl::StrCat("SELECT rowid, topic_id, timestamp, data FROM messages WHERE topic_id IN (",
                                          ids, ") ORDER BY timestamp, rowid")
                                 .c_str(),
                             -1, &stmt, nullptr) != SQLITE_OK) {
        return SqliteError(f, "its messages");
      }
      absl::Cleanup finalize = [stmt] { sqlite3_finalize(stmt); };
      int rc;
      while ((rc = sqlite3_step(stmt)) == SQLITE_ROW) {
        const auto topic = f.topic_names.find(sqlite3_column_int64(stmt, 1));
        if (topic == f.topic_names.end()) continue;
        const bool is_image = topic->second == image_topic;
        if (!is_image && (odom_topic.empty() || topic->second != odom_topic)) continue;
        const double record_time = 1e-9 * static_cast<double>(sqlite3_column_int64(stmt, 2));
        const void* data = sqlite3_column_blob(stmt, 3);
        const size_t size = static_cast<size_t>(sqlite3_column_bytes(stmt, 3));
        const size_t k = images_.size();
        try {
          if (data == nullptr || size < 4) throw eprosima::fastcdr::exception::NotEnoughMemoryException("empty");
          CdrReader r(data, size);
          if (!is_image) {
            on_twist(ReadOdometry(r, record_time));
            ++odometry_messages;
            continue;
          }
          ImageStamp s;
          s.record_time = record_time;
          if (Kind(image_topic) == MessageKind::kImage) {
            const RawImage m = ReadImage(r);
            if (absl::Status st = CheckRaw(m, k); !st.ok()) return st;
            s.stamp = m.stamp;
          } else {
            const CompressedImage m = ReadCompressed(r);
            if (!IsJpegOrPng(m.format)) {
              return absl::InvalidArgumentError(absl::StrCat(path_, ": ", image_topic, " #", k, " is in format \"",
                                                             m.format, "\"; JPEG and PNG are supported"));
            }
            s.stamp = m.stamp;
          }
          images_.push_back({file, sqlite3_column_int64(stmt, 0)});
          on_image(s);
        } catch (const eprosima::fastcdr::exception::Exception& e) {
          return absl::DataLossError(absl::StrCat(path_, ": ", topic->second, " #", is_image ? k : odometry_messages,
                                                  " does not decode as ", TypeOf(topic->second), " (", e.what(), ")"));
        }
      }
      if (rc != SQLITE_DONE) return SqliteError(f, "its messages");
    }
    return absl::OkStatus();
  }

  absl::StatusOr<cv::Mat> DecodeImage(size_t k, std::string* name) override {
    *name = absl::StrCat(image_topic_, " #", k);
    if (k >= images_.size()) return absl::OutOfRangeError(absl::StrCat(path_, ": no image ", k, " on ", image_topic_));
    Db& f = files_[images_[k].file];
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(f.db, "SELECT data FROM messages WHERE rowid = ?", -1, &stmt, nullptr) != SQLITE_OK) {
      return SqliteError(f, "a message");
    }
    absl::Cleanup finalize = [stmt] { sqlite3_finalize(stmt); };
    sqlite3_bind_int64(stmt, 1, images_[k].id);
    if (sqlite3_step(stmt) != SQLITE_ROW) return SqliteError(f, absl::StrCat("message ", images_[k].id));
    try {
      CdrReader r(sqlite3_column_blob(stmt, 0), static_cast<size_t>(sqlite3_column_bytes(stmt, 0)));
      if (Kind(image_topic_) == MessageKind::kImage) {
        RawImage m = ReadImage(r);
        if (absl::Status s = CheckRaw(m, k); !s.ok()) return s;
        return RawImageToMat(m.width, m.height, m.step, m.encoding, m.data.data());
      }
      const CompressedImage m = ReadCompressed(r);
      return DecodeCompressedImage(m.data, m.format, absl::StrCat(path_, ": ", *name));
    } catch (const eprosima::fastcdr::exception::Exception& e) {
      return absl::DataLossError(
          absl::StrCat(path_, ": ", *name, " does not decode as ", TypeOf(image_topic_), " (", e.what(), ")"));
    } catch (const std::bad_alloc&) {
      return absl::ResourceExhaustedError(absl::StrCat(path_, ": ", *name, " is too large to decode"));
    }
  }

 private:
  struct MessageRef {
    size_t file;
    int64_t id;
  };

  // How many messages each topic id has: one pass over the messages.
  static absl::StatusOr<std::map<int64_t, uint64_t>> MessageCounts(const Db& f) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(f.db, "SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id", -1, &stmt, nullptr) !=
        SQLITE_OK) {
      return SqliteError(f, "its messages");
    }
    absl::Cleanup finalize = [stmt] { sqlite3_finalize(stmt); };
    std::map<int64_t, uint64_t> counts;
    int rc;
    while ((rc = sqlite3_step(stmt)) == SQLITE_ROW) {
      counts[sqlite3_column_int64(stmt, 0)] += static_cast<uint64_t>(sqlite3_column_int64(stmt, 1));
    }
    if (rc != SQLITE_DONE) return SqliteError(f, "its messages");
    return counts;
  }

  absl::StatusOr<std::vector<std::string>> ReadMetadata(const std::string& metadata) {
    std::vector<std::string> files;
    std::error_code error;
    if (const uintmax_t size = fs::file_size(metadata, error); error || size > kMaxMetadataBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat(metadata, error ? ": cannot be read" : " is larger than a rosbag2 metadata file can be"));
    }
    try {
      const YAML::Node info = YAML::LoadFile(metadata)["rosbag2_bagfile_information"];
      if (!info) return absl::InvalidArgumentError(absl::StrCat(metadata, " has no rosbag2_bagfile_information"));
      const std::string storage = info["storage_identifier"] ? info["storage_identifier"].as<std::string>() : "";
      if (storage != "sqlite3") {
        return absl::UnimplementedError(absl::StrCat(
            path_, ": its storage is \"", storage,
            "\"; only rosbag2's SQLite storage (sqlite3) is read. Convert it with `ros2 bag convert` to sqlite3"));
      }
      const std::string compression = info["compression_format"] ? info["compression_format"].as<std::string>() : "";
      if (!compression.empty()) {
        return absl::UnimplementedError(absl::StrCat(path_, ": its files are compressed (", compression,
                                                     "), which is not supported; `ros2 bag decompress` it first"));
      }
      for (const YAML::Node& file : info["relative_file_paths"]) {
        // A file of the bag's own folder: a list that names one elsewhere is not a bag's.
        const fs::path relative = fs::path(file.as<std::string>()).lexically_normal();
        if (relative.empty() || relative.is_absolute() || *relative.begin() == "..") {
          return absl::InvalidArgumentError(absl::StrCat(metadata, ": relative_file_paths names ",
                                                         file.as<std::string>(), ", outside the bag's folder"));
        }
        files.push_back((fs::path(path_) / relative).string());
      }
    } catch (const YAML::Exception& e) {
      return absl::InvalidArgumentError(absl::StrCat(metadata, ": ", e.what()));
    }
    if (files.empty()) return absl::InvalidArgumentError(absl::StrCat(metadata, " lists no .db3 file"));
    return files;
  }

  std::string TypeOf(const std::string& topic) const {
    for (const BagTopic& t : topics_) {
      if (t.topic == topic) return t.datatype;
    }
    return "?";
  }

  MessageKind Kind(const std::string& topic) const {
    for (const BagTopic& t : topics_) {
      if (t.topic == topic) return t.kind;
    }
    return MessageKind::kOther;
  }

  absl::Status CheckRaw(const RawImage& m, size_t k) const {
    return CheckRawImage(m.width, m.height, m.step, m.encoding, m.data.size(),
                         absl::StrCat(path_, ": ", image_topic_, " #", k));
  }

  std::vector<Db> files_;
  std::map<std::string, std::string> serializations_;  // topic name -> its first row's
  std::string image_topic_;
  std::vector<MessageRef> images_;
};

// Writes one .db3 with rosbag2's schema and a metadata.yaml that lists it.
class Ros2Writer final : public BagWriter {
 public:
  ~Ros2Writer() override { sqlite3_close(db_); }

  absl::Status Open(const std::string& folder) {
    folder_ = folder;
    std::error_code error;
    fs::create_directories(folder, error);
    file_ = fs::path(folder).filename().string() + "_0.db3";
    const std::string path = (fs::path(folder) / file_).string();
    fs::remove(path, error);
    if (sqlite3_open(path.c_str(), &db_) != SQLITE_OK) return Error("open");
    return Exec(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);"
        "INSERT INTO schema VALUES (3, 'humble');"
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL, "
        "data BLOB NOT NULL);"
        "CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
        "BEGIN;");
  }

  absl::Status WriteCompressedImage(const std::string& topic, double stamp, const std::string& format,
                                    const std::vector<uint8_t>& data) override {
    return Write(topic, "sensor_msgs/msg/CompressedImage", stamp, [&](Cdr& cdr) {
      Header(cdr, stamp, "camera");
      cdr << format;
      cdr << static_cast<uint32_t>(data.size());
      cdr.serializeArray(data.data(), data.size());
    });
  }

  absl::Status WriteOdometry(const std::string& topic, double stamp, double v_trans, double v_rot) override {
    return Write(topic, "nav_msgs/msg/Odometry", stamp, [&](Cdr& cdr) {
      Header(cdr, stamp, "odom");
      cdr << std::string("base_link");
      const double pose[7] = {0, 0, 0, 0, 0, 0, 1};
      const double covariance[36] = {};
      cdr.serializeArray(pose, 7);
      cdr.serializeArray(covariance, 36);
      const double twist[6] = {v_trans, 0, 0, 0, 0, v_rot};
      cdr.serializeArray(twist, 6);
      cdr.serializeArray(covariance, 36);
    });
  }

  absl::Status Close() override {
    if (absl::Status s = Exec("COMMIT;"); !s.ok()) return s;
    std::ofstream yaml(fs::path(folder_) / "metadata.yaml");
    yaml << "rosbag2_bagfile_information:\n"
         << "  version: 5\n"
         << "  storage_identifier: sqlite3\n"
         << "  duration:\n    nanoseconds: " << (last_ns_ - first_ns_) << "\n"
         << "  starting_time:\n    nanoseconds_since_epoch: " << first_ns_ << "\n"
         << "  message_count: " << messages_ << "\n"
         << "  topics_with_message_count:\n";
    for (const auto& [name, topic] : topics_) {
      yaml << "    - topic_metadata:\n"
           << "        name: " << name << "\n        type: " << topic.type
           << "\n        serialization_format: cdr\n        offered_qos_profiles: \"\"\n"
           << "      message_count: " << topic.messages << "\n";
    }
    yaml << "  compression_format: \"\"\n  compression_mode: \"\"\n"
         << "  relative_file_paths:\n    - " << file_ << "\n";
    if (!yaml.flush()) return absl::DataLossError(absl::StrCat("writing ", folder_, "/metadata.yaml failed"));
    return absl::OkStatus();
  }

 private:
  struct Topic {
    int64_t id;
    std::string type;
    uint64_t messages = 0;
  };

  static void Header(Cdr& cdr, double stamp, const std::string& frame_id) {
    const double whole = std::floor(stamp);
    cdr << static_cast<int32_t>(whole) << static_cast<uint32_t>(std::llround((stamp - whole) * 1e9));
    cdr << frame_id;
  }

  template <typename Fill>
  absl::Status Write(const std::string& name, const std::string& type, double stamp, const Fill& fill) {
    auto [it, added] = topics_.emplace(name, Topic{static_cast<int64_t>(topics_.size()) + 1, type});
    if (added) {
      sqlite3_stmt* stmt = nullptr;
      sqlite3_prepare_v2(db_, "INSERT INTO topics VALUES (?, ?, ?, 'cdr', '')", -1, &stmt, nullptr);
      sqlite3_bind_int64(stmt, 1, it->second.id);
      sqlite3_bind_text(stmt, 2, name.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(stmt, 3, type.c_str(), -1, SQLITE_TRANSIENT);
      const int rc = sqlite3_step(stmt);
      sqlite3_finalize(stmt);
      if (rc != SQLITE_DONE) return Error("a topic");
    }
    FastBuffer buffer;
    Cdr cdr(buffer, Cdr::Endianness::LITTLE_ENDIANNESS, Cdr::DDS_CDR);
    cdr.serialize_encapsulation();
    fill(cdr);
    const int64_t ns = std::llround(stamp * 1e9);
    if (messages_ == 0) first_ns_ = ns;
    last_ns_ = ns;
    sqlite3_stmt* stmt = nullptr;
    sqlite3_prepare_v2(db_, "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", -1, &stmt, nullptr);
    sqlite3_bind_int64(stmt, 1, it->second.id);
    sqlite3_bind_int64(stmt, 2, ns);
    sqlite3_bind_blob(stmt, 3, cdr.getBufferPointer(), static_cast<int>(cdr.getSerializedDataLength()),
                      SQLITE_TRANSIENT);
    const int rc = sqlite3_step(stmt);
    sqlite3_finalize(stmt);
    if (rc != SQLITE_DONE) return Error("a message");
    ++it->second.messages;
    ++messages_;
    return absl::OkStatus();
  }

  absl::Status Exec(const char* sql) {
    return sqlite3_exec(db_, sql, nullptr, nullptr, nullptr) == SQLITE_OK ? absl::OkStatus() : Error(sql);
  }
  absl::Status Error(const std::string& what) {
    return absl::InternalError(
        absl::StrCat("writing ", folder_, ": ", what, ": ", db_ != nullptr ? sqlite3_errmsg(db_) : "cannot open"));
  }

  std::string folder_, file_;
  sqlite3* db_ = nullptr;
  std::map<std::string, Topic> topics_;
  uint64_t messages_ = 0;
  int64_t first_ns_ = 0, last_ns_ = 0;
};

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenRos2Bag(const std::string& path) {
  auto reader = std::make_unique<Ros2Reader>();
  if (absl::Status s = reader->Open(path); !s.ok()) return s;
  return std::unique_ptr<BagReader>(std::move(reader));
}

absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos2Bag(const std::string& folder) {
  auto writer = std::make_unique<Ros2Writer>();
  if (absl::Status s = writer->Open(folder); !s.ok()) return s;
  return std::unique_ptr<BagWriter>(std::move(writer));
}

}  // namespace ratslam::dataset::bag
