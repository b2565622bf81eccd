// The version of the build and the git commit it was configured from (cmake/version.cmake writes
// them into the build tree at configure time). Every binary prints VersionLine() for --version;
// every run folder records both in run.json; every process exports them in scfl_build_info.
#ifndef SCFL_CORE_COMMON_VERSION_H_
#define SCFL_CORE_COMMON_VERSION_H_

#include <string>
#include <string_view>

namespace scfl {

std::string_view Version();    // the project version of CMakeLists.txt, e.g. "0.1.0"
std::string_view GitCommit();  // full hex commit, or "unknown" (no git at configure time)

// "NAME 0.1.0 (commit 0123456789ab)": what `NAME --version` prints.
std::string VersionLine(std::string_view binary);

}  // namespace scfl

#endif  // SCFL_CORE_COMMON_VERSION_H_
