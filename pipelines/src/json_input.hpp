#pragma once

#include <nlohmann/json.hpp>

#include <initializer_list>
#include <string>
#include <string_view>

#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"

/// Strict reading of JSON inputs: every error names the file and the key path
/// ("scene.json: obstacles[1].radius: expected a number, got string").
namespace trocar::cli {

/// Thrown for bad input files; the trocar command maps it to exit code 2.
using trocar::InputError;

/// A JSON value with the file and the key path it came from.
class JsonNode {
 public:
  JsonNode(const nlohmann::json& j, std::string file, std::string path)
      : j_(&j), file_(std::move(file)), path_(std::move(path)) {}

  /// Parses `text` (read from `file`); throws InputError with the parser's position.
  static nlohmann::json Parse(const std::string& text, const std::string& file);

  [[nodiscard]] bool Has(std::string_view key) const;
  [[nodiscard]] JsonNode operator[](std::string_view key) const;  ///< Required member.
  [[nodiscard]] JsonNode At(std::size_t i) const;                 ///< Array element.
  [[nodiscard]] std::size_t ArraySize() const;
  [[nodiscard]] double Number() const;
  [[nodiscard]] std::string String() const;
  [[nodiscard]] double Number(std::string_view key, double fallback) const;  ///< Optional member.
  [[nodiscard]] bool Bool(std::string_view key, bool fallback) const;        ///< Optional member.
  [[nodiscard]] Vec3 Vector3() const;  ///< [x, y, z], finite.
  /// Rejects members not in `allowed` (catches typos such as "raduis").
  void OnlyKeys(std::initializer_list<std::string_view> allowed) const;
  [[noreturn]] void Fail(const std::string& what) const;

 private:
  const nlohmann::json* j_;
  std::string file_;
  std::string path_;
};

}  // namespace trocar::cli
