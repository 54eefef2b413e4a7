#include "dataset/ros1_bag_layout.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "bzlib.h"
#include "roslz4/lz4s.h"

namespace ratslam::dataset::bag {
namespace {

constexpr char kMagic[] = "#ROSBAG V2.0\n";
constexpr char kOldMagic[] = "#ROSBAG V1.2";
// A record's header: a few named fields (a connection's is the longest, its topic).
constexpr uint32_t kMaxHeaderBytes = 1 << 20;

enum Op : uint8_t {
  kMessageData = 0x02,
  kBagHeader = 0x03,
  kIndexData = 0x04,
  kChunk = 0x05,
  kChunkInfo = 0x06,
  kConnection = 0x07,
};

uint32_t Le32(const char* p) {
  const auto* u = reinterpret_cast<const unsigned char*>(p);
  return uint32_t{u[0]} | uint32_t{u[1]} << 8 | uint32_t{u[2]} << 16 | uint32_t{u[3]} << 24;
}
uint64_t Le64(const char* p) { return uint64_t{Le32(p)} | uint64_t{Le32(p + 4)} << 32; }

struct Record {
  uint64_t at = 0;       // where its header length is
  uint64_t data_at = 0;  // where its data begins
  uint32_t data_len = 0;
  uint8_t op = 0;
  absl::flat_hash_map<std::string, std::string> fields;
  uint64_t end() const { return data_at + data_len; }
};

class Walker {
 public:
  Walker(const std::string& path, uint64_t size) : path_(path), in_(path, std::ios::binary), size_(size) {}
  bool is_open() const { return in_.is_open(); }

  absl::Status Error(uint64_t at, const std::string& what) const {
    const std::string where = chunk_ != nullptr ? absl::StrCat("in the chunk at byte ", chunk_at_, ", at its byte ", at)
                                                : absl::StrCat("at byte ", at);
    return absl::DataLossError(
        absl::StrCat(path_, ": not a readable ROS 1 bag (truncated, damaged or not a bag): ", where, ", ", what));
  }

  // `n` bytes at `at` of the file, or of the chunk being walked (chunk_ non-null).
  bool ReadAt(uint64_t at, char* out, size_t n) {
    if (chunk_ != nullptr) {
      if (at > chunk_->size() || n > chunk_->size() - at) return false;
      std::memcpy(out, chunk_->data() + at, n);
      return true;
    }
    if (at > size_ || n > size_ - at) return false;
    in_.seekg(static_cast<std::streamoff>(at));
    in_.read(out, static_cast<std::streamsize>(n));
    return static_cast<size_t>(in_.gcount()) == n;
  }

  // The fields of a header of `n` bytes (a record's, or a connection's), each a length and
  // NAME=VALUE within it: ros::Header::parse reads a field's length as it comes.
  absl::Status ParseFields(uint64_t at, const char* header, size_t n,
                           absl::flat_hash_map<std::string, std::string>* fields) {
    for (size_t p = 0; p < n;) {
      if (n - p < 4) return Error(at, "a header field cut short");
      const uint32_t field_len = Le32(header + p);
      p += 4;
      if (field_len > n - p) return Error(at, "a header field longer than its header");
      const std::string_view field(header + p, field_len);
      const size_t equals = field.find('=');
      if (equals == std::string_view::npos) return Error(at, "a header field without '='");
      if (fields != nullptr) {
        fields->insert_or_assign(std::string(field.substr(0, equals)), std::string(field.substr(equals + 1)));
      }
      p += field_len;
    }
    return absl::OkStatus();
  }

