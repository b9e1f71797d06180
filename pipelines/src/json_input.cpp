#include "json_input.hpp"

#include <algorithm>
#include <cmath>

namespace trocar::cli {

nlohmann::json JsonNode::Parse(const std::string& text, const std::string& file) {
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw InputError(file + ": not valid JSON: " + e.what());
  }
}

void JsonNode::Fail(const std::string& what) const {
  throw InputError(file_ + ": " + (path_.empty() ? std::string("(top level)") : path_) + ": " + what);
}

bool JsonNode::Has(std::string_view key) const {
  return j_->is_object() && j_->contains(std::string(key));
}

JsonNode JsonNode::operator[](std::string_view key) const {
  if (!j_->is_object()) Fail(std::string("expected an object, got ") + j_->type_name());
  const std::string k(key);
  const auto it = j_->find(k);
  const std::string child = path_.empty() ? k : path_ + "." + k;
  if (it == j_->end()) throw InputError(file_ + ": " + child + ": missing");
  return {*it, file_, child};
}

JsonNode JsonNode::At(std::size_t i) const {
  if (!j_->is_array()) Fail(std::string("expected an array, got ") + j_->type_name());
  if (i >= j_->size()) Fail("index " + std::to_string(i) + " out of range");
  return {(*j_)[i], file_, path_ + "[" + std::to_string(i) + "]"};
}

std::size_t JsonNode::ArraySize() const {
  if (!j_->is_array()) Fail(std::string("expected an array, got ") + j_->type_name());
  return j_->size();
}

double JsonNode::Number() const {
  if (!j_->is_number()) Fail(std::string("expected a number, got ") + j_->type_name());
  const double v = j_->get<double>();
  if (!std::isfinite(v)) Fail("expected a finite number");
  return v;
}

std::string JsonNode::String() const {
  if (!j_->is_string()) Fail(std::string("expected a string, got ") + j_->type_name());
  return j_->get<std::string>();
}

double JsonNode::Number(std::string_view key, double fallback) const {
  return Has(key) ? (*this)[key].Number() : fallback;
}

bool JsonNode::Bool(std::string_view key, bool fallback) const {
  if (!Has(key)) return fallback;
  const JsonNode n = (*this)[key];
  if (!n.j_->is_boolean()) n.Fail(std::string("expected true or false, got ") + n.j_->type_name());
  return n.j_->get<bool>();
}

Vec3 JsonNode::Vector3() const {
  if (!j_->is_array() || j_->size() != 3) {
    Fail("expected [x, y, z], got " + j_->dump());
  }
  return {At(0).Number(), At(1).Number(), At(2).Number()};
}

void JsonNode::OnlyKeys(std::initializer_list<std::string_view> allowed) const {
  if (!j_->is_object()) Fail(std::string("expected an object, got ") + j_->type_name());
  for (const auto& [key, value] : j_->items()) {
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end()) {
      std::string list;
      for (std::string_view a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      throw InputError(file_ + ": " + (path_.empty() ? key : path_ + "." + key) +
                       ": unknown key (allowed: " + list + ")");
    }
  }
}

}  // namespace trocar::cli
