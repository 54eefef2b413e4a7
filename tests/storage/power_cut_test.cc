// Power cuts, as SQLite's own crash tests make them: a VFS that keeps every file's bytes as
// a machine's page cache would, durable only once synced. A cut comes at a random write or
// sync; of what was written since each file's last sync, a random part reaches the disk
// (the kernel may have flushed any of it, in any order) and the rest is lost. Then the
// files as the disk holds them are opened afresh, as after the reboot.
//
// What a commit that returned OK wrote must survive (it is what a PoseUpdate promises), and
// the database must check. RATSLAM_POWER_CUT_TRIALS (default 300) and
// RATSLAM_POWER_CUT_SEED (default 2026) choose the trials; a failure names its trial.
#include <sqlite3.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/engine.h"
#include "gtest/gtest.h"
#include "storage/live_map.h"
#include "storage/sqlite_map_store.h"
#include "tests/storage/store_test_util.h"
#include "tests/test_util.h"

namespace ratslam::storage {
namespace {

using testing::LoopOptions;
using testing::NoiseFrames;
using testing::StoredFrame;

// The page cache and the disk, per file, and the cut.
class PowerCut {
 public:
  static PowerCut& Get() {
    static PowerCut* cut = new PowerCut();
    return *cut;
  }

  // Starts a trial: every image forgotten, the cut (if `cut_at`) at that write or sync.
  void Begin(uint64_t cut_at, uint64_t seed) {
    std::lock_guard<std::mutex> lock(mu_);
    images_.clear();
    operations_ = 0;
    cut_at_ = cut_at;
    cut_ = false;
    rng_.seed(seed);
  }
  // Cuts now, if the trial's cut has not come.
  void CutNow() {
    std::lock_guard<std::mutex> lock(mu_);
    if (!cut_) CutLocked();
  }
  bool cut() {
    std::lock_guard<std::mutex> lock(mu_);
    return cut_;
  }
  uint64_t operations() {
    std::lock_guard<std::mutex> lock(mu_);
    return operations_;
  }
  // Writes what the disk holds to the real files (the -shm, memory only, goes), and forgets
  // the images: the next open reads the files as the rebooted machine finds them.
  void Reboot() {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [path, image] : images_) {
      std::ofstream(path, std::ios::binary | std::ios::trunc)
          .write(image.durable.data(), static_cast<std::streamsize>(image.durable.size()));
    }
    for (const auto& [path, image] : images_) std::remove((path + "-shm").c_str());
    images_.clear();
    cut_ = false;
    cut_at_ = 0;
  }

  // Makes the VFS SQLite's default, over "unix"; Uninstall makes "unix" the default again
  // (other tests of the same process run on the real disk).
  static void Install() {
    static sqlite3_vfs* vfs = [] {
      sqlite3_vfs* unix_vfs = sqlite3_vfs_find("unix");
      static sqlite3_vfs ours = *unix_vfs;
      ours.zName = "power-cut";
      ours.szOsFile = static_cast<int>(sizeof(File)) + unix_vfs->szOsFile;
      ours.pAppData = unix_vfs;
      ours.xOpen = &Open;
      ours.xDelete = &Delete;
      ours.xAccess = &Access;
      return &ours;
    }();
    ASSERT_EQ(sqlite3_vfs_register(vfs, /*makeDflt=*/1), SQLITE_OK);
  }
  static void Uninstall() { sqlite3_vfs_register(sqlite3_vfs_find("unix"), /*makeDflt=*/1); }

 private:
  struct Op {
    bool truncate = false;
    int64_t offset = 0;  // or the size, for a truncate
    std::string bytes;
  };
  struct Image {
    std::string cached;   // what reads see
    std::string durable;  // what a cut keeps for certain
    std::vector<Op> pending;
  };
  // A file: ours, the unix VFS's after it (its locks and shared memory are real).
  struct File {
    sqlite3_file base;
    sqlite3_file* real;
    std::string* path;  // null for a temporary file, which is the unix VFS's alone
  };

  static sqlite3_vfs* Unix(sqlite3_vfs* vfs) { return static_cast<sqlite3_vfs*>(vfs->pAppData); }

  // An operation counted towards the cut; false once it has come (the caller fails).
  bool CountLocked() {
    if (cut_) return false;
    if (++operations_ == cut_at_) {
      CutLocked();
      return false;
    }
    return true;
  }
  void CutLocked() {
    cut_ = true;
    std::bernoulli_distribution reached(0.5);
    for (auto& [path, image] : images_) {
      std::string disk = image.durable;
      for (const Op& op : image.pending) {
        if (!reached(rng_)) continue;
        if (op.truncate) {
          disk.resize(static_cast<size_t>(op.offset));
        } else {
          const size_t end = static_cast<size_t>(op.offset) + op.bytes.size();
          if (disk.size() < end) disk.resize(end);
          std::memcpy(disk.data() + op.offset, op.bytes.data(), op.bytes.size());
        }
      }
      image.durable = std::move(disk);
      image.pending.clear();
    }
  }

