#include "trocar/datasets/key_reader.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <cctype>
#include <sstream>
#include <string_view>

namespace trocar::datasets {
namespace {

constexpr int kMaxDepth = 64;  // trocar's inputs are a few levels deep

std::string ReadText(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw ConfigError(path.string() + ": is a folder, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path.string() + ": cannot open");
  // Bounded: trocar's JSON and YAML inputs are kilobytes (a scenario with its keyframes, a task);
  // a device or a runaway file (/dev/zero) is refused instead of read until memory runs out.
  constexpr std::size_t kMaxBytes = std::size_t{64} << 20;
  std::string text;
  char buf[1 << 16];
  while (in.read(buf, sizeof buf) || in.gcount() > 0) {
    text.append(buf, static_cast<std::size_t>(in.gcount()));
    if (text.size() > kMaxBytes) throw ConfigError(path.string() + ": larger than 64 MiB: not a trocar input file");
  }
  if (in.bad()) throw ConfigError(path.string() + ": cannot read");
  return text;
}

// YAML 1.2 core schema (https://yaml.org/spec/1.2.2/#1032-tag-resolution) for a plain scalar.
// Hand-written matchers of its regular expressions (std::regex trips GCC 12's -Wmaybe-uninitialized
// in the sanitizer build, and is slow).
bool AllOf(std::string_view s, int (*is)(int)) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [is](char c) { return is(static_cast<unsigned char>(c)) != 0; });
}
std::string_view Unsigned(std::string_view s) { return !s.empty() && (s[0] == '-' || s[0] == '+') ? s.substr(1) : s; }
int IsOctal(int c) { return c >= '0' && c <= '7'; }
// [-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?
bool IsFloat(std::string_view s) {
  s = Unsigned(s);
  std::size_t i = 0, int_digits = 0, frac_digits = 0;
  while (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i]))) ++i, ++int_digits;
  if (i < s.size() && s[i] == '.') {
    ++i;
    while (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i]))) ++i, ++frac_digits;
  }
  if (int_digits == 0 && frac_digits == 0) return false;
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < s.size() && (s[i] == '-' || s[i] == '+')) ++i;
    return AllOf(s.substr(i), std::isdigit);
  }
  return i == s.size();
}
bool OneOf(std::string_view s, std::initializer_list<std::string_view> words) {
  return std::find(words.begin(), words.end(), s) != words.end();
}

nlohmann::json ResolvePlain(const std::string& s) {
  if (OneOf(s, {"", "~", "null", "Null", "NULL"})) return nullptr;
  if (OneOf(s, {"true", "True", "TRUE"})) return true;
  if (OneOf(s, {"false", "False", "FALSE"})) return false;
  const auto integer = [&](const char* text, int base) -> nlohmann::json {
    errno = 0;
    char* end = nullptr;
    const long long v = std::strtoll(text, &end, base);
    if (errno == ERANGE) return std::strtod(s.c_str(), nullptr);  // beyond 64 bits: a float
    return v;
  };
  const std::string_view v(s);
  if (AllOf(Unsigned(v), std::isdigit)) return integer(s.c_str(), 10);
  if (v.starts_with("0o") && AllOf(v.substr(2), IsOctal)) return integer(s.c_str() + 2, 8);
  if (v.starts_with("0x") && AllOf(v.substr(2), std::isxdigit)) return integer(s.c_str() + 2, 16);
  if (IsFloat(v)) return std::strtod(s.c_str(), nullptr);  // 1e999 → inf
  if (OneOf(Unsigned(v), {".inf", ".Inf", ".INF"})) {
    return v[0] == '-' ? -std::numeric_limits<double>::infinity() : std::numeric_limits<double>::infinity();
  }
  if (OneOf(v, {".nan", ".NaN", ".NAN"})) return std::numeric_limits<double>::quiet_NaN();
  return s;
}

