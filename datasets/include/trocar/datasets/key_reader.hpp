#pragma once
// The one strict reader of trocar's JSON and YAML inputs (scenes, scenarios, tasks, the online
// configuration, run state, dVRK kinematics): every error is a trocar::ConfigError naming the file,
// the key path and what was wrong ("scenario.yaml: instruments[1].keys[0].tip_m: expected [x, y, z],
// got 2 numbers"). YAML is resolved by the YAML 1.2 core schema into the same tree as JSON, so both
// are read by one set of rules.

#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <initializer_list>
#include <string>
#include <string_view>

#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"

namespace trocar::datasets {

/// A parsed input: its tree and the name its errors give it.
struct InputDocument {
  std::string file;   ///< Named in every error.
  nlohmann::json root;
  std::string hint;   ///< Appended to every error (e.g. "rerun with --restart"), or empty.
};

/// Parses JSON / YAML text read from `file`; throws ConfigError with the parser's position. JSON may
/// carry // and /* */ comments (the dVRK's kinematics files do). YAML
/// plain scalars resolve as YAML 1.2's core schema: null (~, null, empty), booleans (true / false in
/// three spellings), integers, floats (.inf, .nan included), everything else and every quoted scalar
/// a string; a repeated key in a mapping is an error.
[[nodiscard]] InputDocument ParseJsonInput(const std::string& text, std::string file);
[[nodiscard]] InputDocument ParseYamlInput(const std::string& text, std::string file);
/// Reads and parses a file; a missing file, a folder or unreadable text → ConfigError naming it.
[[nodiscard]] InputDocument LoadJsonInput(const std::filesystem::path& path);
[[nodiscard]] InputDocument LoadYamlInput(const std::filesystem::path& path);

/// A value in an InputDocument with its key path ("obstacles[1].radius"). Cheap to copy; valid while
/// its document lives. Required reads throw ConfigError when the key is missing or the type wrong;
/// Get() leaves an absent optional key's default in place.
class KeyNode {
 public:
  explicit KeyNode(const InputDocument& doc) : j_(&doc.root), doc_(&doc) {}

  [[nodiscard]] const std::string& path() const { return path_; }
  [[nodiscard]] const nlohmann::json& json() const { return *j_; }

  [[nodiscard]] bool Has(std::string_view key) const;  ///< A member that is present and not null.
  [[nodiscard]] KeyNode operator[](std::string_view key) const;  ///< Required member.
  /// The member, or (absent) a null node with its key path: for Fail() on a missing key with a
  /// reason ("missing (a replay needs it)") and for reads that test Has() first.
  [[nodiscard]] KeyNode Child(std::string_view key) const;
  [[nodiscard]] KeyNode At(std::size_t i) const;                 ///< Array element.
  [[nodiscard]] std::size_t Size() const;                        ///< Array length.

  [[nodiscard]] double Number() const;  ///< A finite number.
  [[nodiscard]] long long Integer() const;  ///< An integral number (10 or 10.0).
  [[nodiscard]] std::uint64_t Unsigned() const;  ///< A non-negative integer.
  [[nodiscard]] std::string String() const;
  [[nodiscard]] bool Bool() const;
  [[nodiscard]] Vec3 Vector3() const;  ///< [x, y, z], finite.
  /// [x, y, z], finite, of norm at most `max_norm` (a position within a bound of the origin, a
  /// bounded velocity: 1e308 is a number, not a place).
  [[nodiscard]] Vec3 Vector3(double max_norm) const;
  [[nodiscard]] Pose3 Pose() const;    ///< 16 finite numbers, row-major 4 × 4, last row [0 0 0 1].

  [[nodiscard]] double Number(std::string_view key, double fallback) const;
  [[nodiscard]] bool Bool(std::string_view key, bool fallback) const;
  void Get(std::string_view key, double* v) const;
  void Get(std::string_view key, int* v) const;
  void Get(std::string_view key, unsigned* v) const;
  void Get(std::string_view key, bool* v) const;
  void Get(std::string_view key, std::string* v) const;
  void Get(std::string_view key, Vec3* v) const;

  /// Rejects members not in `allowed` (catches typos such as "raduis"), naming the allowed ones.
  void OnlyKeys(std::initializer_list<std::string_view> allowed) const;
  /// Throws ConfigError "file: path: what[; hint]".
  [[noreturn]] void Fail(const std::string& what) const;

  /// Runs `make` (a library constructor or Validate() on parameters read from this node) and gives a
  /// ConfigError it throws this node's file and key path: "scene.json: params: DtrParams.max_cps = 1:
  /// must be in [3, 100000]". The one place where a library's error gets a file's context.
  template <typename F>
  decltype(auto) Checked(F&& make) const {
    try {
      return make();
    } catch (const ConfigError& e) {
      Fail(e.what());
    }
  }

 private:
  KeyNode(const nlohmann::json* j, const InputDocument* doc, std::string path)
      : j_(j), doc_(doc), path_(std::move(path)) {}
  [[nodiscard]] std::string Got() const;  ///< "got string \"x\"" for errors.

  const nlohmann::json* j_;
  const InputDocument* doc_;
  std::string path_;
};

}  // namespace trocar::datasets