  // The record at `at`, which must end by `end`. A connection's data is a header too.
  absl::StatusOr<Record> ReadRecord(uint64_t at, uint64_t end) {
    Record r;
    r.at = at;
    char len[4];
    if (end - at < 4 || !ReadAt(at, len, 4)) return Error(at, "a record cut short");
    const uint32_t header_len = Le32(len);
    if (header_len > kMaxHeaderBytes || header_len > end - at - 4) {
      return Error(at, absl::StrCat("a record header of ", header_len, " bytes, past its end"));
    }
    header_.resize(header_len);
    if (!ReadAt(at + 4, header_.data(), header_len)) return Error(at, "a record header cut short");
    if (absl::Status s = ParseFields(at, header_.data(), header_len, &r.fields); !s.ok()) return s;
    auto op = r.fields.find("op");
    if (op == r.fields.end() || op->second.size() != 1) return Error(at, "a record without its op");
    r.op = static_cast<uint8_t>(op->second[0]);
    const uint64_t data_len_at = at + 4 + header_len;
    if (end - data_len_at < 4 || !ReadAt(data_len_at, len, 4)) return Error(at, "a record's data length cut short");
    r.data_len = Le32(len);
    r.data_at = data_len_at + 4;
    if (r.data_len > end - r.data_at) {
      return Error(at, absl::StrCat("a record of ", r.data_len, " data bytes, past its end"));
    }
    if (r.op == kConnection) {
      if (r.data_len > kMaxHeaderBytes) return Error(at, "a connection header over a MiB");
      header_.resize(r.data_len);
      if (!ReadAt(r.data_at, header_.data(), r.data_len)) return Error(at, "a connection header cut short");
      if (absl::Status s = ParseFields(at, header_.data(), r.data_len, nullptr); !s.ok()) return s;
    }
    return r;
  }

  // The field `name` of `r`, `bytes` long, as a little-endian number.
  absl::StatusOr<uint64_t> Number(const Record& r, const char* name, size_t bytes) const {
    auto it = r.fields.find(name);
    if (it == r.fields.end() || it->second.size() != bytes) {
      return Error(r.at, absl::StrCat("a record without its ", bytes, "-byte ", name));
    }
    return bytes == 8 ? Le64(it->second.data()) : Le32(it->second.data());
  }