nlohmann::json FromYaml(const YAML::Node& n, const std::string& file, const std::string& path, int depth) {
  // A bound on nesting: trocar's inputs are a few levels deep; a deeply nested file is malformed.
  if (depth > kMaxDepth) {
    throw ConfigError(file + ": " + (path.empty() ? "(top level)" : path) + ": nested deeper than " +
                      std::to_string(kMaxDepth) + " levels");
  }
  switch (n.Type()) {
    case YAML::NodeType::Undefined:
    case YAML::NodeType::Null:
      return nullptr;
    case YAML::NodeType::Scalar: {
      const std::string& tag = n.Tag();
      if (tag == "!" || tag == "tag:yaml.org,2002:str") return n.Scalar();  // quoted or !!str
      return ResolvePlain(n.Scalar());
    }
    case YAML::NodeType::Sequence: {
      nlohmann::json a = nlohmann::json::array();
      std::size_t i = 0;
      for (const YAML::Node& e : n) {
        a.push_back(FromYaml(e, file, path + "[" + std::to_string(i) + "]", depth + 1));
        ++i;
      }
      return a;
    }
    case YAML::NodeType::Map: {
      nlohmann::json o = nlohmann::json::object();
      for (const auto& kv : n) {
        if (!kv.first.IsScalar()) {
          throw ConfigError(file + ": " + (path.empty() ? "(top level)" : path) + ": line " +
                            std::to_string(kv.first.Mark().line + 1) + ": a key must be a plain name");
        }
        const std::string key = kv.first.Scalar();
        const std::string child = path.empty() ? key : path + "." + key;
        if (o.contains(key)) {
          throw ConfigError(file + ": " + child + ": line " + std::to_string(kv.first.Mark().line + 1) +
                            ": key given twice");
        }
        o[key] = FromYaml(kv.second, file, child, depth + 1);
      }
      return o;
    }
  }
  return nullptr;
}

std::string Joined(std::initializer_list<std::string_view> names) {
  std::string list;
  for (std::string_view a : names) list += (list.empty() ? "" : ", ") + std::string(a);
  return list;
}

}  // namespace

InputDocument ParseJsonInput(const std::string& text, std::string file) {
  InputDocument doc{std::move(file), {}, {}};
  try {
    // Comments are allowed: the dVRK's kinematics files carry them. Nesting is bounded as in YAML
    // (a 100,000-deep array would overflow the stack when the tree is destroyed).
    const nlohmann::json::parser_callback_t bound = [&doc](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
      if (depth > kMaxDepth) throw ConfigError(doc.file + ": nested deeper than " + std::to_string(kMaxDepth) + " levels");
      return true;
    };
    doc.root = nlohmann::json::parse(text, bound, /*allow_exceptions=*/true, /*ignore_comments=*/true);
  } catch (const nlohmann::json::exception& e) {
    throw ConfigError(doc.file + ": not valid JSON: " + e.what());
  }
  return doc;
}

InputDocument ParseYamlInput(const std::string& text, std::string file) {
  InputDocument doc{std::move(file), {}, {}};
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(doc.file + ": not valid YAML: " + e.what());
  }
  doc.root = FromYaml(root, doc.file, "", 0);
  return doc;
}

InputDocument LoadJsonInput(const std::filesystem::path& path) { return ParseJsonInput(ReadText(path), path.string()); }
InputDocument LoadYamlInput(const std::filesystem::path& path) { return ParseYamlInput(ReadText(path), path.string()); }

void KeyNode::Fail(const std::string& what) const {
  std::string msg = doc_->file + ": " + (path_.empty() ? std::string("(top level)") : path_) + ": " + what;
  if (!doc_->hint.empty()) msg += "; " + doc_->hint;
  throw ConfigError(msg);
}

std::string KeyNode::Got() const {
  // (Invalid UTF-8 in a string is shown as U+FFFD: dump() would throw on it, inside the error.)
  std::string text = j_->dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  if (text.size() > 40) text = text.substr(0, 37) + "...";
  return std::string("got ") + j_->type_name() + (j_->is_structured() || j_->is_null() ? "" : " " + text);
}

bool KeyNode::Has(std::string_view key) const {
  if (!j_->is_object()) return false;
  const auto it = j_->find(std::string(key));
  return it != j_->end() && !it->is_null();
}

KeyNode KeyNode::operator[](std::string_view key) const {
  if (!j_->is_object()) Fail("expected a mapping of keys, " + Got());
  const std::string k(key);
  const auto it = j_->find(k);
  KeyNode child(it == j_->end() ? j_ : &*it, doc_, path_.empty() ? k : path_ + "." + k);
  if (it == j_->end()) child.Fail("missing");
  return child;
}

KeyNode KeyNode::Child(std::string_view key) const {
  static const nlohmann::json kNull;
  const std::string k(key);
  const nlohmann::json* member = &kNull;
  if (j_->is_object()) {
    const auto it = j_->find(k);
    if (it != j_->end()) member = &*it;
  }
  return {member, doc_, path_.empty() ? k : path_ + "." + k};
}

