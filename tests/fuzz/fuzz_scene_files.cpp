// The planner commands' scene files (runtime/scene_files.hpp): the first byte picks `modulate`'s
// DS scene, `dtr`'s scene or `depthmap --capsules`; the rest is the JSON file.
#include "fuzz_support.hpp"
#include "trocar/runtime/scene_files.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const auto p = trocar::fuzz::WriteInput("scene.json", trocar::fuzz::Bytes(data + 1, size - 1));
  switch (data[0] % 3) {
    case 0:
      trocar::fuzz::Expect([&] {
        trocar::runtime::DsScene s;
        trocar::runtime::LoadDsScene(p, &s);
      });
      break;
    case 1: trocar::fuzz::Expect([&] { (void)trocar::runtime::LoadDtrScene(p.string()); }); break;
    default: trocar::fuzz::Expect([&] { (void)trocar::runtime::LoadCapsules(p.string()); }); break;
  }
  return 0;
}