  absl::Status Walk() {
    char magic[sizeof kMagic - 1] = {};
    if (!ReadAt(0, magic, sizeof magic)) return Error(0, "shorter than a bag's first line");
    if (std::memcmp(magic, kOldMagic, sizeof kOldMagic - 1) == 0) {
      // librosbag reads it without a bound on anything; such bags are from before 2010.
      return absl::UnimplementedError(absl::StrCat(
          path_, " is a bag of the old format 1.2, which is not read; rewrite it as format 2.0 (`rosbag filter ", path_,
          " new.bag True` does)"));
    }
    if (std::memcmp(magic, kMagic, sizeof magic) != 0) return Error(0, "it does not begin with #ROSBAG V2.0");

    absl::StatusOr<Record> header = ReadRecord(sizeof magic, size_);
    if (!header.ok()) return header.status();
    if (header->op != kBagHeader) return Error(header->at, "its first record is not the bag header");
    absl::StatusOr<uint64_t> index_pos = Number(*header, "index_pos", 8);
    absl::StatusOr<uint64_t> conn_count = Number(*header, "conn_count", 4);
    absl::StatusOr<uint64_t> chunk_count = Number(*header, "chunk_count", 4);
    for (const auto* s : {&index_pos, &conn_count, &chunk_count}) {
      if (!s->ok()) return s->status();
    }
    if (*index_pos == 0) return absl::OkStatus();  // not indexed: librosbag says so
    if (*index_pos >= size_) return Error(header->at, absl::StrCat("an index at ", *index_pos, ", past the end"));

    absl::flat_hash_set<uint64_t> starts;
    absl::flat_hash_map<uint64_t, uint32_t> chunks;  // where, its size uncompressed
    std::optional<uint32_t> last_chunk;              // the chunk an index record follows
    uint64_t connections = 0, chunk_infos = 0;
    for (uint64_t at = header->end(); at < size_;) {
      absl::StatusOr<Record> r = ReadRecord(at, size_);
      if (!r.ok()) return r.status();
      starts.insert(at);
      switch (r->op) {
        case kChunk: {
          absl::StatusOr<uint64_t> unpacked = Number(*r, "size", 4);
          if (!unpacked.ok()) return unpacked.status();
          if (*unpacked > kMaxRos1ChunkBytes) {
            return Error(at, absl::StrCat("a chunk of ", *unpacked, " bytes uncompressed (at most ", kMaxRos1ChunkBytes,
                                          " are read)"));
          }
          auto compression = r->fields.find("compression");
          // Another compression is librosbag's to refuse, as it does, by name.
          if (compression != r->fields.end() &&
              (compression->second == "none" || compression->second == "bz2" || compression->second == "lz4")) {
            if (absl::Status s = WalkChunk(*r, compression->second, static_cast<uint32_t>(*unpacked)); !s.ok()) {
              return s;
            }
          }
          chunks[at] = static_cast<uint32_t>(*unpacked);
          last_chunk = static_cast<uint32_t>(*unpacked);
          // What the index records after it may point at (none when its compression is
          // one librosbag refuses: it reads no message of that chunk).
          walked_chunk_ =
              compression != r->fields.end() &&
              (compression->second == "none" || compression->second == "bz2" || compression->second == "lz4");
          break;
        }
        case kIndexData:
          if (absl::Status s = CheckIndex(*r, last_chunk); !s.ok()) return s;
          break;
        case kConnection:
          if (at >= *index_pos) ++connections;
          break;
        case kChunkInfo: {
          absl::StatusOr<uint64_t> chunk_pos = Number(*r, "chunk_pos", 8);
          absl::StatusOr<uint64_t> count = Number(*r, "count", 4);
          if (!chunk_pos.ok()) return chunk_pos.status();
          if (!count.ok()) return count.status();
          if (!chunks.contains(*chunk_pos)) return Error(at, absl::StrCat("a chunk at ", *chunk_pos, " that is not"));
          if (*count * 8 != r->data_len) return Error(at, "a chunk's connection counts that do not fill its record");
          ++chunk_infos;
          break;
        }
        case kMessageData:
          break;
        default:
          return Error(at, absl::StrCat("a record of unknown op ", int{r->op}));
      }
      at = r->end();
    }
    if (!starts.contains(*index_pos)) return Error(header->at, absl::StrCat("an index at ", *index_pos, ", no record"));
    if (*conn_count != connections || *chunk_count != chunk_infos) {
      return Error(header->at, absl::StrCat("a header that counts ", *conn_count, " connections and ", *chunk_count,
                                            " chunks where the index holds ", connections, " and ", chunk_infos));
    }
    return absl::OkStatus();
  }

 private:
  // A chunk's records, uncompressed as librosbag will, tile it: connections and messages,
  // each within it. (Decompressing here costs a second pass over a compressed bag: lz4 at
  // memory speed, bz2 at tens of MB/s. librosbag parses what it decompressed without a
  // bound, so the records must be seen.)
  absl::Status WalkChunk(const Record& chunk, const std::string& compression, uint32_t unpacked) {
    if (compression == "none" && unpacked != chunk.data_len) {
      return Error(chunk.at, absl::StrCat("an uncompressed chunk of ", chunk.data_len, " bytes that says ", unpacked));
    }
    packed_.resize(chunk.data_len);
    if (!ReadAt(chunk.data_at, packed_.data(), packed_.size())) return Error(chunk.at, "a chunk cut short");
    if (compression == "none") {
      unpacked_.swap(packed_);
    } else {
      unpacked_.resize(unpacked);
      unsigned int got = unpacked;
      const bool ok = compression == "bz2"
                          ? BZ2_bzBuffToBuffDecompress(unpacked_.data(), &got, packed_.data(),
                                                       static_cast<unsigned int>(packed_.size()), 0, 0) == BZ_OK
                          : roslz4_buffToBuffDecompress(packed_.data(), static_cast<unsigned int>(packed_.size()),
                                                        unpacked_.data(), &got) == ROSLZ4_OK;
      if (!ok || got != unpacked) {
        return Error(chunk.at, absl::StrCat("a ", compression, " chunk that does not decompress to the ", unpacked,
                                            " bytes it says"));
      }
    }
    chunk_ = &unpacked_;
    chunk_at_ = chunk.at;
    messages_.clear();
    struct Back {
      Walker* w;
      ~Back() { w->chunk_ = nullptr; }
    } back{this};
    for (uint64_t at = 0; at < unpacked_.size();) {
      absl::StatusOr<Record> r = ReadRecord(at, unpacked_.size());
      if (!r.ok()) return r.status();
      if (r->op != kMessageData && r->op != kConnection) {
        return Error(at, absl::StrCat("a record of op ", int{r->op}, " inside a chunk"));
      }
      if (r->op == kMessageData) {
        absl::StatusOr<uint64_t> connection = Number(*r, "conn", 4);
        if (!connection.ok()) return connection.status();
        messages_[at] = static_cast<uint32_t>(*connection);
      }
      at = r->end();
    }
    return absl::OkStatus();
  }

