#include "simd.hpp"

#include <cstdlib>

namespace endoarch {

bool cpu_has_avx() {
#if ENDOARCH_AVX_DISPATCH
  static const bool avx = [] {
    __builtin_cpu_init();
    const char* off = std::getenv("ENDOARCH_NO_AVX");
    return __builtin_cpu_supports("avx") && !(off && off[0] == '1');
  }();
  return avx;
#else
  return false;
#endif
}

bool cpu_has_avx512() {
#if ENDOARCH_AVX_DISPATCH
  static const bool avx512 = [] {
    const char* off = std::getenv("ENDOARCH_NO_AVX512");
    return cpu_has_avx() && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
           !(off && off[0] == '1');
  }();
  return avx512;
#else
  return false;
#endif
}

}  // namespace endoarch
