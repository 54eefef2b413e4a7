#include "server/handlers/transfers.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <future>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/field_error.h"
#include "common/file_digest.h"
#include "common/status_macros.h"
#include "server/handlers/maps.h"
#include "server/reactor.h"

namespace ratslam::server {
namespace {

namespace fs = std::filesystem;

class ExportReactor final : public HandingOff<grpc::ServerWriteReactor<v1::MapChunk>> {
 public:
  // Every end of the call gives its place back first (see Slot::Release).
  void Finish(grpc::Status status) {
    slot_.Release();
    HandingOff::Finish(std::move(status));
  }

  ExportReactor(ServiceContext& context, grpc::CallbackServerContext* call, const v1::ExportMapRequest& request)
      : context_(context), call_(call) {
    context_.transfers.Add(call_);
    if (grpc::Status auth = context_.Authorize(call, Access::kRead); !auth.ok()) {
      Finish(auth);
      return;
    }
    slot_ = Slot(context.limits.exports, context.config.limits().max_concurrent_exports());
    if (!slot_.ok()) {
      Finish(context_.Refused(
          AllSlotsTaken(context_.config.limits().max_concurrent_exports(), "exports", "max_concurrent_exports")));
      return;
    }
    absl::StatusOr<std::string> name = RequestedMap(request);
    if (!name.ok()) {
      Finish(context_.Reply(name.status()));
      return;
    }
    context_.transfer_executor.Post([this, name = *std::move(name)] {
      absl::Status s = Export(name);
      if (!s.ok()) {
        Finish(context_.Reply(s));
        return;
      }
      WriteNext();
    });
  }
  void OnWriteDone(bool ok) override {
    WriteTookOver();
    if (!ok) {
      Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the client went away"));
      return;
    }
    context_.transfers.Touch(call_);
    WriteNext();
  }
  void OnDone() override {
    DoneTookOver();
    context_.transfers.Remove(call_);
    delete this;
  }

 private:
  absl::Status Export(const std::string& name) {
    // A loaded map solves its kept poses and writes them and its moved poses first, so
    // that the file has them.
    if (std::shared_ptr<MapWorker> worker = context_.registry.Find(name)) {
      std::promise<absl::Status> checkpointed;
      worker->Post([&checkpointed](MapWorker& w) { checkpointed.set_value(w.live().SolveAndCheckpoint()); });
      worker.reset();
      RATSLAM_RETURN_IF_ERROR(checkpointed.get_future().get());
    }
    RATSLAM_ASSIGN_OR_RETURN(const std::string folder, context_.scratch.CreateFolder("export-"));
    const std::string path = folder + "/map.db";
    absl::Status s = context_.store->ExportMap(name, path);
    // Sent from the file, a chunk at a time, not from a copy in memory; it is unlinked
    // at once, so that nothing is left behind whatever happens to the call.
    if (s.ok()) {
      file_.open(path, std::ios::binary);
      if (!file_) s = absl::InternalError("reading the exported map back failed");
    }
    RemoveDatabaseFiles(path);
    std::error_code ec;
    fs::remove(folder, ec);
    return s;
  }

  void WriteNext() {
    static constexpr size_t kChunk = 1 << 20;
    if (sent_digest_) {
      Finish(grpc::Status::OK);
      return;
    }
    buffer_.resize(kChunk);
    file_.read(buffer_.data(), static_cast<std::streamsize>(kChunk));
    const auto n = static_cast<size_t>(file_.gcount());
    chunk_.Clear();
    if (n == 0) {
      if (!file_.eof()) {
        Finish(grpc::Status(grpc::StatusCode::INTERNAL, "reading the exported map back failed"));
        return;
      }
      chunk_.set_sha256(digest_.Finish());
      sent_digest_ = true;
    } else {
      chunk_.set_data(buffer_.data(), n);
      digest_.Update(chunk_.data());
    }
    StartWrite(&chunk_);
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* call_;
  Slot slot_;
  std::ifstream file_;
  std::string buffer_;
  Sha256 digest_;
  bool sent_digest_ = false;
  v1::MapChunk chunk_;
};

class ImportReactor final : public HandingOff<grpc::ServerReadReactor<v1::ImportMapRequest>> {
 public:
  // Every end of the call gives its place back first (see Slot::Release).
  void Finish(grpc::Status status) {
    slot_.Release();
    HandingOff::Finish(std::move(status));
  }

  ImportReactor(ServiceContext& context, grpc::CallbackServerContext* call, v1::MapInfo* response)
      : context_(context), call_(call), response_(response) {
    context_.transfers.Add(call_);
    if (grpc::Status auth = context_.Authorize(call, Access::kWrite); !auth.ok()) {
      Finish(auth);
      return;
    }
    slot_ = Slot(context.limits.imports, context.config.limits().max_concurrent_imports());
    if (!slot_.ok()) {
      Finish(context_.Refused(
          AllSlotsTaken(context_.config.limits().max_concurrent_imports(), "imports", "max_concurrent_imports")));
      return;
    }
    StartRead(&request_);
  }
  void OnReadDone(bool ok) override {
    ReadTookOver();
    context_.transfers.Touch(call_);
    if (!ok) {
      // The client half-closed, or cancelled (which must import nothing).
      if (Cancelled()) {
        Finish(grpc::Status(grpc::StatusCode::CANCELLED, "the import was cancelled; nothing was imported"));
        return;
      }
      if (!header_) {
        Finish(context_.Reply(FieldError("header", "ImportMap needs a header message first")));
        return;
      }
      // The file's own faults are in the chunks it came in.
      context_.transfer_executor.Post([this] {
        Finish(context_.Reply(NamingField(Import(), "chunk", "the uploaded file is not a map this server can import")));
      });
      return;
    }
    if (!header_) {
      if (!request_.has_header()) {
        Finish(context_.Reply(FieldError("header", "the first ImportMap message must be the header")));
        return;
      }
      header_ = request_.header();
      absl::StatusOr<ScratchFile> file = context_.scratch.CreateFile("import-");
      if (!file.ok()) {
        Finish(context_.Reply(file.status()));
        return;
      }
      file_ = std::move(*file);
    } else {
      if (!request_.has_chunk()) {
        Finish(context_.Reply(FieldError("chunk", "after the header, ImportMap takes chunks only")));
        return;
      }
      if (bytes_ + request_.chunk().size() > context_.config.limits().max_import_bytes()) {
        Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            absl::StrCat("the map is larger than the server's limit of ",
                                         context_.config.limits().max_import_bytes(), " bytes")));
        return;
      }
      // Each chunk goes to the file as it comes, so that an upload holds one message in
      // memory, whatever its size. (A write to the page cache; the disk is met later.)
      if (absl::Status s = file_.Append(request_.chunk()); !s.ok()) {
        Finish(context_.Reply(s));
        return;
      }
      digest_.Update(request_.chunk());
      bytes_ += request_.chunk().size();
      request_.clear_chunk();
    }
    StartRead(&request_);
  }
  void OnCancel() override { cancelled_ = true; }
  void OnDone() override {
    DoneTookOver();
    context_.transfers.Remove(call_);
    delete this;
  }

