// SCFL_NN_CHECK: a precondition check that stays on in release builds. The learning kernels state
// their preconditions as REQUIRES: and are called from code that has validated its inputs at the edge
// (ARCHITECTURE principle 8); a violated REQUIRES is a programming error, so it aborts with a message
// instead of silently reading out of bounds. The checks are O(1) (sizes only).
#ifndef SCFL_CORE_NN_CHECK_H_
#define SCFL_CORE_NN_CHECK_H_

#include <cstdio>
#include <cstdlib>

#define SCFL_NN_CHECK(cond, msg)                                                        \
  do {                                                                                  \
    if (!(cond)) {                                                                      \
      std::fprintf(stderr, "%s:%d: REQUIRES failed: %s (%s)\n", __FILE__, __LINE__, #cond, \
                   msg);                                                                \
      std::abort();                                                                     \
    }                                                                                   \
  } while (0)

#endif  // SCFL_CORE_NN_CHECK_H_