  static int Open(sqlite3_vfs* vfs, const char* name, sqlite3_file* file, int flags, int* out_flags) {
    File* f = reinterpret_cast<File*>(file);
    f->real = reinterpret_cast<sqlite3_file*>(f + 1);
    f->path = nullptr;
    f->base.pMethods = nullptr;
    const int rc = Unix(vfs)->xOpen(Unix(vfs), name, f->real, flags, out_flags);
    if (rc != SQLITE_OK) return rc;
    f->base.pMethods = &kMethods;
    if (name == nullptr || (flags & (SQLITE_OPEN_MAIN_DB | SQLITE_OPEN_WAL | SQLITE_OPEN_MAIN_JOURNAL)) == 0) return rc;
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    auto [it, added] = cut.images_.try_emplace(name);
    if (added) {
      // A file the disk holds (after a reboot): what it holds is durable.
      std::ifstream in(name, std::ios::binary);
      it->second.durable.assign(std::istreambuf_iterator<char>(in), {});
      it->second.cached = it->second.durable;
    }
    f->path = new std::string(name);
    return rc;
  }
  static int Delete(sqlite3_vfs* vfs, const char* name, int sync_dir) {
    {
      PowerCut& cut = Get();
      std::lock_guard<std::mutex> lock(cut.mu_);
      if (cut.cut_) return SQLITE_IOERR_DELETE;
      cut.images_.erase(name);
    }
    return Unix(vfs)->xDelete(Unix(vfs), name, sync_dir);
  }
  static int Access(sqlite3_vfs* vfs, const char* name, int flags, int* result) {
    {
      PowerCut& cut = Get();
      std::lock_guard<std::mutex> lock(cut.mu_);
      if (cut.images_.contains(name)) {
        *result = 1;
        return SQLITE_OK;
      }
    }
    return Unix(vfs)->xAccess(Unix(vfs), name, flags, result);
  }

  static Image* ImageOf(File* f) { return f->path == nullptr ? nullptr : &Get().images_[*f->path]; }