 private:
  bool Cancelled() const { return cancelled_ || call_->IsCancelled(); }

  absl::Status Import() {
    absl::StatusOr<std::string> requested = RequestedMap(*header_, /*may_be_empty=*/true);
    if (!requested.ok()) return WithFieldPrefix(requested.status(), "header.");
    const std::string& name = *requested;
    // A new map counts against limits.max_maps; one that replaces another does not (when
    // the header names it, that is: the name in the file is known only to the store).
    RATSLAM_ASSIGN_OR_RETURN(const std::vector<storage::MapInfo> maps, context_.store->ListMaps());
    const bool replaces = header_->replace() && !name.empty() &&
                          std::any_of(maps.begin(), maps.end(), [&](const auto& m) { return m.name == name; });
    std::optional<CallLimits::MapReservation> room;
    if (!replaces) {
      absl::StatusOr<CallLimits::MapReservation> reserved = context_.limits.ReserveAnotherMap(*context_.store);
      if (!reserved.ok()) return reserved.status();
      room.emplace(*std::move(reserved));
    }
    RATSLAM_RETURN_IF_ERROR(file_.Close());
    if (!header_->sha256().empty() && header_->sha256().size() != Sha256::kBytes) {
      return FieldError("header.sha256",
                        absl::StrCat("header.sha256 has ", header_->sha256().size(), " bytes; a SHA-256 has 32"));
    }
    if (!header_->sha256().empty()) {
      if (const std::string got = digest_.Finish(); got != header_->sha256()) {
        return absl::DataLossError(absl::StrCat("the upload's SHA-256 is ", Hex(got), ", not the ",
                                                Hex(header_->sha256()),
                                                " its export gave: the file was damaged on its way or where it was "
                                                "kept; nothing was imported"));
      }
    }
    storage::ImportOptions options;
    options.as_name = name;
    options.replace = header_->replace();
    options.timeout = absl::Seconds(context_.config.limits().import_timeout_s());
    options.cancelled = [this] { return Cancelled(); };
    options.check_options = [this](const RatSlamOptions& o) {
      return CheckOptionsWithinLimits(o, context_.config.limits());
    };
    absl::StatusOr<storage::MapInfo> info = [&]() -> absl::StatusOr<storage::MapInfo> {
      // The map it replaces must not be in use, nor loaded while it is replaced.
      if (options.replace && !options.as_name.empty()) {
        RATSLAM_RETURN_IF_ERROR(context_.registry.BeginReplace(options.as_name));
        absl::StatusOr<storage::MapInfo> imported = context_.store->ImportMap(file_.path(), options);
        // Another map from now on, before anyone can load it: a paging begun on the old
        // one must not go on over it.
        if (imported.ok()) context_.watch_hub.For(options.as_name)->Renew();
        context_.registry.EndReplace(options.as_name);
        return imported;
      }
      return context_.store->ImportMap(file_.path(), options);
    }();
    file_ = ScratchFile();  // removed
    if (!info.ok()) return info.status();
    // Whoever watched the name saw another map: they fetch this one, told its statistics
    // (read on the control thread, as every GetMapStats is).
    context_.control.Post([&context = context_, name = info->name] {
      v1::MapStats stats;
      const bool read = FillMapStats(context, name, &stats).ok();
      context.watch_hub.Resync(name, read ? &stats : nullptr);
    });
    FillMapInfo(*info, 0, response_);
    return absl::OkStatus();
  }

  ServiceContext& context_;
  grpc::CallbackServerContext* call_;
  v1::MapInfo* response_;
  v1::ImportMapRequest request_;
  std::optional<v1::ImportMapRequest::Header> header_;
  ScratchFile file_;  // the upload so far; removed with the reactor
  uint64_t bytes_ = 0;
  Sha256 digest_;
  std::atomic<bool> cancelled_{false};
  Slot slot_;
};

}  // namespace

grpc::ServerWriteReactor<v1::MapChunk>* NewExportReactor(ServiceContext& context, grpc::CallbackServerContext* call,
                                                         const v1::ExportMapRequest& request) {
  return new ExportReactor(context, call, request);
}

grpc::ServerReadReactor<v1::ImportMapRequest>* NewImportReactor(ServiceContext& context,
                                                                grpc::CallbackServerContext* call,
                                                                v1::MapInfo* response) {
  return new ImportReactor(context, call, response);
}

}  // namespace ratslam::server
