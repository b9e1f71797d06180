#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

// Kept apart from image_io.hpp (C++20: std::span) so that C++17 code (the ROS component) can use it.
namespace trocar::datasets {

/// The temporary path a file is written to before it is renamed into place: `.STEM.tmp.EXT` beside
/// it (same directory, so the rename is atomic; the extension last, as encoders pick the format
/// from it). For a file that is written over a whole run (a recorder) as for WriteAllOrNothing.
std::filesystem::path TemporaryPathFor(const std::filesystem::path& target);

/// Files written under temporary names beside their targets (Add) and renamed into place together
/// (Commit); destroyed uncommitted, the temporaries are removed, and so are the folders Add created
/// for them. For outputs produced one at a time (`segment` over a sequence of pairs).
class StagedFiles {
 public:
  StagedFiles() = default;
  StagedFiles(const StagedFiles&) = delete;
  StagedFiles& operator=(const StagedFiles&) = delete;
  ~StagedFiles();
  /// Calls `write` with the temporary path of `target` (its errors name `target`).
  void Add(const std::filesystem::path& target, const std::function<void(const std::filesystem::path&)>& write);
  void Commit();
  void Discard() noexcept;

 private:
  std::vector<std::pair<std::filesystem::path, std::filesystem::path>> staged_;  // target, temporary
  std::vector<std::filesystem::path> created_;                                  // folders made, outermost first
};

/// An output folder built under a temporary sibling (`.NAME.tmp`) and renamed into place by
/// Commit; destroyed uncommitted, the sibling is removed, so a failed run leaves nothing. An
/// existing `target` is replaced at Commit only if it is empty or holds `marker` (an earlier
/// output of the same command); otherwise the constructor throws ConfigError naming it.
class StagedDirectory {
 public:
  StagedDirectory(std::filesystem::path target, const std::filesystem::path& marker);
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;
  ~StagedDirectory();
  /// Where the output is written until Commit.
  [[nodiscard]] const std::filesystem::path& path() const { return tmp_; }
  void Commit();

 private:
  std::filesystem::path target_, tmp_;
  bool committed_ = false;
};

/// Writes a set of files all-or-nothing: each writer is given a temporary path beside its target
/// (same directory, so the final rename is atomic); only when every writer has succeeded are they
/// renamed into place. On any failure the temporary files (and the folders created for them) are
/// removed and the error rethrown, so no output is left behind half-written.
void WriteAllOrNothing(
    const std::vector<std::pair<std::filesystem::path,
                                std::function<void(const std::filesystem::path&)>>>& outputs);

/// Writes `bytes` to `path` (binary), flushed and closed before it returns; throws trocar::Error
/// "PATH: cannot write (disk full or I/O error)" when any of it failed, so no short file passes.
void WriteFileChecked(const std::filesystem::path& path, std::string_view bytes);

/// A writer for WriteAllOrNothing that writes `content` as it is (text: CSV, JSON, YAML, HTML);
/// throws trocar::Error "PATH: cannot write" when the stream fails (a full disk).
std::function<void(const std::filesystem::path&)> TextFile(std::string content);

}  // namespace trocar::datasets
