// OctoMap files (mapping/tissue_map.hpp): the first byte picks .bt (ReadBinary) or .ot (ReadFull).
#include <sstream>

#include "fuzz_support.hpp"
#include "trocar/mapping/tissue_map.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  std::istringstream in(std::string(trocar::fuzz::Bytes(data + 1, size - 1)));
  trocar::fuzz::Expect([&] {
    const trocar::mapping::TissueMap m = data[0] % 2 == 0 ? trocar::mapping::TissueMap::ReadBinary(in, "fuzz.bt")
                                                          : trocar::mapping::TissueMap::ReadFull(in, "fuzz.ot");
    (void)m.OccupiedVoxels();
  });
  return 0;
}
