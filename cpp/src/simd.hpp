// Lanes of doubles for the hot kernels (element assembly, block-tridiagonal factorisation):
// GCC/Clang vector extensions, compiled once for the x86-64 baseline (SSE2) and once for AVX in
// functions marked ENDOARCH_AVX, chosen at run time by cpu_has_avx(). No FMA: both builds round
// alike, so results do not depend on the machine. Private to the core (not installed).
#pragma once

#include <cstring>

#if defined(__GNUC__) && !defined(__clang__)
// Every function taking or returning a vector is inlined: no vector ABI crosses a call.
#pragma GCC diagnostic ignored "-Wpsabi"
#endif

#if defined(__GNUC__) || defined(__clang__)
#define ENDOARCH_INLINE inline __attribute__((always_inline))
#define ENDOARCH_SIMD 1
#else
#error "endoarch's core needs GCC or Clang (their vector extensions carry the SIMD kernels)"
#endif

#if ENDOARCH_SIMD && (defined(__x86_64__) || defined(__i386__))
#define ENDOARCH_AVX_DISPATCH 1
#define ENDOARCH_AVX __attribute__((target("avx")))
// AVX-512 (F + VL) for the same 4-lane code: twice the vector registers, so fewer spills
#define ENDOARCH_AVX512 __attribute__((target("avx512f,avx512vl")))
#else
#define ENDOARCH_AVX_DISPATCH 0
#endif

namespace endoarch {

// True when the CPU (and OS) support AVX, unless ENDOARCH_NO_AVX=1 is set in the environment
// (the tests run the baseline kernels that way too). Read once.
bool cpu_has_avx();
// True when the CPU has AVX-512 F and VL (and AVX), unless ENDOARCH_NO_AVX512=1 (or ENDOARCH_NO_AVX=1).
bool cpu_has_avx512();

#if ENDOARCH_SIMD
typedef double v4d __attribute__((vector_size(32)));
typedef double v2d __attribute__((vector_size(16)));
typedef double v8d __attribute__((vector_size(64)));

// Lane count of a vector of doubles (1 for double itself).
template <class V>
constexpr int lane_count = sizeof(V) / sizeof(double);

ENDOARCH_INLINE v4d load4(const double* p) {
  v4d v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
ENDOARCH_INLINE v2d load2(const double* p) {
  v2d v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
// *dst = v, or *dst += v
template <bool kAdd, class V>
ENDOARCH_INLINE void put(double* dst, V v) {
  if (kAdd) {
    V d;
    std::memcpy(&d, dst, sizeof d);
    v += d;
  }
  std::memcpy(dst, &v, sizeof v);
}
// lanes 0-1 (which = 0) or 2-3 (which = 1)
ENDOARCH_INLINE v2d half(v4d v, int which) {
  v2d h;
  std::memcpy(&h, reinterpret_cast<const char*>(&v) + 16 * which, sizeof h);
  return h;
}
#if defined(__clang__)
#define ENDOARCH_SHUFFLE(a, b, i, j, k, l) __builtin_shufflevector(a, b, i, j, k, l)
#else
typedef long long v4i __attribute__((vector_size(32)));
#define ENDOARCH_SHUFFLE(a, b, i, j, k, l) __builtin_shuffle(a, b, v4i{i, j, k, l})
#endif
#endif

}  // namespace endoarch
