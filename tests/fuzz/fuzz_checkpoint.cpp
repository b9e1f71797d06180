// offline's checkpoint (runtime/offline.hpp ReadOfflineCheckpoint): the input is
// state/checkpoint.json beside a map file map_000000.ot whose recorded size and hash it may or may
// not match.
#include "fuzz_support.hpp"
#include "trocar/runtime/offline.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path d = trocar::fuzz::ScratchDir() / "state";
    std::filesystem::create_directories(d);
    trocar::fuzz::WriteInput("state/map_000000.ot", "not a map");
    return d;
  }();
  trocar::fuzz::WriteInput("state/checkpoint.json", trocar::fuzz::Bytes(data, size));
  trocar::fuzz::Expect([&] { (void)trocar::runtime::ReadOfflineCheckpoint(dir); });
  return 0;
}