KeyNode KeyNode::At(std::size_t i) const {
  if (!j_->is_array()) Fail("expected a list, " + Got());
  if (i >= j_->size()) Fail("index " + std::to_string(i) + " out of range (" + std::to_string(j_->size()) + " items)");
  return {&(*j_)[i], doc_, path_ + "[" + std::to_string(i) + "]"};
}

std::size_t KeyNode::Size() const {
  if (!j_->is_array()) Fail("expected a list, " + Got());
  return j_->size();
}

double KeyNode::Number() const {
  if (!j_->is_number()) Fail("expected a number, " + Got());
  const double v = j_->get<double>();
  if (!std::isfinite(v)) Fail("expected a finite number, got " + std::to_string(v));
  return v;
}

long long KeyNode::Integer() const {
  if (j_->is_number_integer()) return j_->get<long long>();
  if (j_->is_number_unsigned()) {
    const std::uint64_t u = j_->get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(std::numeric_limits<long long>::max())) Fail("integer out of range");
    return static_cast<long long>(u);
  }
  const double d = Number();
  if (d != std::floor(d) || std::abs(d) > 9.0e15) Fail("expected an integer, " + Got());
  return static_cast<long long>(d);
}

std::uint64_t KeyNode::Unsigned() const {
  if (j_->is_number_unsigned()) return j_->get<std::uint64_t>();
  const long long v = Integer();
  if (v < 0) Fail("expected a non-negative integer, " + Got());
  return static_cast<std::uint64_t>(v);
}

std::string KeyNode::String() const {
  if (!j_->is_string()) Fail("expected a string, " + Got());
  return j_->get<std::string>();
}

bool KeyNode::Bool() const {
  if (!j_->is_boolean()) Fail("expected true or false, " + Got());
  return j_->get<bool>();
}

Vec3 KeyNode::Vector3() const {
  if (!j_->is_array() || j_->size() != 3) Fail("expected [x, y, z], " + Got());
  return {At(0).Number(), At(1).Number(), At(2).Number()};
}

Vec3 KeyNode::Vector3(double max_norm) const {
  const Vec3 v = Vector3();
  const double norm = v.stableNorm();  // (1e308 squared is inf)
  if (!(norm <= max_norm)) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "norm %.6g exceeds %.6g", norm, max_norm);
    Fail(buf);
  }
  return v;
}

Pose3 KeyNode::Pose() const {
  if (!j_->is_array() || j_->size() != 16) Fail("expected 16 numbers (a row-major 4 x 4 transform), " + Got());
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = At(static_cast<std::size_t>(4 * r + c)).Number();
  }
  if ((m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9) Fail("the last row must be [0 0 0 1]");
  Pose3 T;
  T.matrix() = m;
  return T;
}

double KeyNode::Number(std::string_view key, double fallback) const { return Has(key) ? (*this)[key].Number() : fallback; }
bool KeyNode::Bool(std::string_view key, bool fallback) const { return Has(key) ? (*this)[key].Bool() : fallback; }

void KeyNode::Get(std::string_view key, double* v) const {
  if (Has(key)) *v = (*this)[key].Number();
}
void KeyNode::Get(std::string_view key, int* v) const {
  if (!Has(key)) return;
  const KeyNode c = (*this)[key];
  const long long i = c.Integer();
  if (i < std::numeric_limits<int>::min() || i > std::numeric_limits<int>::max()) c.Fail("integer out of range");
  *v = static_cast<int>(i);
}
void KeyNode::Get(std::string_view key, unsigned* v) const {
  if (!Has(key)) return;
  const KeyNode c = (*this)[key];
  const std::uint64_t u = c.Unsigned();
  if (u > std::numeric_limits<unsigned>::max()) c.Fail("integer out of range");
  *v = static_cast<unsigned>(u);
}
void KeyNode::Get(std::string_view key, bool* v) const {
  if (Has(key)) *v = (*this)[key].Bool();
}
void KeyNode::Get(std::string_view key, std::string* v) const {
  if (Has(key)) *v = (*this)[key].String();
}
void KeyNode::Get(std::string_view key, Vec3* v) const {
  if (Has(key)) *v = (*this)[key].Vector3();
}

void KeyNode::OnlyKeys(std::initializer_list<std::string_view> allowed) const {
  if (!j_->is_object()) Fail("expected a mapping of keys, " + Got());
  for (const auto& [key, value] : j_->items()) {
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end()) {
      KeyNode(&value, doc_, path_.empty() ? key : path_ + "." + key).Fail("unknown key (allowed: " + Joined(allowed) + ")");
    }
  }
}

}  // namespace trocar::datasets
