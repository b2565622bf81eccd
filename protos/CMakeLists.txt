# The API (package scfl.v1, plus the standard grpc.health.v1 for its client stubs): C++ messages
# and gRPC stubs generated at build time into the build tree by Debian's protoc and
# grpc_cpp_plugin, as the library scfl_proto.
set(proto_names scfl/v1/common scfl/v1/env scfl/v1/learner scfl/v1/federation grpc/health/v1/health)
set(proto_dir ${CMAKE_CURRENT_SOURCE_DIR})
set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${gen_dir})
set(gen_srcs)
foreach(name ${proto_names})
  set(src ${proto_dir}/${name}.proto)
  set(outs ${gen_dir}/${name}.pb.cc ${gen_dir}/${name}.pb.h
           ${gen_dir}/${name}.grpc.pb.cc ${gen_dir}/${name}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc
      --proto_path=${proto_dir} --cpp_out=${gen_dir} --grpc_out=${gen_dir}
      --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
      ${src}
    DEPENDS ${src} ${proto_dir}/scfl/v1/common.proto
    COMMENT "protoc ${name}.proto")
  list(APPEND gen_srcs ${gen_dir}/${name}.pb.cc ${gen_dir}/${name}.grpc.pb.cc)
endforeach()
add_library(scfl_proto STATIC ${gen_srcs})
target_include_directories(scfl_proto SYSTEM PUBLIC ${gen_dir})
target_link_libraries(scfl_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_compile_options(scfl_proto PRIVATE -w)
