// What the CPU offers for bfloat16, as libtorch itself sees it (models/src/cpu.rs decides from it).
// Asking libtorch rather than reading CPUID ourselves keeps the answer equal to what its kernels do:
// oneDNN's bf16 check follows its effective instruction set, which ONEDNN_MAX_CPU_ISA can lower.

#include <ATen/ATen.h>
#include <ATen/core/dispatch/Dispatcher.h>
#include <ATen/cpu/Utils.h>

#include <cstring>
#include <string>

namespace {

// The check libtorch's oneDNN convolutions make before a bf16 kernel (AVX-512 BW/VL/DQ or
// AVX-NE-CONVERT); without it they refuse bf16 inputs. Registered as an operator, not a C++ symbol.
bool onednn_has_bf16() {
  static const auto op = c10::Dispatcher::singleton().findSchemaOrThrow("mkldnn::_is_mkldnn_bf16_supported", "");
  std::vector<c10::IValue> stack;
  op.callBoxed(&stack);
  return stack.at(0).toBool();
}

bool capability(const std::unordered_map<std::string, c10::IValue>& caps, const char* name) {
  const auto it = caps.find(name);
  return it != caps.end() && it->second.isBool() && it->second.toBool();
}

}  // namespace

// The C entry point for Rust (models/src/cpu.rs): fills the three answers; null on success, else the
// error's message, to be released with free().
extern "C" char* wsc_bf16_support(bool* onednn_bf16, bool* avx512_bf16, bool* amx_bf16) {
  try {
    *onednn_bf16 = onednn_has_bf16();
    const auto caps = at::cpu::get_cpu_capabilities();
    *avx512_bf16 = capability(caps, "avx512_bf16");
    *amx_bf16 = capability(caps, "amx_bf16");
    return nullptr;
  } catch (const std::exception& e) {
    return strdup(e.what());
  }
}

// Every capability name libtorch reports, comma-separated, for diagnostics; free() the result.
extern "C" char* wsc_cpu_capabilities() {
  std::string names;
  for (const auto& [name, value] : at::cpu::get_cpu_capabilities()) {
    if (value.isBool() && value.toBool()) {
      names += names.empty() ? "" : ",";
      names += name;
    }
  }
  return strdup(names.c_str());
}
