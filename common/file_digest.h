// SHA-256 of a map file as it travels (ExportMap's last message, ImportMap's header, the
// FILE.sha256 that ratslam-client writes beside an export), so that a file damaged on its
// way, or where it was kept, is refused rather than imported with changed content.
#ifndef RATSLAM_COMMON_FILE_DIGEST_H_
#define RATSLAM_COMMON_FILE_DIGEST_H_

#include <memory>
#include <string>

#include "absl/strings/string_view.h"

namespace ratslam {

class Sha256 {
 public:
  static constexpr size_t kBytes = 32;
  Sha256();
  ~Sha256();
  Sha256(Sha256&&) noexcept;
  Sha256& operator=(Sha256&&) noexcept;

  void Update(absl::string_view data);
  // The 32-byte digest of everything given; the object starts afresh after.
  std::string Finish();

 private:
  struct State;
  std::unique_ptr<State> state_;
};

std::string Sha256Of(absl::string_view data);
// Lower-case hexadecimal, as sha256sum prints it.
std::string Hex(absl::string_view bytes);

}  // namespace ratslam

#endif  // RATSLAM_COMMON_FILE_DIGEST_H_