  static int Close(sqlite3_file* file) {
    File* f = reinterpret_cast<File*>(file);
    delete f->path;
    f->path = nullptr;
    return f->real->pMethods->xClose(f->real);
  }
  static int Read(sqlite3_file* file, void* out, int amount, sqlite3_int64 offset) {
    File* f = reinterpret_cast<File*>(file);
    if (f->path == nullptr) return f->real->pMethods->xRead(f->real, out, amount, offset);
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    if (cut.cut_) return SQLITE_IOERR_READ;
    const std::string& cached = ImageOf(f)->cached;
    const size_t at = static_cast<size_t>(offset), n = static_cast<size_t>(amount);
    const size_t have = at < cached.size() ? std::min(n, cached.size() - at) : 0;
    if (have > 0) std::memcpy(out, cached.data() + at, have);
    if (have < n) {
      std::memset(static_cast<char*>(out) + have, 0, n - have);
      return SQLITE_IOERR_SHORT_READ;
    }
    return SQLITE_OK;
  }
  static int Write(sqlite3_file* file, const void* data, int amount, sqlite3_int64 offset) {
    File* f = reinterpret_cast<File*>(file);
    if (f->path == nullptr) return f->real->pMethods->xWrite(f->real, data, amount, offset);
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    if (!cut.CountLocked()) return SQLITE_IOERR_WRITE;
    Image& image = *ImageOf(f);
    const size_t end = static_cast<size_t>(offset) + static_cast<size_t>(amount);
    if (image.cached.size() < end) image.cached.resize(end);
    std::memcpy(image.cached.data() + offset, data, static_cast<size_t>(amount));
    image.pending.push_back({false, offset, std::string(static_cast<const char*>(data), static_cast<size_t>(amount))});
    return SQLITE_OK;
  }
  static int Truncate(sqlite3_file* file, sqlite3_int64 size) {
    File* f = reinterpret_cast<File*>(file);
    if (f->path == nullptr) return f->real->pMethods->xTruncate(f->real, size);
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    if (!cut.CountLocked()) return SQLITE_IOERR_TRUNCATE;
    Image& image = *ImageOf(f);
    image.cached.resize(static_cast<size_t>(size));
    image.pending.push_back({true, size, {}});
    return SQLITE_OK;
  }
  static int Sync(sqlite3_file* file, int flags) {
    File* f = reinterpret_cast<File*>(file);
    if (f->path == nullptr) return f->real->pMethods->xSync(f->real, flags);
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    if (!cut.CountLocked()) return SQLITE_IOERR_FSYNC;
    Image& image = *ImageOf(f);
    image.durable = image.cached;
    image.pending.clear();
    return SQLITE_OK;
  }
  static int FileSize(sqlite3_file* file, sqlite3_int64* size) {
    File* f = reinterpret_cast<File*>(file);
    if (f->path == nullptr) return f->real->pMethods->xFileSize(f->real, size);
    PowerCut& cut = Get();
    std::lock_guard<std::mutex> lock(cut.mu_);
    if (cut.cut_) return SQLITE_IOERR_FSTAT;
    *size = static_cast<sqlite3_int64>(ImageOf(f)->cached.size());
    return SQLITE_OK;
  }
  // Locks, file controls and shared memory are the real file's.
  static int Lock(sqlite3_file* file, int level) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xLock(real, level);
  }
  static int Unlock(sqlite3_file* file, int level) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xUnlock(real, level);
  }
  static int CheckReservedLock(sqlite3_file* file, int* out) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xCheckReservedLock(real, out);
  }
  static int FileControl(sqlite3_file* file, int op, void* arg) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    // A size hint would grow the real file, which holds nothing here.
    if (op == SQLITE_FCNTL_SIZE_HINT || op == SQLITE_FCNTL_CHUNK_SIZE) return SQLITE_OK;
    return real->pMethods->xFileControl(real, op, arg);
  }
  static int SectorSize(sqlite3_file* file) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xSectorSize(real);
  }
  static int DeviceCharacteristics(sqlite3_file* file) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xDeviceCharacteristics(real);
  }
  static int ShmMap(sqlite3_file* file, int page, int size, int extend, void volatile** out) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xShmMap(real, page, size, extend, out);
  }
  static int ShmLock(sqlite3_file* file, int offset, int n, int flags) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xShmLock(real, offset, n, flags);
  }
  static void ShmBarrier(sqlite3_file* file) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    real->pMethods->xShmBarrier(real);
  }
  static int ShmUnmap(sqlite3_file* file, int delete_flag) {
    sqlite3_file* real = reinterpret_cast<File*>(file)->real;
    return real->pMethods->xShmUnmap(real, delete_flag);
  }

  // Version 2: shared memory, and no xFetch, so that every read comes through Read.
  static constexpr sqlite3_io_methods kMethods = {
      2,       &Close,      &Read,      &Write,     &Truncate,          &Sync,       &FileSize,
      &Lock,   &Unlock,     &CheckReservedLock,    &FileControl,       &SectorSize, &DeviceCharacteristics,
      &ShmMap, &ShmLock,    &ShmBarrier, &ShmUnmap, nullptr,            nullptr};

  std::mutex mu_;
  std::map<std::string, Image> images_;
  uint64_t operations_ = 0, cut_at_ = 0;
  bool cut_ = false;
  std::mt19937_64 rng_;
};

uint64_t EnvOr(const char* name, uint64_t fallback) {
  const char* value = std::getenv(name);
  return value != nullptr && *value != '\0' ? std::strtoull(value, nullptr, 10) : fallback;
}

constexpr uint32_t kFrames = 120;

const std::vector<StoredFrame>& Frames() {
  static const auto* frames = new std::vector<StoredFrame>(NoiseFrames(kFrames, 160, 60, 17));
  return *frames;
}

// What a trial's client was told: the map's size after the last commit that returned OK.
struct Told {
  size_t templates = 0, experiences = 0, links = 0;
};

// Maps the frames, a commit each (a checkpoint every 25), until the power goes.
Told MapUntilTheCut(const std::string& path, StoreOptions::Synchronous synchronous) {
  Told told;
  OpenOptions options;
  options.store.set_synchronous(synchronous);
  absl::StatusOr<std::unique_ptr<MapStore>> store = OpenSqliteMapStore(path, options);
  if (!store.ok()) return told;  // cut while it was made
  if (!(*store)->CreateMap("noise", LoopOptions()).ok()) return told;
  absl::StatusOr<std::unique_ptr<LiveMap>> live =
      LiveMap::Open(**store, "noise", std::make_unique<Map>(LoopOptions()),
                    {.checkpoint_every_frames = 25, .save_states_every = std::chrono::milliseconds(0)});
  if (!live.ok()) return told;
  absl::StatusOr<LiveSession*> session = (*live)->OpenSession("robot", SessionMode::kMapping, false);
  if (!session.ok()) return told;
  const Map& map = (*live)->map();
  FrameResult result;
  for (const StoredFrame& frame : Frames()) {
    if (!(*live)->Step(**session, frame.frame(), &result).ok() || !(*live)->Commit().ok()) break;
    told = {map.templates().size(), map.graph().size(), map.graph().links().size()};
    if (!(*live)->CheckpointIfDue().ok()) break;
  }
  // The process is gone with the power: its sessions stay open, nothing more is written.
  PowerCut::Get().CutNow();
  return told;
}

