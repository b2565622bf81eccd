# The `scfl` command. Its subcommands live in cli/*.cc; main.cc dispatches with CLI11.
file(GLOB cli_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(REMOVE_ITEM cli_srcs ${CMAKE_CURRENT_SOURCE_DIR}/main.cc)
add_library(scfl_cli STATIC ${cli_srcs})
target_link_libraries(scfl_cli PUBLIC scfl_experiment scfl_platform CLI11::CLI11 nlohmann_json::nlohmann_json)
add_executable(scfl main.cc)
target_link_libraries(scfl PRIVATE scfl_cli)
target_link_libraries(scfl_cli PUBLIC yaml-cpp)
# scfl report finds scripts/figures.py in the source tree when not given --figures-script.
target_compile_definitions(scfl_cli PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
