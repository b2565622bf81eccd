# scfl-bench: every Google Benchmark in bench/*.cc, in one binary.
file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cc)
add_executable(scfl-bench ${bench_srcs})
target_link_libraries(scfl-bench PRIVATE scfl_experiment scfl_platform benchmark::benchmark_main)
target_compile_definitions(scfl-bench PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