struct Outcome {
  int trials = 0, lost = 0, unchecked = 0;
};

Outcome RunTrials(const std::string& dir, StoreOptions::Synchronous synchronous, uint64_t trials, uint64_t seed) {
  PowerCut& cut = PowerCut::Get();
  // A run without a cut says how many writes and syncs a whole run makes.
  const std::string dry = dir + "/dry.db";
  cut.Begin(0, seed);
  MapUntilTheCut(dry, synchronous);
  const uint64_t operations = cut.operations();
  cut.Reboot();
  Outcome outcome;
  std::mt19937_64 rng(seed);
  for (uint64_t trial = 0; trial < trials; ++trial) {
    const std::string path = absl::StrCat(dir, "/trial", trial, ".db");
    const uint64_t cut_at = std::uniform_int_distribution<uint64_t>(1, operations)(rng);
    cut.Begin(cut_at, seed * 1000 + trial);
    const Told told = MapUntilTheCut(path, synchronous);
    cut.Reboot();
    ++outcome.trials;
    // The rebooted machine: the files as the disk holds them.
    absl::StatusOr<std::unique_ptr<MapStore>> store = OpenSqliteMapStore(path, {});
    if (!store.ok()) {
      // Cut before the database was first made whole: nothing was told.
      if (told.templates > 0) ++outcome.unchecked;
      EXPECT_EQ(told.templates, 0u) << "trial " << trial << ": " << store.status();
      continue;
    }
    absl::StatusOr<CheckReport> report = (*store)->Check();
    if (!report.ok() || !report->ok()) {
      ++outcome.unchecked;
      ADD_FAILURE() << "trial " << trial << " (cut at operation " << cut_at << " of " << operations
                    << "): the database does not check: "
                    << (report.ok() ? report->problems.front() : report.status().ToString());
      continue;
    }
    absl::StatusOr<std::unique_ptr<Map>> map = (*store)->LoadMap("noise");
    const size_t templates = map.ok() ? (*map)->templates().size() : 0;
    const size_t experiences = map.ok() ? (*map)->graph().size() : 0;
    if (templates < told.templates || experiences < told.experiences) {
      ++outcome.lost;
      if (synchronous == StoreOptions::SYNCHRONOUS_FULL) {
        ADD_FAILURE() << "trial " << trial << " (cut at operation " << cut_at << " of " << operations << "): told "
                      << told.templates << " landmarks and " << told.experiences << " experiences, kept "
                      << templates << " and " << experiences;
      }
    }
  }
  return outcome;
}

class PowerCutTest : public testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    PowerCut::Install();
  }
  void TearDown() override {
    PowerCut::Uninstall();
    TempDirTest::TearDown();
  }
};

// synchronous=FULL, the default: every commit that returned OK survives any cut, and the
// database checks. synchronous=NORMAL, under the same cuts, loses commits it reported: the
// harness can tell, and that is why FULL is the default.
TEST_F(PowerCutTest, EveryCommitReportedSurvivesACutWithFullSync) {
  const uint64_t trials = EnvOr("RATSLAM_POWER_CUT_TRIALS", 300);
  const uint64_t seed = EnvOr("RATSLAM_POWER_CUT_SEED", 2026);
  const Outcome full = RunTrials(Path(""), StoreOptions::SYNCHRONOUS_FULL, trials, seed);
  std::filesystem::create_directories(Path("normal"));
  const Outcome normal = RunTrials(Path("normal"), StoreOptions::SYNCHRONOUS_NORMAL, trials, seed);
  std::printf("power cuts: FULL %d trials, %d lost reported commits, %d did not check; NORMAL %d trials, %d lost, %d "
              "did not check\n",
              full.trials, full.lost, full.unchecked, normal.trials, normal.lost, normal.unchecked);
  EXPECT_EQ(full.lost, 0);
  EXPECT_EQ(full.unchecked, 0);
  EXPECT_EQ(normal.unchecked, 0) << "NORMAL keeps the database consistent";
  EXPECT_GT(normal.lost, 0) << "the cuts never took back a reported commit under NORMAL: the harness is blind";
}

}  // namespace
}  // namespace ratslam::storage
