// Whether the kernels here may take their AVX-512 paths. They test the CPU at run time (never at build
// time, so one binary runs on any x86-64 CPU) and also obey ATEN_CPU_CAPABILITY, the variable that caps
// libtorch's own kernels: set to `avx2` or `default` it sends these to their portable paths too, so that
// with ONEDNN_MAX_CPU_ISA=AVX2 a whole process runs as on an AVX2-only CPU (.ci/run tests that way).
#pragma once

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <string>

inline bool avx512_capped_by_environment() {
  static const bool capped = [] {
    const char* value = std::getenv("ATEN_CPU_CAPABILITY");
    if (value == nullptr) {
      return false;
    }
    std::string level(value);
    std::transform(level.begin(), level.end(), level.begin(), [](unsigned char c) { return std::tolower(c); });
    return level == "avx2" || level == "default";
  }();
  return capped;
}
