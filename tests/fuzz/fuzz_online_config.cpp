// `trocar online --config` (runtime/online.hpp LoadOnlineConfig; docs/control.md).
#include "fuzz_support.hpp"
#include "trocar/runtime/online.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto p = trocar::fuzz::WriteInput("online.yaml", trocar::fuzz::Bytes(data, size));
  trocar::fuzz::Expect([&] { (void)trocar::runtime::LoadOnlineConfig(p); });
  return 0;
}
