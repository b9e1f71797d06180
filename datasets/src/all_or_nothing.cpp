#include "trocar/datasets/all_or_nothing.hpp"

#include <algorithm>
#include <fstream>
#include <system_error>

#include "trocar/common/status.hpp"

namespace trocar::datasets {

namespace fs = std::filesystem;

fs::path TemporaryPathFor(const fs::path& target) {
  fs::path tmp = target;
  std::string name(".");  // appended, not concatenated: GCC 12 warns falsely (-Wrestrict) on the latter
  name.append(target.stem().string()).append(".tmp").append(target.extension().string());
  tmp.replace_filename(name);
  return tmp;
}

void WriteFileChecked(const fs::path& path, std::string_view bytes) {
  std::ofstream f(path, std::ios::binary);
  if (!f) throw Error(path.string() + ": cannot open for writing");
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  f.close();  // flushes: a full disk shows here, not in write()
  if (f.fail()) throw Error(path.string() + ": cannot write (disk full or I/O error)");
}

std::function<void(const fs::path&)> TextFile(std::string content) {
  return [content = std::move(content)](const fs::path& p) { WriteFileChecked(p, content); };
}

// ---- StagedFiles ----

StagedFiles::~StagedFiles() { Discard(); }

void StagedFiles::Discard() noexcept {
  std::error_code ec;
  for (const auto& [target, tmp] : staged_) fs::remove(tmp, ec);
  staged_.clear();
  // Folders this stage created for its files, deepest first, if nothing else went into them.
  for (auto it = created_.rbegin(); it != created_.rend(); ++it) {
    if (fs::is_empty(*it, ec)) fs::remove(*it, ec);
  }
  created_.clear();
}

void StagedFiles::Add(const fs::path& target, const std::function<void(const fs::path&)>& write) {
  if (fs::is_directory(target)) throw ConfigError(target.string() + ": is a folder; expected the path of a file to write");
  // Missing parent folders are created, and removed again if the stage is discarded.
  std::vector<fs::path> missing;
  for (fs::path d = target.parent_path(); !d.empty() && !fs::exists(d); d = d.parent_path()) missing.push_back(d);
  for (auto it = missing.rbegin(); it != missing.rend(); ++it) {
    fs::create_directory(*it);
    created_.push_back(*it);
  }
  const fs::path tmp = TemporaryPathFor(target);
  staged_.emplace_back(target, tmp);
  // The user asked for the target: errors name it, not the temporary file the writer was given.
  const auto named = [&](const Error& e) {
    std::string what = e.what();
    const std::string t = tmp.string();
    for (std::size_t at = what.find(t); at != std::string::npos; at = what.find(t, at + 1)) {
      what.replace(at, t.size(), target.string());
    }
    return what;
  };
  try {
    write(tmp);
  } catch (const ConfigError& e) {
    throw ConfigError(named(e));
  } catch (const Error& e) {
    throw Error(named(e));
  }
}

void StagedFiles::Commit() {
  for (const auto& [target, tmp] : staged_) fs::rename(tmp, target);
  staged_.clear();
  created_.clear();
}

void WriteAllOrNothing(const std::vector<std::pair<fs::path, std::function<void(const fs::path&)>>>& outputs) {
  StagedFiles stage;
  for (const auto& [target, write] : outputs) stage.Add(target, write);
  stage.Commit();
}

// ---- StagedDirectory ----

StagedDirectory::StagedDirectory(fs::path target, const fs::path& marker)
    : target_(std::move(target)) {
  if (target_.filename().empty()) target_ = target_.parent_path();  // "out/" names "out"
  tmp_ = TemporaryPathFor(target_);
  if (fs::exists(target_)) {
    const bool replaceable = fs::is_directory(target_) && (fs::is_empty(target_) || fs::exists(target_ / marker));
    if (!replaceable) {
      throw ConfigError(target_.string() + ": exists and is not an earlier output of this command (no " +
                        marker.string() + "); choose a new folder");
    }
  }
  if (!target_.parent_path().empty()) fs::create_directories(target_.parent_path());
  fs::remove_all(tmp_);  // a stage left by a run that was killed
  fs::create_directory(tmp_);
}

StagedDirectory::~StagedDirectory() {
  if (committed_) return;
  std::error_code ec;
  fs::remove_all(tmp_, ec);
}

void StagedDirectory::Commit() {
  if (fs::exists(target_)) fs::remove_all(target_);  // an earlier output, checked at construction
  fs::rename(tmp_, target_);
  committed_ = true;
}

}  // namespace trocar::datasets
