// dVRK arm and tool files (datasets/dvrk_io.hpp): the first byte says which of the two is the
// input, the other is the shipped PSM or needle driver (TROCAR_SOURCE_DIR/datasets/dvrk).
#include "fuzz_support.hpp"
#include "trocar/datasets/dvrk_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::filesystem::path shipped = std::filesystem::path(TROCAR_SOURCE_DIR) / "datasets" / "dvrk";
  const auto p = trocar::fuzz::WriteInput("dvrk.json", trocar::fuzz::Bytes(data + 1, size - 1));
  const bool arm = data[0] % 2 == 0;
  trocar::fuzz::Expect([&] {
    (void)trocar::datasets::ReadDvrkArmWithTool(arm ? p : shipped / "kinematic_PSM.json",
                                                arm ? shipped / "tool_LARGE_NEEDLE_DRIVER_400006.json" : p);
  });
  return 0;
}
