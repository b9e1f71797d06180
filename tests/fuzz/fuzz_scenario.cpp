// Scenario YAML (runtime/scenario_yaml.hpp; docs/datasets.md) and task files (docs/control.md).
#include "fuzz_support.hpp"
#include "trocar/runtime/scenario_yaml.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(trocar::fuzz::Bytes(data, size));
  // Relative dVRK paths resolve against the scratch folder, where no file is: refused, named.
  trocar::fuzz::Expect([&] { (void)trocar::runtime::ParseScenario(text, "fuzz.yaml", trocar::fuzz::ScratchDir()); });
  return 0;
}