  // An index record: version 1, its entries (time, offset) filling it, each the start of
  // a message of its connection in the chunk before it (librosbag reads a record header
  // wherever an entry points: one in the middle of a record asked for 2 GiB).
  absl::Status CheckIndex(const Record& r, std::optional<uint32_t> chunk) {
    absl::StatusOr<uint64_t> version = Number(r, "ver", 4);
    absl::StatusOr<uint64_t> count = Number(r, "count", 4);
    absl::StatusOr<uint64_t> connection = Number(r, "conn", 4);
    if (!version.ok()) return version.status();
    if (!count.ok()) return count.status();
    if (!connection.ok()) return connection.status();
    if (*version != 1) return Error(r.at, absl::StrCat("an index of version ", *version));
    if (!chunk) return Error(r.at, "an index before any chunk");
    if (*count * 12 != r.data_len) return Error(r.at, "an index whose entries do not fill its record");
    std::vector<char> entries(std::min<uint64_t>(r.data_len, 12 * 4096));
    for (uint64_t done = 0; done < r.data_len;) {
      const size_t n = static_cast<size_t>(std::min<uint64_t>(entries.size(), r.data_len - done));
      if (!ReadAt(r.data_at + done, entries.data(), n)) return Error(r.at, "an index cut short");
      for (size_t e = 0; e + 12 <= n; e += 12) {
        const uint32_t offset = Le32(entries.data() + e + 8);
        if (offset >= *chunk) {
          return Error(r.at, absl::StrCat("an index entry at offset ", offset, " of a chunk of ", *chunk, " bytes"));
        }
        if (walked_chunk_) {
          auto message = messages_.find(offset);
          if (message == messages_.end() || message->second != *connection) {
            return Error(r.at, absl::StrCat("an index entry at offset ", offset,
                                            ", where its chunk has no message of connection ", *connection));
          }
        }
      }
      done += n;
    }
    return absl::OkStatus();
  }

  const std::string path_;
  std::ifstream in_;
  const uint64_t size_;
  std::string header_;             // reused
  std::string packed_, unpacked_;  // a chunk, as stored and as librosbag will read it
  const std::string* chunk_ = nullptr;
  uint64_t chunk_at_ = 0;
  // The last chunk's messages: where each begins, its connection.
  absl::flat_hash_map<uint64_t, uint32_t> messages_;
  bool walked_chunk_ = false;
};

}  // namespace

absl::Status CheckRos1BagLayout(const std::string& path) {
  std::error_code error;
  const uintmax_t size = std::filesystem::file_size(path, error);
  if (error) return absl::NotFoundError(absl::StrCat("no ROS 1 bag at ", path, " (", error.message(), ")"));
  Walker walker(path, size);
  if (!walker.is_open()) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  return walker.Walk();
}

}  // namespace ratslam::dataset::bag
