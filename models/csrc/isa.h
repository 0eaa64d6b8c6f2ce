// Which vector paths the kernels here may take. They test the CPU at run time (never at build time, so one
// binary runs on any x86-64 CPU) and also obey ATEN_CPU_CAPABILITY, the variable that caps libtorch's own
// kernels: `avx2` keeps these off AVX-512 too, so that with ONEDNN_MAX_CPU_ISA=AVX2 a whole process runs
// as on an AVX2-only CPU (.ci/run tests that way), and `default` sends them to their scalar paths.
#pragma once

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <string>

// ATEN_CPU_CAPABILITY in lower case, or empty where it is not set.
inline std::string capability_cap() {
  const char* value = std::getenv("ATEN_CPU_CAPABILITY");
  std::string level(value == nullptr ? "" : value);
  std::transform(level.begin(), level.end(), level.begin(), [](unsigned char c) { return std::tolower(c); });
  return level;
}

inline bool avx512_capped_by_environment() {
  static const bool capped = [] {
    const std::string level = capability_cap();
    return level == "avx2" || level == "default";
  }();
  return capped;
}

// `default` also keeps the kernels off their AVX2 paths, as it keeps libtorch's.
inline bool avx2_capped_by_environment() {
  static const bool capped = capability_cap() == "default";
  return capped;
}
