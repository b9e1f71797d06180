// Task files (runtime/scenario_yaml.hpp ParseTask; docs/control.md "Task files").
#include "fuzz_support.hpp"
#include "trocar/runtime/scenario_yaml.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(trocar::fuzz::Bytes(data, size));
  trocar::fuzz::Expect([&] { (void)trocar::runtime::ParseTask(text, "fuzz_task.yaml"); });
  return 0;
}
