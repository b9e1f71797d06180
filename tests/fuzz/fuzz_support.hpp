#pragma once
// Shared by the libFuzzer harnesses of trocar's readers (tests/fuzz, docs/testing.md "Fuzzing").
// The promise under test: a reader given any bytes returns a value or throws trocar::ConfigError
// (exit 2, the file and key named). Anything else — another exception (exit 1: bad_alloc, a
// library's own error), a crash, a sanitizer report, a hang — is a finding: the harness aborts so
// that libFuzzer saves the input.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "trocar/common/status.hpp"

namespace trocar::fuzz {

/// A scratch folder of this process (in /dev/shm when it exists: no disk I/O per input).
inline const std::filesystem::path& ScratchDir() {
  static const std::filesystem::path dir = [] {
    const std::filesystem::path base = std::filesystem::exists("/dev/shm") ? "/dev/shm" : std::filesystem::temp_directory_path();
    std::filesystem::path d = base / ("trocar_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

/// Writes the input to ScratchDir()/name and returns that path.
inline std::filesystem::path WriteInput(const std::string& name, std::string_view bytes) {
  const std::filesystem::path p = ScratchDir() / name;
  std::ofstream(p, std::ios::binary | std::ios::trunc).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return p;
}

/// Runs one read; ConfigError is the expected refusal, everything else aborts (a finding).
template <class F>
int Expect(F&& read) {
  try {
    read();
  } catch (const ConfigError&) {
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "trocar fuzz: not a ConfigError: %s\n", e.what());
    std::abort();
  }
  return 0;
}

inline std::string_view Bytes(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace trocar::fuzz
