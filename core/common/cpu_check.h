// The binaries are compiled for one pinned instruction set (CMakeLists.txt: SCFL_ARCH, x86-64-v3 =
// AVX2 + FMA by default), never the build machine's, so that the same seed gives the same bytes on
// every machine. On a CPU without that set an AVX2 instruction would kill the process with SIGILL
// and no word; instead each main includes this header once, whose constructor runs before any
// other of the binary's initialisers (priority 101) and exits with a message naming the reason.
// The check itself is compiled for baseline x86-64, so it runs on any CPU.
#ifndef SCFL_CORE_COMMON_CPU_CHECK_H_
#define SCFL_CORE_COMMON_CPU_CHECK_H_

#include <cstdio>
#include <cstdlib>

namespace scfl::internal {

#if defined(__x86_64__) && defined(__AVX2__) && defined(__FMA__)
__attribute__((constructor(101), target("arch=x86-64"))) inline void RequireBuildIsa() {
  __builtin_cpu_init();
  if (!__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("fma")) {
    std::fputs(
        "scfl: this CPU lacks AVX2/FMA, which this build requires (-march=x86-64-v3, the default "
        "that keeps results identical across machines). Rebuild with "
        "`cmake --preset release -DSCFL_ARCH=x86-64-v2` (other bytes, the same statistics).\n",
        stderr);
    std::exit(1);
  }
}
#endif

}  // namespace scfl::internal

#endif  // SCFL_CORE_COMMON_CPU_CHECK_H_
