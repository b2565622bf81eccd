# scfl-bench: every Google Benchmark in bench/*.cc, in one binary.
file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc)
# alloc_counter.cc interposes malloc to count allocations (alloc_bench.cc).
add_executable(scfl-bench ${bench_srcs} alloc_counter.cc hot_path_allocations.cc)
target_link_libraries(scfl-bench PRIVATE scfl_experiment scfl_platform benchmark::benchmark_main)
target_compile_definitions(scfl-bench PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# scfl-load: 64 concurrent learner clients against one scfl-federation (docs/reliability.md, "Load");
# its short version is the ctest Load.SixtyFourLearnersEveryRoundCompletes (label `load`).
add_executable(scfl-load load_main.cc)
target_link_libraries(scfl-load PRIVATE scfl_platform)
target_compile_definitions(scfl-load PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(scfl-load scfl-federation)
if(BUILD_TESTING)
  add_test(NAME Load.SixtyFourLearnersEveryRoundCompletes
           COMMAND scfl-load --learners 64 --rounds 3 --stalled 4 --idle-timeout 2)
  set_tests_properties(Load.SixtyFourLearnersEveryRoundCompletes PROPERTIES LABELS load TIMEOUT 300)
endif()

# scfl-rpc-mutate: random and mutated requests to every RPC of the live services over TLS
# (docs/reliability.md, "Fuzzing"); the short version is a ctest (label `fuzz`).
add_executable(scfl-rpc-mutate rpc_mutation_main.cc)
target_link_libraries(scfl-rpc-mutate PRIVATE scfl_platform)
target_compile_definitions(scfl-rpc-mutate PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(scfl-rpc-mutate scfl-env scfl-federation scfl-learner)
if(BUILD_TESTING)
  add_test(NAME Fuzz.LiveServicesRandomAndMutatedRequests COMMAND scfl-rpc-mutate --requests 24)
  set_tests_properties(Fuzz.LiveServicesRandomAndMutatedRequests PROPERTIES LABELS fuzz TIMEOUT 600)
endif()

# scfl-hostile: peak memory and threads of each service under the hostile cases of issue 10
# (docs/reliability.md, "Bounds"); scripts/hostile-bounds.sh runs it with scfl-rpc-mutate and scfl-load.
add_executable(scfl-hostile hostile_main.cc)
target_link_libraries(scfl-hostile PRIVATE scfl_platform)
target_compile_definitions(scfl-hostile PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(scfl-hostile scfl-env scfl-federation scfl-learner)
