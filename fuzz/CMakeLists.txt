# The libFuzzer build of fuzz_parsers.cpp (scripts/fuzz.sh configures it with clang++). The parser
# sources are compiled here with coverage and sanitizers; everything else they call comes from
# the normal build's libfusiondepth.so (FD_BUILD_DIR), whose copies of these functions the
# instrumented ones take precedence over.
cmake_minimum_required(VERSION 3.18)
project(FusionDepthFuzz LANGUAGES CXX)

set(FD_BUILD_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../build" CACHE PATH "The normal build (libfusiondepth.so)")
set(FD_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/..")
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz build needs clang++ (-fsanitize=fuzzer); configure with CMAKE_CXX_COMPILER=clang++")
endif()
find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(yaml-cpp REQUIRED)
find_library(FD_LIBRARY NAMES fusiondepth PATHS "${FD_BUILD_DIR}" NO_DEFAULT_PATH REQUIRED)

add_executable(fd_fuzz
  fuzz_parsers.cpp
  ${FD_ROOT}/src/io/text.cpp
  ${FD_ROOT}/src/io/npy.cpp
  ${FD_ROOT}/src/io/pfm.cpp
  ${FD_ROOT}/src/io/state_dict.cpp
  ${FD_ROOT}/src/io/image.cpp
  ${FD_ROOT}/src/data/kitti_odometry.cpp
  ${FD_ROOT}/src/data/dtu.cpp
  ${FD_ROOT}/src/config/config.cpp
)
set_target_properties(fd_fuzz PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
target_include_directories(fd_fuzz PRIVATE ${FD_ROOT}/include ${FD_ROOT}/src)
set(FD_SANITIZE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_compile_options(fd_fuzz PRIVATE -O1 -g ${FD_SANITIZE})
target_link_options(fd_fuzz PRIVATE ${FD_SANITIZE})
target_link_libraries(fd_fuzz PRIVATE ${FD_LIBRARY} ${TORCH_LIBRARIES} ${OpenCV_LIBS} yaml-cpp)
set_target_properties(fd_fuzz PROPERTIES BUILD_RPATH "${FD_BUILD_DIR}")
