# The version header of every binary: the project version and the git commit, written into the
# build tree at configure time (scfl_version). SCFL_GIT_COMMIT overrides the commit (a docker build
# has no .git: pass --build-arg SCFL_GIT_COMMIT=$(git rev-parse HEAD)). Where the source is a git
# checkout, CMake re-configures when HEAD moves, so the commit is never stale; only version.cc is
# then recompiled (and the binaries relinked).
set(SCFL_GIT_COMMIT "" CACHE STRING "Git commit to report in --version and run.json (default: git rev-parse HEAD)")
set(SCFL_COMMIT "${SCFL_GIT_COMMIT}")
if(NOT SCFL_COMMIT)
  set(SCFL_COMMIT "unknown")
  find_package(Git QUIET)
  if(GIT_FOUND)
    execute_process(COMMAND ${GIT_EXECUTABLE} rev-parse HEAD
                    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                    OUTPUT_VARIABLE _commit OUTPUT_STRIP_TRAILING_WHITESPACE
                    RESULT_VARIABLE _rc ERROR_QUIET)
    execute_process(COMMAND ${GIT_EXECUTABLE} rev-parse --absolute-git-dir
                    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
                    OUTPUT_VARIABLE _git_dir OUTPUT_STRIP_TRAILING_WHITESPACE
                    RESULT_VARIABLE _rc_dir ERROR_QUIET)
    if(_rc EQUAL 0 AND _commit)
      set(SCFL_COMMIT "${_commit}")
    endif()
    # logs/HEAD changes at every commit, checkout and reset of this work tree.
    if(_rc_dir EQUAL 0 AND EXISTS "${_git_dir}/logs/HEAD")
      set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS "${_git_dir}/logs/HEAD")
    endif()
  endif()
endif()
configure_file(${PROJECT_SOURCE_DIR}/cmake/version.cc.in ${CMAKE_BINARY_DIR}/gen/version.cc @ONLY)
add_library(scfl_version STATIC ${CMAKE_BINARY_DIR}/gen/version.cc)
target_include_directories(scfl_version PUBLIC ${PROJECT_SOURCE_DIR})
