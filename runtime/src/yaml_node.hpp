#pragma once
// Strict reading of YAML inputs (scenarios, the online configuration): every error names the file
// and the key path ("scenario.yaml: instruments[1].keys[0].tip_m: expected [x, y, z]").

#include <yaml-cpp/yaml.h>

#include <initializer_list>
#include <set>
#include <string>

#include "trocar/common/status.hpp"
#include "trocar/common/types.hpp"

namespace trocar::runtime {

/// A YAML node with its key path, for errors ("scenario.yaml: instruments[1].keys[0].tip_m: ...").
class YamlNode {
 public:
  YamlNode(YAML::Node n, std::string file, std::string path) : n_(std::move(n)), file_(std::move(file)), path_(std::move(path)) {}

  [[noreturn]] void Fail(const std::string& what) const {
    throw InputError(file_ + ": " + (path_.empty() ? std::string("(top level)") : path_) + ": " + what);
  }
  void OnlyKeys(std::initializer_list<const char*> keys) const {
    if (!n_.IsMap()) Fail("expected a mapping");
    const std::set<std::string> allowed(keys.begin(), keys.end());
    for (const auto& kv : n_) {
      const std::string k = kv.first.as<std::string>();
      if (!allowed.count(k)) Child(k).Fail("unknown key");
    }
  }
  bool Has(const char* key) const { return n_.IsMap() && n_[key]; }
  YamlNode Child(const std::string& key) const { return YamlNode(n_[key], file_, path_.empty() ? key : path_ + "." + key); }
  YamlNode At(std::size_t i) const { return YamlNode(n_[i], file_, path_ + "[" + std::to_string(i) + "]"); }
  std::size_t SeqSize() const {
    if (!n_.IsSequence()) Fail("expected a list");
    return n_.size();
  }
  double Number() const {
    if (!n_.IsScalar()) Fail("expected a number");
    try {
      return n_.as<double>();
    } catch (const YAML::Exception&) {
      Fail("expected a number, got '" + n_.Scalar() + "'");
    }
  }
  std::string String() const {
    if (!n_.IsScalar()) Fail("expected a string");
    return n_.Scalar();
  }
  Vec3 Vector3() const {
    if (!n_.IsSequence() || n_.size() != 3) Fail("expected [x, y, z]");
    return {At(0).Number(), At(1).Number(), At(2).Number()};
  }
  // Optional fields keep their defaults.
  void Get(const char* key, double* v) const { if (Has(key)) *v = Child(key).Number(); }
  void Get(const char* key, int* v) const {
    if (!Has(key)) return;
    const double d = Child(key).Number();
    if (d != static_cast<int>(d)) Child(key).Fail("expected an integer");
    *v = static_cast<int>(d);
  }
  void Get(const char* key, unsigned* v) const {
    int i = static_cast<int>(*v);
    Get(key, &i);
    if (i < 0) Child(key).Fail("expected a non-negative integer");
    *v = static_cast<unsigned>(i);
  }
  void Get(const char* key, bool* v) const {
    if (!Has(key)) return;
    const YamlNode c = Child(key);
    if (!c.n_.IsScalar()) c.Fail("expected true or false");
    try {
      *v = c.n_.as<bool>();
    } catch (const YAML::Exception&) {
      c.Fail("expected true or false, got '" + c.n_.Scalar() + "'");
    }
  }
  void Get(const char* key, std::string* v) const { if (Has(key)) *v = Child(key).String(); }
  void Get(const char* key, Vec3* v) const { if (Has(key)) *v = Child(key).Vector3(); }

 private:
  YAML::Node n_;
  std::string file_, path_;
};

/// Reads and parses a YAML file; throws InputError naming it.
inline YAML::Node LoadYamlFile(const std::string& path) {
  try {
    return YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw InputError(path + ": cannot open");
  } catch (const YAML::Exception& e) {
    throw InputError(path + ": not valid YAML: " + e.what());
  }
}

}  // namespace trocar::runtime
