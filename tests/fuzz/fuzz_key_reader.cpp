// The strict reader (datasets/key_reader.hpp) on any bytes as JSON and as YAML: parsed, or
// refused with a ConfigError; then every node walked as users' readers do (keys, sizes, numbers).
#include "fuzz_support.hpp"
#include "trocar/datasets/key_reader.hpp"

namespace {

void Walk(const trocar::datasets::KeyNode& n, int depth) {
  if (depth > 80) return;
  const nlohmann::json& j = n.json();
  if (j.is_object()) {
    for (const auto& [k, v] : j.items()) Walk(n[k], depth + 1);
  } else if (j.is_array()) {
    for (std::size_t i = 0; i < n.Size(); ++i) Walk(n.At(i), depth + 1);
    if (n.Size() == 3) (void)n.Vector3();
  } else if (j.is_number()) {
    (void)n.Number();
  } else if (j.is_string()) {
    (void)n.String();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(trocar::fuzz::Bytes(data, size));
  for (const bool yaml : {false, true}) {
    trocar::fuzz::Expect([&] {
      const trocar::datasets::InputDocument doc =
          yaml ? trocar::datasets::ParseYamlInput(text, "fuzz.yaml") : trocar::datasets::ParseJsonInput(text, "fuzz.json");
      Walk(trocar::datasets::KeyNode(doc), 0);
    });
  }
  return 0;
}
